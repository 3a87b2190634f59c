"""The controller's supervision windows: the tilt / rocking-angle fall check is off while a relocation runs and
for `after_move` after it (the fused orientation is off by the apex's acceleration then), on otherwise."""
from __future__ import annotations

import numpy as np

from twin.control.controller import RockWalkController
from twin.control.relocation import Relocation
from twin.robot.clock import SimClock


class _Idle:
    """A robot and an IMU that are never used: only the controller's bookkeeping is exercised."""

    def __init__(self):
        self.clock = SimClock()

    def read(self, timeout=None):
        return None


def _move(t_start: float, duration: float) -> Relocation:
    z = np.zeros(3)
    return Relocation(index=1, t_zero=t_start, t_start=t_start, duration=duration, angle=0.1, delta=0.1, turn=0.0,
                      amplitude=0.2, path="arc", pivot=np.zeros(2), apex0=z, rod0=np.array([0, 0, 1.0]), force0=z,
                      hole0=z, push_mass=0.0, clearance=0.0, tool_rot0=np.eye(3), tool_yaw=0.0)


def test_a_running_or_recent_relocation_masks_the_fall_check_window():
    idle = _Idle()
    c = RockWalkController(idle, idle)
    after = c.config.supervisor.after_move
    c.move = _move(10.0, 0.6)
    end = 10.6 + c.lag
    # the window [now - after_move, now] overlaps the move: from its start (the old rule looked only at
    # now - after_move, which lies before the start for the move's first after_move seconds) to after_move past it
    for now in (10.0, 10.05, 10.0 + 0.9 * after, 10.3, end, end + 0.99 * after):
        assert c._moved_within(now - after, now), now
    for now in (9.99, end + 1.01 * after):
        assert not c._moved_within(now - after, now), now
    # the same once the move is over and only its times are kept
    c.move_start, c.move_end, c.move = 10.0, 10.6, None
    assert c._moved_within(end + 0.5 * after - after, end + 0.5 * after)
    assert not c._moved_within(end + 1.01 * after - after, end + 1.01 * after)


# ---- twin.control.supervision: every decision's boundary on both sides -------------------------------------
# Dyadic numbers (exact in binary) so that "at the limit" is exactly the limit.
import dataclasses  # noqa: E402
import math  # noqa: E402
from types import SimpleNamespace  # noqa: E402

import pytest  # noqa: E402

from twin.control import supervision as sv  # noqa: E402
from twin.control.config import SupervisorConfig  # noqa: E402
from twin.control.phases import FAULTS, Phase, StopReason  # noqa: E402

SUP = SupervisorConfig(imu_timeout=0.25, tilt_margin=0.25, phi_max=0.5, stall_periods=2.0, collapse_fraction=0.5,
                       release_speed=0.125, release_timeout=8.0, settle_time=0.5, after_move=0.25)
EPS = 2.0 ** -20
EQ = 0.75  # equilibrium tilt
LAG = 0.5


def _est(theta=EQ, phi=0.0):
    return SimpleNamespace(theta=theta, phi=phi)


def _supervise(now, *, phase=Phase.WALK, t_begin=0.0, last_sample=None, est=None, t_last_zero=None,
               period_free=0.5, running=None, last=None, sup=SUP):
    last_sample = now if last_sample is None else last_sample
    return sv.supervise(now, sup, phase=phase, t_begin=t_begin, last_sample=last_sample, est=est, theta_eq=EQ,
                        t_last_zero=t_last_zero, period_free=period_free, running=running, last=last, lag=LAG)


def test_moved_within_a_running_relocation_closed_at_both_ends():
    run = (1.0, 2.0)  # executed until 2.5 (lag 0.5)
    assert sv.moved_within(0.5, 1.0, run, None, LAG)  # the window ends at the move's start
    assert not sv.moved_within(0.5, 1.0 - EPS, run, None, LAG)
    assert sv.moved_within(2.5, 3.0, run, None, LAG)  # the window starts at its executed end
    assert not sv.moved_within(2.5 + EPS, 3.0, run, None, LAG)
    assert sv.moved_within(1.25, 1.5, run, None, LAG)  # inside
    assert sv.moved_within(0.0, 4.0, run, None, LAG)  # around
    assert not sv.moved_within(0.0, 0.5, None, None, LAG)  # no relocation ever


def test_moved_within_the_last_relocation_closed_at_both_ends():
    last = (1.0, 2.0)
    assert sv.moved_within(0.5, 1.0, None, last, LAG)
    assert not sv.moved_within(0.5, 1.0 - EPS, None, last, LAG)
    assert sv.moved_within(2.5, 3.0, None, last, LAG)
    assert not sv.moved_within(2.5 + EPS, 3.0, None, last, LAG)
    assert sv.moved_within(1.25, 1.5, None, last, LAG)
    # either counts: a running move that does not overlap and a last one that does, and the other way round
    assert sv.moved_within(2.25, 2.5, (5.0, 6.0), last, LAG)
    assert sv.moved_within(5.0, 5.5, (5.0, 6.0), last, LAG)
    assert not sv.moved_within(3.0, 4.0, (5.0, 6.0), last, LAG)


def test_moving_at_a_time_closed_at_both_ends_and_only_the_running_move_counts():
    run, last = (4.0, 5.0), (1.0, 2.0)
    for now in (4.0, 4.5, 5.5):
        assert sv.moving(now, run, last, LAG), now
    for now in (4.0 - EPS, 5.5 + EPS, 1.5):  # 1.5: inside the last move, but a move is running
        assert not sv.moving(now, run, last, LAG), now
    for now in (1.0, 1.5, 2.5):
        assert sv.moving(now, None, last, LAG), now
    for now in (1.0 - EPS, 2.5 + EPS, 4.5):
        assert not sv.moving(now, None, last, LAG), now
    assert not sv.moving(1.5, None, None, LAG)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_out_of_range_tilt_and_rocking_angle_both_sides(sign):
    assert not sv.out_of_range(EQ + sign * 0.25, 0.0, EQ, SUP)  # at the margin: in range
    assert sv.out_of_range(EQ + sign * (0.25 + EPS), 0.0, EQ, SUP)
    assert not sv.out_of_range(EQ, sign * 0.5, EQ, SUP)  # at phi_max: in range
    assert sv.out_of_range(EQ, sign * (0.5 + EPS), EQ, SUP)
    # the tilt is measured from the equilibrium, not from zero (and not from -equilibrium)
    assert sv.out_of_range(0.0, 0.0, EQ, SUP)
    assert not sv.out_of_range(EQ + sign * 0.125, sign * 0.25, EQ, SUP)


def test_out_of_range_on_a_non_finite_estimate():
    # NaN compares false both ways: the check is written so that it fails safe (the walk stops, the apex is held)
    assert sv.out_of_range(math.nan, 0.0, EQ, SUP)
    assert sv.out_of_range(EQ, math.nan, EQ, SUP)
    assert sv.out_of_range(math.inf, 0.0, EQ, SUP)
    assert _supervise(10.0, est=_est(math.nan, 0.0))[0] is StopReason.FALL


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_reset_fell_on_the_measured_tilt_both_sides(sign):
    assert not sv.reset_fell((EQ + sign * 0.25, 0.0), EQ, SUP)
    assert sv.reset_fell((EQ + sign * (0.25 + EPS), 0.0), EQ, SUP)
    assert not sv.reset_fell((EQ, sign * 0.5), EQ, SUP)
    assert sv.reset_fell((EQ, sign * (0.5 + EPS)), EQ, SUP)
    assert not sv.reset_fell(np.array([EQ + sign * 0.125, sign * 0.25]), EQ, SUP)
    # z is (theta, phi): a tilt at the equilibrium with phi 0 is fine, the other order is not
    assert sv.reset_fell((0.0, EQ), EQ, SUP)


def test_reset_fell_without_a_measurement_or_on_nan():
    assert sv.reset_fell(None, EQ, SUP)
    assert sv.reset_fell((math.nan, 0.0), EQ, SUP)
    assert sv.reset_fell((EQ, math.nan), EQ, SUP)


def test_imu_silent_before_the_first_sample():
    # no sample at all: the limit is imu_timeout + FIRST_SAMPLE_GRACE after the start (0.75 s here)
    assert sv.FIRST_SAMPLE_GRACE == 0.5
    for phase in (Phase.HOLD, Phase.WALK, Phase.SWING_UP):
        v = sv.supervise(2.75, SUP, phase=phase, t_begin=2.0, last_sample=None, est=None, theta_eq=EQ,
                         t_last_zero=None, period_free=0.5, running=None, last=None, lag=LAG)
        assert v is None, phase
        v = sv.supervise(2.75 + EPS, SUP, phase=phase, t_begin=2.0, last_sample=None, est=None, theta_eq=EQ,
                         t_last_zero=None, period_free=0.5, running=None, last=None, lag=LAG)
        assert v == (StopReason.IMU_SILENT, "no IMU sample within 0.75 s of the start"), phase
    # nothing else is decided before the first sample (an estimate out of range, a stall, a release timeout)
    v = sv.supervise(2.5, SUP, phase=Phase.WALK, t_begin=2.0, last_sample=None, est=_est(0.0, 1.0), theta_eq=EQ,
                     t_last_zero=0.0, period_free=0.5, running=None, last=None, lag=LAG)
    assert v is None
    v = sv.supervise(2.5, dataclasses.replace(SUP, release_timeout=0.25), phase=Phase.HOLD, t_begin=2.0,
                     last_sample=None, est=None, theta_eq=EQ, t_last_zero=None, period_free=0.5, running=None,
                     last=None, lag=LAG)
    assert v is None


@pytest.mark.parametrize("phase", [Phase.HOLD, Phase.SWING_UP, Phase.WALK])
def test_imu_silent_after_imu_timeout_in_every_phase(phase):
    assert _supervise(3.25, phase=phase, last_sample=3.0, est=_est(), t_begin=3.0) is None  # at the limit
    assert _supervise(3.25 + 2 ** -10, phase=phase, last_sample=3.0, est=_est(), t_begin=3.0) == (
        StopReason.IMU_SILENT, "IMU silent for 0.251 s (limit 0.25 s)")
    # silence wins over a fall (the estimate is stale then) and over a stall
    assert _supervise(4.0, phase=phase, last_sample=3.0, est=_est(0.0, 1.0), t_last_zero=0.0)[0] is \
        StopReason.IMU_SILENT


@pytest.mark.parametrize("phase", [Phase.WALK, Phase.SWING_UP])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_fall_outside_a_relocation_both_sides(phase, sign):
    assert _supervise(10.0, phase=phase, est=_est(EQ + sign * 0.25, sign * 0.5)) is None
    v = _supervise(10.0, phase=phase, est=_est(EQ + sign * (0.25 + EPS), 0.0))
    assert v[0] is StopReason.FALL
    th = math.degrees(EQ + sign * (0.25 + EPS))
    assert v[1] == (f"the object left the safe range: theta {th:.1f} deg (equilibrium {math.degrees(EQ):.1f}), "
                    f"phi 0.0 deg")
    v = _supervise(10.0, phase=phase, est=_est(EQ, sign * (0.5 + EPS)))
    assert v == (StopReason.FALL, f"the object left the safe range: theta {math.degrees(EQ):.1f} deg (equilibrium "
                                  f"{math.degrees(EQ):.1f}), phi {sign * 28.6:.1f} deg")


def test_fall_is_not_checked_while_holding_or_without_an_estimate():
    assert _supervise(10.0, phase=Phase.HOLD, t_begin=9.0, est=_est(0.0, 1.0)) is None
    assert _supervise(10.0, phase=Phase.WALK, est=None) is None
    assert _supervise(10.0, phase=Phase.WALK, est=None, t_last_zero=0.0) is None  # nor a stall


@pytest.mark.parametrize("phase", [Phase.WALK, Phase.SWING_UP])
def test_fall_check_masked_during_and_after_move_after_a_relocation(phase):
    bad = _est(0.0, 0.0)  # tilt 0.75 off the equilibrium
    run = (10.0, 11.0)  # executed until 11.5; after_move 0.25: masked until 11.75
    for now in (10.0, 10.5, 11.5, 11.75):
        assert _supervise(now, phase=phase, est=bad, running=run) is None, now
        assert _supervise(now, phase=phase, est=bad, last=run) is None, now
    for now in (10.0 - EPS, 11.75 + 2 ** -10):
        assert _supervise(now, phase=phase, est=bad, running=run)[0] is StopReason.FALL, now
        assert _supervise(now, phase=phase, est=bad, last=run)[0] is StopReason.FALL, now


def test_stall_after_stall_periods_free_periods_without_a_zero():
    # stall_periods 2 x period_free 0.5: 1 s after the last zero
    assert _supervise(6.0, est=_est(), t_last_zero=5.0) is None
    assert _supervise(6.0 + 2 ** -10, est=_est(), t_last_zero=5.0) == (
        StopReason.STALL, "no zero for 1.00 s (2.0 free periods)")
    assert _supervise(6.25, est=_est(), t_last_zero=5.0, period_free=0.625) is None  # scales with the period
    assert _supervise(6.25 + 2 ** -10, est=_est(), t_last_zero=5.0, period_free=0.625)[0] is StopReason.STALL
    # a relocation running now is not a stall (the zero it ends at comes after it)
    assert _supervise(7.0, est=_est(), t_last_zero=5.0, running=(6.5, 6.75)) is None
    assert _supervise(7.0, est=_est(), t_last_zero=5.0, last=(6.5, 6.75)) is None
    assert _supervise(7.25 + EPS, est=_est(), t_last_zero=5.0, last=(6.5, 6.75))[0] is StopReason.STALL
    # only while walking, and only once a zero (or the release) was seen
    assert _supervise(9.0, est=_est(), t_last_zero=None) is None
    for phase in (Phase.HOLD, Phase.SWING_UP):
        assert _supervise(9.0, phase=phase, t_begin=8.5, est=_est(), t_last_zero=5.0) is None, phase
    # a fall is reported before a stall
    assert _supervise(9.0, est=_est(0.0), t_last_zero=5.0)[0] is StopReason.FALL


def test_release_timeout_while_holding_only():
    assert _supervise(8.0, phase=Phase.HOLD, est=_est()) is None
    assert _supervise(8.0 + 2 ** -10, phase=Phase.HOLD, est=_est()) == (
        StopReason.RELEASE_TIMEOUT, "no release within 8.0 s")
    assert _supervise(9.0, phase=Phase.HOLD, t_begin=1.0, est=_est()) is None
    for phase in (Phase.WALK, Phase.SWING_UP):
        assert _supervise(100.0, phase=phase, est=_est()) is None, phase


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_release_after_the_grace_and_above_the_release_speed(sign):
    assert sv.RELEASE_GRACE == 0.3
    assert not sv.released(0.3, 0.0, sign * 1.0, SUP)  # at the grace: not yet
    assert sv.released(0.3 + 1e-9, 0.0, sign * 1.0, SUP)
    assert sv.released(5.5, 5.0, sign * 1.0, SUP)
    assert not sv.released(5.25, 5.0, sign * 1.0, SUP)
    assert not sv.released(10.0, 0.0, sign * 0.125, SUP)  # at the release speed: still held
    assert sv.released(10.0, 0.0, sign * (0.125 + EPS), SUP)


def test_collapse_at_the_second_low_arrival_in_a_row():
    rock = 0.25  # collapse_fraction 0.5: low below 0.125
    assert sv.COLLAPSE_ZEROS == 2
    assert sv.collapse(0.125, rock, 0, SUP) == (0, False)  # at the limit: not low
    assert sv.collapse(0.125, rock, 1, SUP) == (0, False)  # and it resets the count
    assert sv.collapse(0.125 - EPS, rock, 0, SUP) == (1, False)
    assert sv.collapse(0.125 - EPS, rock, 1, SUP) == (2, True)
    assert sv.collapse(0.0, rock, 4, SUP) == (5, True)
    assert sv.collapse(0.2, 0.5, 0, SUP) == (1, False)  # the limit scales with the commanded amplitude
    assert sv.collapse_message(math.radians(3.25)) == "the amplitude collapsed to 3.2 deg"
    assert sv.collapse_message(math.radians(12.0)) == "the amplitude collapsed to 12.0 deg"


def test_stop_phase_aborts_on_faults_finishes_otherwise_and_keeps_the_first_stop():
    for phase in (Phase.HOLD, Phase.SWING_UP, Phase.WALK):
        for why in StopReason:
            want = Phase.ABORT if why in FAULTS else Phase.FINISH
            assert sv.stop_phase(phase, why) is want, (phase, why)
    assert {w for w in StopReason if sv.stop_phase(Phase.WALK, w) is Phase.FINISH} == {StopReason.STEPS,
                                                                                      StopReason.GOAL}
    for phase in (Phase.FINISH, Phase.ABORT, Phase.DONE):
        for why in StopReason:
            assert sv.stop_phase(phase, why) is None, (phase, why)
    assert set(sv.STOPPING) == {Phase.FINISH, Phase.ABORT, Phase.DONE}


def test_settled_after_settle_time():
    assert not sv.settled(100.0, None, SUP)
    assert not sv.settled(2.5 - EPS, 2.0, SUP)
    assert sv.settled(2.5, 2.0, SUP)
    assert sv.settled(3.0, 2.0, SUP)


def test_reset_fall_message_says_why():
    assert sv.RESET_FALL_MESSAGE.startswith("the estimator re-initialised while walking")
