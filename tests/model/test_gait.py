"""twin.model.gait and twin.model.prediction: the gait rule against the exact planner and the model's physics."""
from __future__ import annotations

import math

import numpy as np
import pytest

from twin.model.dynamics import RockingModel
from twin.model.gait import (AmplitudeRegulator, GaitConfig, MoveConfig, RegulatorConfig, StepMap, Steering,
                             SteeringConfig, forward_sense, load_gait, relocation_move, rotate_about)
from twin.model.geometry import load_preset
from twin.model.kinematics import ConeKinematics
from twin.model.planner import GaitPlanner, GaitSpec
from twin.model.prediction import _one_step, fit_step_map, predict

PRESET = load_preset("cad_1p04kg")


@pytest.mark.parametrize("ab,hee,rock_deg", [(1.35, 1.26, 14.0), (1.25, 1.15, 11.0), (1.30, 1.20, 16.0)])
def test_forward_sense_is_the_chord_rules(ab, hee, rock_deg):
    """The chord rule turns A about G_end by minus the swept angle: forward_sense gives that sign for a step
    ending on either side, for both senses of the first step."""
    kin = ConeKinematics(PRESET.geometry, ab)
    for first in (-1, 1):
        plan = GaitPlanner(PRESET.geometry).plan(GaitSpec(ab=ab, hee=hee, rock=math.radians(rock_deg), steps=4,
                                                          first_sense=first))
        for st in plan.steps:
            assert forward_sense(kin, st.phi_end, hee) == -math.copysign(1.0, st.sweep)


def test_relocation_move_arc_and_chord():
    mv = MoveConfig(path="arc", duration=0.4)
    apex, g = np.array([0.1, 0.2, 1.26]), np.array([-0.3, 0.05])
    arc = relocation_move(apex, g, 0.2, 1.0, mv)
    r0 = np.linalg.norm(apex[:2] - g)
    for t in np.linspace(0.9, 1.5, 25):
        p = arc(t)[0]
        assert np.linalg.norm(p[:2] - g) == pytest.approx(r0, abs=1e-12) and p[2] == pytest.approx(1.26)
    end = arc(1.4)[0]
    np.testing.assert_allclose(end, rotate_about(apex, g, 0.2), atol=1e-12)
    chord = relocation_move(apex, g, 0.2, 1.0, MoveConfig(path="chord", duration=0.4))
    np.testing.assert_allclose(chord(1.4)[0], end, atol=1e-12)
    mid = chord(1.2)[0]  # on the straight line between the ends
    u, w = mid[:2] - apex[:2], end[:2] - apex[:2]
    assert u[0] * w[1] - u[1] * w[0] == pytest.approx(0.0, abs=1e-12)


def test_step_map_inversion():
    m = StepMap(decay=0.67, gain=0.48, amplitude=0.244, arrival=0.244, delta=0.172)
    for a, d in [(0.1, 0.2), (0.3, 0.05), (0.244, 0.172)]:
        nxt = m.next_arrival(a, d)
        assert m.delta_for(a, nxt) == pytest.approx(d, abs=1e-12)
    assert m.next_arrival(m.arrival, m.delta) == pytest.approx(m.arrival)


def test_regulator_deadbeat_on_its_own_map_integral_and_clipping():
    m = StepMap(decay=0.67, gain=0.48, amplitude=0.244, arrival=0.24, delta=0.172)
    reg = AmplitudeRegulator(0.244, m, RegulatorConfig(deadbeat=1.0, integral=0.0))
    for a in (0.18, 0.2, 0.26):  # on the linear map it models, one relocation restores the arrival
        assert m.next_arrival(a, reg.relocation(a)) == pytest.approx(m.arrival, abs=1e-12)
    half = AmplitudeRegulator(0.244, m, RegulatorConfig(deadbeat=0.5, integral=0.0))
    d = half.relocation(0.18)
    assert d - m.delta == pytest.approx(0.5 * (reg.relocation(0.18) - m.delta))
    reg = AmplitudeRegulator(0.244, m, RegulatorConfig(integral=0.3, delta_max=0.3, integral_limit=0.05))
    assert reg.relocation(0.0) == pytest.approx(0.3)  # far too small: clipped at delta_max
    for _ in range(50):
        reg.relocation(0.24, amplitude=0.1)  # measured extremes far too small
    assert reg.integral == pytest.approx(0.05)  # anti-windup
    before = reg.integral
    reg.relocation(0.24)  # no measurement: the integral is left alone
    assert reg.integral == before


def test_one_step_without_relocation_is_the_damped_free_swing():
    """Delta = 0: the one-step map is the free swing from one turning point to the next; at a small amplitude
    the arrival ratio is the damped linearised model's decay per rock, exp(-sigma T_d / 2), and the step's
    amplitude is the turning point it starts from."""
    model = RockingModel(PRESET, 1.35, 1.26, damping=0.0703)
    gait = GaitConfig()
    a0 = math.radians(1.0)
    peak, arrival = _one_step(model, gait, a0, 0.0)
    assert arrival / a0 == pytest.approx(model.linearised_damped()["decay_per_rock"], rel=2e-3)
    assert peak == pytest.approx(a0, rel=1e-9)
    loss_free = RockingModel(PRESET, 1.35, 1.26, damping=0.0)
    assert _one_step(loss_free, gait, math.radians(14.0), 0.0)[1] == pytest.approx(math.radians(14.0), rel=1e-6)


def test_relocations_pump_the_rocking():
    """The counter-roll: a forward relocation raises the next arrival (the map's gain is positive), more so for a
    larger one; at the fitted operating point the steady gait repeats itself with extremes of A*."""
    model = RockingModel(PRESET, 1.35, 1.26, damping=0.0703)
    gait = GaitConfig()
    sm = fit_step_map(model, gait)
    assert sm.gain > 0.1 and 0.3 < sm.decay < 1.0
    extreme, arrival = _one_step(model, gait, sm.arrival, sm.delta)
    assert extreme == pytest.approx(gait.rock, abs=1e-5) and arrival == pytest.approx(sm.arrival, abs=1e-5)
    for d in (-0.02, 0.02):
        got = _one_step(model, gait, sm.arrival, sm.delta + d)[1]
        assert got == pytest.approx(sm.next_arrival(sm.arrival, sm.delta + d), abs=0.002)
    assert _one_step(model, gait, sm.arrival, sm.delta + 0.05)[1] > arrival


def test_prediction_holds_the_commanded_amplitude_and_walks_along_the_heading():
    """The model walked by the rule: the amplitude settles at the commanded one, and once the start's large
    first relocation is steered out the pairs advance along the heading (+x)."""
    gait = GaitConfig(steps=24)
    p = predict(gait, damping=0.0703)
    a = p.amplitudes()
    assert np.all(np.abs(a[10:] - gait.rock) < math.radians(0.3))
    assert np.all(np.abs(a[-6:] - gait.rock) < math.radians(0.1))
    w = p.waypoints
    for k in range(14, len(w) - 2, 2):
        d = w[k + 2, :2] - w[k, :2]
        assert d[0] > 0.01 and abs(math.degrees(math.atan2(d[1], d[0]))) < 5


def test_default_gait_file_is_the_default_config():
    assert load_gait("default") == GaitConfig()
    with pytest.raises(ValueError, match="no such gait"):
        load_gait("no-such-gait")


def test_steering_turns_towards_the_goal_and_stops_there():
    g = GaitConfig(goal=(1.0, 0.0), steering=SteeringConfig(gain=0.5, max_turn=math.radians(3)))
    s = Steering(g)
    assert s.turn((0.0, 0.0), math.radians(10)) == pytest.approx(-math.radians(3))  # capped, towards the goal
    assert s.turn((0.0, 0.0), math.radians(-2)) == pytest.approx(0.5 * math.radians(2))
    assert not s.arrived((0.5, 0.0), 0.02) and s.arrived((0.97, 0.0), 0.02)


def test_a_gait_carries_its_start(tmp_path):
    """GaitConfig.start_xy: A' at the start, written and read back by dump_gait / load_gait, and what the dry run
    starts from unless told otherwise; None keeps the dry run's default (the walk centred for 11 mm a step)."""
    from bridge.dry_run import default_start
    from twin.model.gait import dump_gait, load_gait

    g = GaitConfig(steps=40, start_xy=(-0.62, -0.32))
    p = tmp_path / "g.toml"
    p.write_text(dump_gait(g, "a gait with a start"))
    back = load_gait(p)
    assert back == g and back.start_xy == (-0.62, -0.32)
    assert default_start(back) == (-0.62, -0.32)
    assert default_start(GaitConfig(steps=40)) == pytest.approx((-0.22, 0.0), abs=1e-12)  # 0.5 x 40 x 11 mm
    assert "start_xy" not in dump_gait(GaitConfig())
    for bad in ((1.0,), (0.0, math.nan), ("a", 0.0), (True, 0.0)):
        with pytest.raises(ValueError, match="start_xy"):
            GaitConfig(start_xy=bad)
