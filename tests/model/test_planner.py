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


# ---- pinned by mutation testing (issue 15): goals in every quadrant, turns of both signs, every field -------------
ROCK = math.radians(14)


@pytest.mark.parametrize("goal", [(0.5, 0.3), (-0.4, 0.45), (-0.35, -0.5), (0.6, -0.2), (0.7, 0.0), (0.0, -0.6)])
def test_plan_to_goal_heads_for_the_goal_in_every_quadrant(planner, goal):
    start = np.array([0.1, -0.05])
    gp = planner.plan_to_goal(ab=1.35, hee=1.26, rock=ROCK, start=start, goal=goal, base_xy=(0.0, 0.0), reach=2.0)
    want = math.atan2(goal[1] - start[1], goal[0] - start[0])
    plan = gp.plan
    assert plan.spec.heading == pytest.approx(want, abs=1e-15)
    assert plan.first_pair_direction == pytest.approx(want, abs=1e-12)  # straight: each pair along the heading
    np.testing.assert_allclose(plan.waypoints[0, :2], start, atol=0)
    assert len(plan.steps) % 2 == 0
    pair = np.linalg.norm(plan.waypoints[2, :2] - plan.waypoints[0, :2])
    # the even step count that comes closest: the miss is at most half a pair, and it is the real distance
    assert gp.miss <= pair / 2 + 1e-12
    assert gp.miss == pytest.approx(float(np.linalg.norm(plan.waypoints[-1, :2] - np.asarray(goal))), abs=1e-15)
    np.testing.assert_array_equal(gp.goal, np.asarray(goal, dtype=float))
    assert gp.fits and gp.steps_fit == len(plan.steps)


def test_plan_to_goal_step_count_is_the_nearest_even_count(planner):
    probe = planner.plan(GaitSpec(ab=1.35, hee=1.26, rock=ROCK, steps=2, heading=0.0))
    pair = float(np.linalg.norm(probe.waypoints[2, :2] - probe.waypoints[0, :2]))
    for k, frac in ((3, 0.4), (3, 0.6), (1, 0.2)):
        goal = ((k + frac) * pair, 0.0)
        gp = planner.plan_to_goal(ab=1.35, hee=1.26, rock=ROCK, start=(0, 0), goal=goal, base_xy=(0, 0), reach=5.0)
        assert len(gp.plan.steps) == 2 * (k + (1 if frac > 0.5 else 0))
    # a goal closer than half a pair (or at the start) still plans one pair, heading +y when there is no direction
    near = planner.plan_to_goal(ab=1.35, hee=1.26, rock=ROCK, start=(0, 0), goal=(0.1 * pair, 0.0), base_xy=(0, 0),
                                reach=5.0)
    assert len(near.plan.steps) == 2 and near.plan.spec.heading == 0.0
    same = planner.plan_to_goal(ab=1.35, hee=1.26, rock=ROCK, start=(0.2, 0.1), goal=(0.2, 0.1), base_xy=(0, 0),
                                reach=5.0)
    assert len(same.plan.steps) == 2 and same.plan.spec.heading == math.pi / 2


def test_plan_to_goal_passes_the_turn_and_tolerance(planner):
    gp = planner.plan_to_goal(ab=1.35, hee=1.26, rock=ROCK, start=(0, 0), goal=(0.0, 0.6), base_xy=(0, 0), reach=2.0,
                              turn_per_pair=0.05, tol=1e-9)
    assert gp.plan.spec.turn_per_pair == 0.05 and gp.plan.tol == 1e-9
    assert gp.plan.final_heading == pytest.approx(math.pi / 2 + len(gp.plan.steps) // 2 * 0.05)


def test_plan_to_goal_workspace_edges_and_messages(planner):
    kw = dict(ab=1.35, hee=1.26, rock=ROCK)
    for reach in (0.0, -1.0, float("inf"), float("nan")):
        with pytest.raises(ValueError, match=r"^reach must be a positive radius, got "):
            planner.plan_to_goal(**kw, start=(0, 0), goal=(0, 0.5), base_xy=(0, 0), reach=reach)
    with pytest.raises(ValueError) as e:
        planner.plan_to_goal(**kw, start=(0.0, 2.0), goal=(0, 0.5), base_xy=(0, 0.5), reach=1.0)
    assert str(e.value) == ("start [0.0, 2.0] is outside the workspace: 1.500 m from the robot base, reach 1.000 m")
    with pytest.raises(ValueError) as e:
        planner.plan_to_goal(**kw, start=(0, 0), goal=(3.0, 4.0), base_xy=(0, 0), reach=2.5)
    assert str(e.value) == "goal [3.0, 4.0] is outside the workspace: 5.000 m from the robot base, reach 2.500 m"
    # a goal exactly on the reach circle is inside
    planner.plan_to_goal(**kw, start=(0, 0), goal=(0.0, 0.5), base_xy=(0, 0), reach=0.5)
    tight = planner.plan_to_goal(**kw, start=(0, 0), goal=(0.0, 0.6), base_xy=(0.3, 0.3), reach=0.45)
    d = np.linalg.norm(tight.plan.waypoints[:, :2] - np.array([0.3, 0.3]), axis=1)
    first_out = int(np.nonzero(d > 0.45)[0][0])
    assert tight.steps_fit == first_out - 1 and not tight.fits
    from twin.model.planner import GoalPlan
    p = tight.plan
    assert GoalPlan(p, tight.goal, len(p.steps), 0.0).fits and not GoalPlan(p, tight.goal, len(p.steps) - 1, 0.0).fits


@pytest.mark.parametrize("turn", [math.radians(7), -math.radians(7)])
@pytest.mark.parametrize("first_sense", [-1, 1])
def test_turns_of_both_signs_keep_the_contact_and_the_lean(planner, turn, first_sense):
    plan = planner.plan(GaitSpec(ab=1.35, hee=1.26, rock=ROCK, steps=7, heading=0.3, turn_per_pair=turn,
                                 first_sense=first_sense, start=(0.2, -0.1)))
    assert [s.sense for s in plan.steps] == [first_sense, -first_sense] * 3 + [first_sense]
    for i, s in enumerate(plan.steps):
        assert s.index == i and s.heading == pytest.approx(0.3 + (i // 2) * turn, abs=1e-15)
        lean = s.apex[:2] - s.contact_start
        assert math.atan2(lean[1], lean[0]) == pytest.approx(s.heading, abs=1e-12)
        assert np.linalg.norm(lean) == pytest.approx(plan.rho_start, abs=1e-12)
        np.testing.assert_array_equal(s.apex, plan.waypoints[i])
        assert s.apex[2] == 1.26
        # the sweep: signed by the sense, the same size every step
        assert np.sign(s.sweep) == s.sense and abs(s.sweep) == pytest.approx(plan.sweep, abs=1e-12)
        assert s.phi_end == -s.phi_start and abs(s.phi_start) == ROCK
        if i + 1 < len(plan.steps):  # the contact G is the pivot of every relocation, turns included
            np.testing.assert_allclose(s.contact_end, plan.steps[i + 1].contact_start, atol=1e-13)
    # the turn: the pair after it is the pair before it rotated by the turn about the contact
    w = plan.waypoints[:, :2]
    d01, d23 = w[2] - w[0], w[4] - w[2]
    ang = math.atan2(d23[1], d23[0]) - math.atan2(d01[1], d01[0])
    assert ang == pytest.approx(turn, abs=1e-12)
    assert plan.final_heading == pytest.approx(0.3 + 3 * turn)
    assert plan.turn_jog == pytest.approx(2 * plan.rho_start * abs(math.sin(turn / 2)), abs=1e-15)


def test_first_sense_mirrors_the_plan(planner):
    a = planner.plan(GaitSpec(ab=1.35, hee=1.26, rock=ROCK, steps=4, heading=0.0, first_sense=-1))
    b = planner.plan(GaitSpec(ab=1.35, hee=1.26, rock=ROCK, steps=4, heading=0.0, first_sense=1))
    # heading along +x: the other first sense is the mirror image about the x axis
    np.testing.assert_allclose(b.waypoints[:, :2] * [1, -1], a.waypoints[:, :2], atol=1e-13)
    np.testing.assert_allclose(b.contact_trace() * [1, -1], a.contact_trace(), atol=1e-13)
    assert [s.phi_start for s in a.steps] == [-s.phi_start for s in b.steps]
    assert a.displacement == pytest.approx(b.displacement, abs=1e-14)


def test_plan_fields_against_the_kinematics(planner):
    kin = ConeKinematics(GEOM, 1.35)
    plan = planner.plan(GaitSpec(ab=1.35, hee=1.26, rock=ROCK, steps=3, heading=1.1, start=(0.3, 0.4)),
                        samples_per_step=17, tol=1e-10)
    assert (plan.rho_inner, plan.rho_outer) == kin.annulus(1.26)
    assert plan.tol == 1e-10 and plan.notes == ()
    assert plan.heading_change_per_step == pytest.approx(kin.heading_change(ROCK, -ROCK, 1.26, tol=1e-10), abs=1e-12)
    assert plan.contact_trace().shape == (3 * 17, 2) and plan.steps[0].contact.shape == (17, 2)
    np.testing.assert_array_equal(plan.contact_trace()[17:34], plan.steps[1].contact)
    for s in plan.steps:
        # the object at release: its contact where the step's trace starts, its heading psi_start
        cfg = kin.configuration(s.apex, s.psi_start, s.phi_start)
        np.testing.assert_allclose(cfg.contact[:2], s.contact_start, atol=1e-12)
        assert s.psi_start == pytest.approx(kin.psi_for_lean(s.phi_start, 1.26, s.heading), abs=1e-15)
        assert s.contact_start is s.contact[0] or np.array_equal(s.contact_start, s.contact[0])
        np.testing.assert_array_equal(s.contact_end, s.contact[-1])
    np.testing.assert_array_equal(plan.waypoints[0], [0.3, 0.4, 1.26])
    assert plan.displacement == pytest.approx(float(np.linalg.norm(plan.waypoints[-1, :2] - [0.3, 0.4])), abs=1e-15)
    assert plan.step_forward == pytest.approx(plan.displacement / 3, abs=1e-15)


def test_one_step_plan_and_spec_checks(planner):
    one = planner.plan(GaitSpec(ab=1.35, hee=1.26, rock=ROCK, steps=1))
    assert len(one.steps) == 1 and one.waypoints.shape == (2, 3) and math.isnan(one.first_pair_direction)
    assert one.final_heading == math.pi / 2  # no completed pair, no turn
    two = planner.plan(GaitSpec(ab=1.35, hee=1.26, rock=ROCK, steps=2, heading=0.0))
    assert not math.isnan(two.first_pair_direction)
    spec = GaitSpec(ab=1.35, hee=1.26, rock=ROCK, steps=1)
    assert (spec.heading, spec.turn_per_pair, spec.start, spec.first_sense) == (math.pi / 2, 0.0, (0.0, 0.0), -1)
    for bad in (0, -2, 2.0, "4"):
        with pytest.raises(ValueError) as e:
            GaitSpec(ab=1.35, hee=1.26, rock=ROCK, steps=bad)
        assert str(e.value) == f"steps must be a positive whole number, got {bad!r}"
    for bad in (0, 2, -2):
        with pytest.raises(ValueError) as e:
            GaitSpec(ab=1.35, hee=1.26, rock=ROCK, steps=2, first_sense=bad)
        assert str(e.value) == "first_sense must be +1 or -1"
    for name in ("heading", "turn_per_pair"):
        for bad in (float("nan"), float("inf")):
            with pytest.raises(ValueError) as e:
                GaitSpec(ab=1.35, hee=1.26, rock=ROCK, steps=2, **{name: bad})
            assert str(e.value) == f"{name} must be finite"


def test_swing_and_offset_figures_by_hand(planner):
    plan = planner.plan(GaitSpec(ab=1.35, hee=1.26, rock=ROCK, steps=6, heading=0.4, turn_per_pair=0.1))
    w = plan.waypoints[:, :2]
    worst = 0.0
    for i in range(6):
        first = (i // 2) * 2
        h = plan.steps[first].heading
        worst = max(worst, abs(float((w[i + 1] - w[first]) @ np.array([-math.sin(h), math.cos(h)]))))
    assert worst > 0 and plan.sideways_swing == pytest.approx(worst, abs=1e-15)
    side0 = np.array([-math.sin(0.4), math.cos(0.4)])
    assert plan.offset_from_start_line == pytest.approx(float(np.max(np.abs((w - w[0]) @ side0))), abs=1e-15)


def test_a_turn_of_one_radian_and_the_default_sampling(planner):
    plan = planner.plan(GaitSpec(ab=1.35, hee=1.26, rock=ROCK, steps=3, heading=0.0, turn_per_pair=1.0))
    assert plan.steps[0].contact.shape == (41, 2)
    assert plan.steps[2].heading == 1.0
    lean = plan.steps[2].apex[:2] - plan.steps[2].contact_start
    assert math.atan2(lean[1], lean[0]) == pytest.approx(1.0, abs=1e-12)


def test_plan_to_goal_takes_points_with_a_height(planner):
    """start / goal / base may be 3D points (an apex position): only x and y count."""
    flat = planner.plan_to_goal(ab=1.35, hee=1.26, rock=ROCK, start=(0.1, -0.05), goal=(0.5, 0.3), base_xy=(0.0, 0.1),
                                reach=2.0)
    tall = planner.plan_to_goal(ab=1.35, hee=1.26, rock=ROCK, start=(0.1, -0.05, 1.26), goal=(0.5, 0.3, 0.0),
                                base_xy=(0.0, 0.1, 0.9), reach=2.0)
    np.testing.assert_array_equal(tall.plan.waypoints, flat.plan.waypoints)
    assert tall.goal.shape == (2,) and tall.miss == flat.miss


class _MirroredKinematics:
    """The object's mirror image (reflected in the plane of its rod and disk axis, seen from the other side): the
    same leaf with its heading change and lean offset negated and the contact's v component flipped, so that its
    contact sweeps the other way as phi goes from +rock to -rock."""

    def __init__(self, kin):
        self._kin = kin

    def __getattr__(self, name):
        return getattr(self._kin, name)

    def heading_change(self, phi_a, phi_b, h, tol=None):
        return -self._kin.heading_change(phi_a, phi_b, h, tol=tol)

    def lean_offset_angle(self, phi, h):
        return -self._kin.lean_offset_angle(phi, h)

    def uv(self, phi, theta):
        u, v = self._kin.uv(phi, theta)
        return u, -v


class _MirrorPlanner(GaitPlanner):
    def kinematics(self, ab):
        return _MirroredKinematics(super().kinematics(ab))


@pytest.mark.parametrize("first_sense", [-1, 1])
def test_a_leaf_turning_the_other_way_walks_the_same(planner, first_sense):
    # a step's sense is the direction its contact sweeps: for an object whose leaf (from +rock to -rock) turns
    # the other way, the planner starts each step on the other side (phi_start of the other sign) and the walk
    # -- A' and the contacts -- is the same
    spec = GaitSpec(ab=1.35, hee=1.26, rock=ROCK, steps=5, heading=0.4, turn_per_pair=0.1, first_sense=first_sense)
    a, b = planner.plan(spec), _MirrorPlanner(GEOM).plan(spec)
    np.testing.assert_allclose(b.waypoints, a.waypoints, atol=1e-13)
    np.testing.assert_allclose(b.contact_trace(), a.contact_trace(), atol=1e-13)
    assert [s.phi_start for s in b.steps] == [-s.phi_start for s in a.steps]
    assert [s.sense for s in b.steps] == [s.sense for s in a.steps]
    assert b.sweep == pytest.approx(a.sweep, abs=1e-14)


def test_plan_to_goal_a_waypoint_exactly_on_the_reach_circle_is_inside(planner):
    # the base 1 m ahead, beyond the goal: the start (waypoint 0) is the farthest waypoint, exactly on the circle
    kw = dict(ab=1.35, hee=1.26, rock=ROCK, start=(0.0, 0.0), goal=(0.0, 0.25), base_xy=(0.0, 1.0))
    on = planner.plan_to_goal(**kw, reach=1.0)
    d = np.linalg.norm(on.plan.waypoints[:, :2] - np.array([0.0, 1.0]), axis=1)
    assert d[0] == 1.0 and np.all(d[1:] < 1.0)
    assert on.steps_fit == len(on.plan.steps) and on.fits
    with pytest.raises(ValueError, match="^start "):  # a hair less reach: the start is outside
        planner.plan_to_goal(**kw, reach=float(np.nextafter(1.0, 0.0)))


@pytest.mark.parametrize("rock", [math.radians(5), math.radians(14), math.radians(29)])
def test_sweep_is_the_angle_the_contact_turns_about_the_apex_foot(planner, rock):
    # at the release G lies straight behind A' (polar angle +-pi in the planner's frame, its sign a rounding's
    # matter: -pi at 5 and 29 deg, +pi at 14), so the sweep must be taken across the cut; checked against the
    # angle between A'G at the step's start and end
    plan = planner.plan(GaitSpec(ab=1.35, hee=1.26, rock=rock, steps=2, heading=0.0))
    st = plan.steps[0]
    a, b = st.contact[0] - st.apex[:2], st.contact[-1] - st.apex[:2]
    angle = math.acos(float(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    assert plan.sweep == pytest.approx(angle, abs=1e-9) and plan.sweep < 1.0
