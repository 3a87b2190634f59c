"""Tracking the caged point along the rod (ControllerConfig.track_ab): the AB found from a measured tilt is the
one whose closed-form tilt that is, and the contact the controller places moves with it."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from twin.control.config import ControllerConfig
from twin.control.controller import RockWalkController
from twin.model.kinematics import ConeKinematics
from twin.robot.clock import SimClock


class _Idle:
    def __init__(self):
        self.clock = SimClock()

    def read(self, timeout=None):
        return None


@pytest.mark.parametrize("ab_true", [1.31, 1.35, 1.38])
def test_the_tracked_ab_reproduces_the_measured_tilt(ab_true):
    idle = _Idle()
    c = RockWalkController(idle, idle, config=dataclasses.replace(ControllerConfig(), track_ab=1.0))
    gait, geom = c.config.gait, c.preset.geometry
    amp = math.radians(14.0)
    theta = ConeKinematics(geom, ab_true).tilt(amp, gait.hee)
    c.estimator.last_z = np.array([theta, amp, 0.0, 0.0, 0.0])
    c._track_ab(amp)
    assert c.ab_eff == pytest.approx(ab_true, abs=1e-4)
    assert c.kin_eff.tilt(amp, gait.hee) == pytest.approx(theta, abs=1e-6)
    # the contact moves with it: the model's rho at the tracked AB, not the gait's
    conf = c._configuration(np.array([0.0, 0.0, gait.hee]), 0.0, amp)
    want = ConeKinematics(geom, ab_true).configuration(np.array([0.0, 0.0, gait.hee]), 0.0, amp).contact
    assert np.allclose(conf.contact, want, atol=1e-4)


def test_tracking_is_low_passed_and_bounded():
    idle = _Idle()
    c = RockWalkController(idle, idle, config=dataclasses.replace(ControllerConfig(), track_ab=0.5,
                                                                   track_ab_range=0.05))
    gait, geom = c.config.gait, c.preset.geometry
    amp = math.radians(14.0)
    c.estimator.last_z = np.array([ConeKinematics(geom, 1.33).tilt(amp, gait.hee), amp, 0.0, 0.0, 0.0])
    c._track_ab(amp)
    assert c.ab_eff == pytest.approx(gait.ab + 0.5 * (1.33 - gait.ab), abs=1e-4)  # half the way
    c.estimator.last_z = np.array([ConeKinematics(geom, 1.285).tilt(amp, gait.hee), amp, 0.0, 0.0, 0.0])
    for _ in range(30):
        c._track_ab(amp)
    assert c.ab_eff == pytest.approx(gait.ab - 0.05, abs=1e-4)  # no further than track_ab_range
    off = dataclasses.replace(ControllerConfig(), track_ab=0.0)
    c0 = RockWalkController(idle, idle, config=off)
    c0.estimator.last_z = np.array([0.1, amp, 0.0, 0.0, 0.0])
    c0._track_ab(amp)
    assert c0.ab_eff == gait.ab and c0.kin_eff is c0.kin
