"""Gait planner: relocation rule identities, tolerance convergence, turns, goals, bad input, CLI JSON."""
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from twin.model.geometry import load_preset
from twin.model.kinematics import ConeKinematics, rot_z
from twin.model.planner import GaitPlanner, GaitSpec

GEOM = load_preset().geometry
ROW1 = dict(ab=1.35, hee=1.26, rock=math.radians(14), steps=40)


@pytest.fixture(scope="module")
def planner():
    return GaitPlanner(GEOM)


def test_row1_plan(planner):
    plan = planner.plan(GaitSpec(**ROW1))
    # a pair of steps advances 2 rho (1 - cos sweep) along the heading: check against the plan's own sweep/rho
    pair = 2 * plan.rho_start * (1 - math.cos(plan.sweep))
    assert plan.displacement == pytest.approx(20 * pair, rel=1e-12)
    assert plan.rho_inner < plan.rho_start < plan.rho_outer
    assert len(plan.waypoints) == 41 and np.allclose(plan.waypoints[:, 2], 1.26)


def test_heading_restored_and_sideways_cancels(planner):
    heading = math.radians(33)
    plan = planner.plan(GaitSpec(ab=1.35, hee=1.26, rock=math.radians(14), steps=10, heading=heading))
    fwd = np.array([math.cos(heading), math.sin(heading)])
    side = np.array([-fwd[1], fwd[0]])
    for i, s in enumerate(plan.steps):
        # lean (contact -> A') direction is the heading at every release
        lean = s.apex[:2] - s.contact_start
        assert math.atan2(lean[1], lean[0]) == pytest.approx(heading, abs=1e-12)
        # contact end of a step is the contact start of the next (G is the pivot of the relocation)
        if i + 1 < len(plan.steps):
            assert np.allclose(s.contact_end, plan.steps[i + 1].contact_start, atol=1e-13)
    w = plan.waypoints[:, :2]
    for i in range(0, len(plan.steps) - 1, 2):
        d = w[i + 2] - w[i]
        assert abs(d @ side) < 1e-12  # sideways motion cancels over a step pair
        assert d @ fwd > 0
    # alternate senses
    assert [s.sense for s in plan.steps[:4]] == [-1, 1, -1, 1]


def test_relocation_is_a_rigid_pivot_about_the_contact(planner):
    """The object at the end of step i, turned about the vertical through G_end by minus the swept angle, is
    exactly the object at the release of step i+1 (heading restored)."""
    kin = ConeKinematics(GEOM, 1.35)
    plan = planner.plan(GaitSpec(ab=1.35, hee=1.26, rock=math.radians(14), steps=3))
    for a, b in zip(plan.steps[:-1], plan.steps[1:]):
        psi_end = a.psi_start + kin.heading_change(a.phi_start, a.phi_end, 1.26)
        end = kin.configuration(a.apex, psi_end, a.phi_end)
        assert np.allclose(end.contact[:2], a.contact_end, atol=1e-12)
        start = kin.configuration(b.apex, b.psi_start, b.phi_start)
        turn = rot_z(-a.sweep)
        g = end.contact
        moved_centre = g + turn @ (end.disk_centre - g)
        assert np.allclose(moved_centre, start.disk_centre, atol=1e-12)
        assert np.allclose(turn @ end.rotation, start.rotation, atol=1e-12)


def test_tolerance_halving_changes_displacement_below_1e6(planner):
    a = planner.plan(GaitSpec(**ROW1), tol=1e-8)
    b = planner.plan(GaitSpec(**ROW1), tol=0.5e-8)
    c = planner.plan(GaitSpec(**ROW1), tol=1e-12)
    assert abs(a.displacement - b.displacement) < 1e-6
    assert abs(b.displacement - c.displacement) < 1e-6


def test_turn_rotates_each_pair_by_the_turn(planner):
    turn = math.radians(5)
    plan = planner.plan(GaitSpec(ab=1.35, hee=1.26, rock=math.radians(14), steps=12, heading=0.0, turn_per_pair=turn))
    # every release leans along its pair's heading
    for s in plan.steps:
        lean = s.apex[:2] - s.contact_start
        assert math.atan2(lean[1], lean[0]) == pytest.approx((s.index // 2) * turn, abs=1e-12)
    # the pairs are congruent copies turned by `turn`: A'_i A'_{i+2} turns by exactly `turn` per pair
    w = plan.waypoints[:, :2]
    dirs = [math.atan2(*(w[i + 2] - w[i])[::-1]) for i in range(0, 12, 2)]
    assert np.allclose(np.diff(dirs), turn, atol=1e-12)
    # and the first pair's straight part (its two chords) lies along the initial heading
    first = plan.steps[0].contact_end - plan.steps[0].contact_start + plan.steps[1].contact_end - plan.steps[1].contact_start
    assert abs(first[1]) < 1e-12 and first[0] > 0


def test_straight_gait_any_heading_is_a_rotation(planner):
    a = planner.plan(GaitSpec(ab=1.35, hee=1.26, rock=math.radians(10), steps=6, heading=0.0))
    b = planner.plan(GaitSpec(ab=1.35, hee=1.26, rock=math.radians(10), steps=6, heading=1.0))
    r = rot_z(1.0)[:2, :2]
    assert np.allclose(a.waypoints[:, :2] @ r.T, b.waypoints[:, :2], atol=1e-12)


def test_plan_to_goal_and_workspace(planner):
    gp = planner.plan_to_goal(ab=1.35, hee=1.26, rock=math.radians(14), start=(0, 0), goal=(0.0, 0.6),
                              base_xy=(0.4, 0.3), reach=1.0)
    assert gp.miss < gp.plan.step_forward * 2
    assert gp.fits and gp.steps_fit == len(gp.plan.steps)
    tight = planner.plan_to_goal(ab=1.35, hee=1.26, rock=math.radians(14), start=(0, 0), goal=(0.0, 0.6),
                                 base_xy=(0.3, 0.3), reach=0.45)
    assert not tight.fits and tight.steps_fit < len(tight.plan.steps)
    d = np.linalg.norm(tight.plan.waypoints[: tight.steps_fit + 1, :2] - np.array([0.3, 0.3]), axis=1)
    assert np.all(d <= 0.45)
    with pytest.raises(ValueError, match="goal"):
        planner.plan_to_goal(ab=1.35, hee=1.26, rock=math.radians(14), start=(0, 0), goal=(0, 3),
                             base_xy=(0, 0), reach=1.3)


def test_bad_inputs(planner):
    with pytest.raises(ValueError, match="hee"):
        planner.plan(GaitSpec(ab=1.35, hee=1.35, rock=0.2, steps=2))
    with pytest.raises(ValueError, match="rock angle"):
        planner.plan(GaitSpec(ab=1.35, hee=1.26, rock=math.radians(190), steps=2))
    with pytest.raises(ValueError, match="rock angle"):
        planner.plan(GaitSpec(ab=1.35, hee=1.26, rock=-0.1, steps=2))
    with pytest.raises(ValueError, match="steps"):
        GaitSpec(ab=1.35, hee=1.26, rock=0.2, steps=0)


ROOT = Path(__file__).resolve().parents[2]


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "scripts.rockwalk", *args], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)


def test_cli_plan_json():
    r = _cli("plan", "--ab", "1.35", "--hee", "1.26", "--rock-deg", "14", "--steps", "40", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for key in ("displacement_m", "step_forward_m", "sweep_deg", "rho_inner_m", "rho_outer_m", "step_duration_s",
                "predicted_speed_cm_s", "waypoints"):
        assert key in out
    assert len(out["waypoints"]) == 41
    assert out["predicted_speed_cm_s"] == pytest.approx(100 * out["displacement_m"] / (40 * out["step_duration_s"]))


def test_cli_bad_input_is_a_clear_error():
    r = _cli("plan", "--ab", "1.35", "--hee", "1.5", "--rock-deg", "14", "--steps", "4")
    assert r.returncode == 2
    assert "hee" in r.stderr and "Traceback" not in r.stderr


def test_turn_figures_say_what_they_are(planner):
    """Issue 14: with --heading-deg 90 --turn-deg 2 the first pair went at 106 deg and the "sideways swing" read
    0.80 m. The pair's direction is the lean plus the jog of A' when the object pivots about its contact by the
    turn (2 rho_release sin(turn / 2) sideways); the swing is the zig-zag across each pair's own line, the 0.80 m
    the curve of the path away from the start line."""
    rock, turn = math.radians(14), math.radians(2)
    straight = planner.plan(GaitSpec(ab=1.35, hee=1.26, rock=rock, steps=40, heading=math.pi / 2))
    turning = planner.plan(GaitSpec(ab=1.35, hee=1.26, rock=rock, steps=40, heading=math.pi / 2, turn_per_pair=turn))
    assert straight.turn_jog == 0.0
    assert straight.sideways_swing == pytest.approx(straight.offset_from_start_line, abs=1e-12)
    assert turning.sideways_swing == pytest.approx(straight.sideways_swing, abs=1e-12)  # congruent pairs
    assert turning.offset_from_start_line > 4 * turning.sideways_swing  # the curve, 0.80 m against 0.17 m
    # the jog: where the turn put A'_3 against where the straight rule (two chords) would have
    w = turning.waypoints[:, :2]
    chords = sum(s.contact_end - s.contact_start for s in turning.steps[:2])
    assert np.linalg.norm(w[2] - (w[0] + chords)) == pytest.approx(turning.turn_jog, abs=1e-12)
    assert turning.turn_jog == pytest.approx(2 * turning.rho_start * math.sin(turn / 2), abs=1e-15)
    d = w[2] - w[0]
    assert turning.first_pair_direction == pytest.approx(math.atan2(d[1], d[0]), abs=1e-15)
    # the pair's direction is the lean plus the jog's angle seen from A'_1 (chords along the lean, jog across)
    jog_angle = math.atan2(turning.turn_jog * math.cos(turn / 2),
                           np.linalg.norm(chords) - turning.turn_jog * math.sin(turn / 2))
    assert turning.first_pair_direction == pytest.approx(math.pi / 2 + jog_angle, abs=1e-12)
    assert math.degrees(turning.first_pair_direction) == pytest.approx(106.19, abs=0.005)  # the 106 deg
    assert math.degrees(turning.final_heading) == pytest.approx(90 + 20 * 2)
