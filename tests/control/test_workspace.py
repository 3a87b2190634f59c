"""twin.control.workspace: the walk's mean path, and the first point of the walk's band the arm cannot reach --
the workspace edge the live and dry runs check before any motion. The reach is checked against its own
definition (tool0's distance from the shoulder, the UR10's d1 above the base) computed here independently."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from twin.control.config import Workcell
from twin.control.workspace import expected_path, first_unreachable
from twin.model import ur10, ur10_fast

EPS = 2.0 ** -30
# the arm's base 0.9 m behind the origin, facing +y, on a 1 m pedestal (the twin's workcell); apex = tool0
# (tcp_offset 0), so the band is symmetric about x = 0 for a walk along y
WC = Workcell(base_position=(0.0, -0.9, 1.0), base_yaw=math.pi / 2, tcp_offset=(0.0, 0.0, 0.0), floor_height=0.0)
Q_REF = np.array([math.pi / 2, -1.2, 1.6, -1.9, -1.5708, 0.0])


def _segments(p):
    d = np.diff(p, axis=0)
    return np.hypot(d[:, 0], d[:, 1]), np.arctan2(d[:, 1], d[:, 0])


def test_expected_path_straight_points_every_spacing():
    p = expected_path((0.25, -0.5), 0.5, 0.5, spacing=0.125)
    assert p.shape == (5, 2)
    assert p[0].tolist() == [0.25, -0.5]
    lengths, angles = _segments(p)
    assert lengths == pytest.approx([0.125] * 4, abs=1e-15)
    assert angles == pytest.approx([0.5] * 4, abs=1e-12)
    assert expected_path((0, 0), 0.0, 0.5 + EPS, spacing=0.125).shape == (6, 2)  # a part spacing is a point more
    assert expected_path((0, 0), 0.0, 0.0, spacing=0.125).shape == (2, 2)  # never fewer than one segment
    # the defaults: every 0.02 m, straight
    p = expected_path(np.array([1.0, 2.0, 3.0]), math.pi / 2, 0.1)
    assert p.shape == (6, 2) and p[0].tolist() == [1.0, 2.0]
    lengths, angles = _segments(p)
    assert lengths == pytest.approx([0.02] * 5, abs=1e-15)
    assert angles == pytest.approx([math.pi / 2] * 5, abs=1e-12)


@pytest.mark.parametrize("turn", [0.25, -0.25])
def test_expected_path_turns_by_turn_per_pair_every_pair_length(turn):
    p = expected_path((0.0, 0.0), 0.0, 1.0, turn_per_pair=turn, pair_length=0.5, spacing=0.125)
    lengths, angles = _segments(p)
    assert lengths == pytest.approx([0.125] * 8, abs=1e-15)
    # each segment's heading is the turn per pair times the pairs walked by its end: turn x 0.125 / 0.5 a segment
    assert angles == pytest.approx([turn * 0.25 * (k + 1) for k in range(8)], abs=1e-12)
    # the default pair length: 0.03 m
    _, a = _segments(expected_path((0.0, 0.0), 0.0, 0.06, turn_per_pair=turn))
    assert a == pytest.approx([turn * 0.02 / 0.03 * (k + 1) for k in range(3)], abs=1e-12)
    # no pair length: no turn (and no division by zero)
    _, a = _segments(expected_path((0.0, 0.0), 0.0, 0.5, turn_per_pair=turn, pair_length=0.0, spacing=0.125))
    assert a == pytest.approx([0.0] * 4, abs=1e-15)


def _start(apex_xy=(0.0, 0.0), height=1.0):
    """tool0 (base frame) with its orientation at Q_REF, moved so that the apex (= tool0 here) is at apex_xy at
    `height`; the joints there; the apex (world)."""
    t = ur10_fast.fk(Q_REF, ur10.UR10)
    aw = np.array([apex_xy[0], apex_xy[1], height])
    t[:3, 3] = np.linalg.inv(WC.world_from_base())[:3, :3] @ aw + np.linalg.inv(WC.world_from_base())[:3, 3]
    q = ur10_fast.ik_nearest(t, Q_REF)
    return t, q, aw


def _shoulder_distance(aw) -> float:
    """tool0's distance from the shoulder (world): the base at (0, -0.9, 1), the shoulder d1 above it."""
    return float(np.linalg.norm(np.asarray(aw) - np.array([0.0, -0.9, 1.0 + ur10.UR10.d1])))


def _first_out(points, reach) -> int:
    return next(k for k, a in enumerate(points) if _shoulder_distance(a) > reach)


def test_first_unreachable_none_inside_the_reach():
    tool, q, aw = _start()
    assert first_unreachable(WC, tool, q, aw, np.array([[0.0, 0.0], [0.0, 0.1], [0.05, 0.2]])) is None
    assert first_unreachable(WC, tool, q, aw, np.array([0.1, 0.1])) is None  # a goal


def test_first_unreachable_goal_walked_in_steps_of_at_most_2_cm():
    tool, q, aw = _start()
    goal = np.array([0.0, 1.0])
    s, at, why = first_unreachable(WC, tool, q, aw, goal, swing=0.0)
    # the independent expectation: the straight line from the start in ceil(1 / 0.02) = 50 equal steps, the first
    # point farther than the reach from the shoulder
    line = [np.array([0.0, y, 1.0]) for y in np.linspace(0.0, 1.0, 51)]
    k = _first_out(line, WC.reach)
    assert at == pytest.approx(line[k], abs=1e-12)
    assert s == pytest.approx(0.02 * k, abs=1e-12)
    assert why == f"tool0 {_shoulder_distance(line[k]):.2f} m from the shoulder (reach {WC.reach} m)"
    # a goal 1.01 m away: 51 steps, not 50
    s2, at2, _ = first_unreachable(WC, tool, q, aw, np.array([0.0, 1.01]), swing=0.0)
    line2 = [np.array([0.0, y, 1.0]) for y in np.linspace(0.0, 1.01, 52)]
    k2 = _first_out(line2, WC.reach)
    assert at2 == pytest.approx(line2[k2], abs=1e-12) and s2 == pytest.approx(1.01 / 51 * k2, abs=1e-12)


def test_first_unreachable_reach_is_the_workcell_s():
    tool, q, aw = _start()
    path = np.array([[0.0, 0.02 * k] for k in range(60)])
    line = [np.array([0.0, y, 1.0]) for y, in path[:, 1:]]
    for reach in (1.1, 1.2, 1.25):
        wc = dataclasses.replace(WC, reach=reach)
        s, at, why = first_unreachable(wc, tool, q, aw, path, swing=0.0)
        k = _first_out(line, reach)
        assert at == pytest.approx(line[k], abs=1e-12) and s == pytest.approx(0.02 * k, abs=1e-12), reach
        assert why.endswith(f"(reach {reach} m)")


def test_first_unreachable_the_swing_both_sides():
    # a walk along +y from the base: the band's sides are at x = -swing and x = +swing, equally far from the
    # shoulder; the left one (of the walking direction) is checked first
    tool, q, aw = _start()
    path = np.array([[0.0, 0.02 * k] for k in range(60)])
    centre = first_unreachable(WC, tool, q, aw, path, swing=0.0)
    for swing in (0.3, 0.08):
        s, at, why = first_unreachable(WC, tool, q, aw, path, swing=swing)
        band = [np.array([x, y, 1.0]) for y in path[:, 1] for x in (0.0, -swing, swing)]
        k = _first_out(band, WC.reach)
        assert at == pytest.approx(band[k], abs=1e-12), swing
        assert s == pytest.approx(0.02 * (k // 3), abs=1e-12) and s <= centre[0]
        if swing == 0.3:  # both sides out well before the centre
            assert at[0] == pytest.approx(-swing, abs=1e-12) and s < centre[0] - 0.02
    # walking along -y (towards the base): the left side is +x
    back = np.array([[0.0, 0.2 - 0.02 * k] for k in range(11)])
    _, at, _ = first_unreachable(WC, tool, q, aw, back, swing=0.6)
    assert at[0] == pytest.approx(0.6, abs=1e-12)
    # the default swing is 8 cm
    assert first_unreachable(WC, tool, q, aw, path)[1] == pytest.approx(
        first_unreachable(WC, tool, q, aw, path, swing=0.08)[1], abs=1e-12)


def test_first_unreachable_without_an_ik_solution():
    # a workcell claiming more reach than the arm has: the distance test passes, the IK finds no pose
    wc = dataclasses.replace(WC, reach=1.4)
    tool, q, aw = _start()
    path = np.array([[0.0, 0.05 * k] for k in range(40)])
    s, at, why = first_unreachable(wc, tool, q, aw, path, swing=0.0)
    assert why == "no IK solution"
    assert 1.25 < _shoulder_distance(at) <= 1.4  # past what the arm reaches (about 1.3 m), within the claimed
    assert s == pytest.approx(at[1], abs=1e-12)
    with pytest.raises(ValueError):
        t = tool.copy()
        t[:3, 3] = np.linalg.inv(WC.world_from_base())[:3, :3] @ at + np.linalg.inv(WC.world_from_base())[:3, 3]
        ur10_fast.ik_nearest(t, q)


def test_first_unreachable_ur10e_uses_its_own_parameters():
    wc = dataclasses.replace(WC, arm="ur10e", reach=1.2)
    tool, q, aw = _start()
    path = np.array([[0.0, 0.02 * k] for k in range(60)])
    s, at, why = first_unreachable(wc, tool, q, aw, path, swing=0.0)
    shoulder = np.array([0.0, -0.9, 1.0 + ur10.UR10E.d1])
    dist = float(np.linalg.norm(at - shoulder))
    assert dist > 1.2 and why == f"tool0 {dist:.2f} m from the shoulder (reach 1.2 m)"


def test_first_unreachable_measures_tool0_not_the_apex():
    # the twin's cage: the apex 0.2 m along tool0's z; the reach is tool0's distance from the shoulder
    wc = dataclasses.replace(WC, tcp_offset=(0.0, 0.0, 0.2))
    t = ur10_fast.fk(Q_REF, ur10.UR10)
    t_bw = np.linalg.inv(wc.world_from_base())
    t_wb = wc.world_from_base()
    aw0 = np.array([0.05, -0.1, 1.0])
    t[:3, 3] = t_bw[:3, :3] @ aw0 + t_bw[:3, 3] - t[:3, :3] @ np.array([0.0, 0.0, 0.2])
    q = ur10_fast.ik_nearest(t, Q_REF)
    path = np.array([[0.05, -0.1 + 0.002 * k] for k in range(300)])
    s, at, why = first_unreachable(wc, t, q, aw0, path, swing=0.0)
    tool_w = [t_wb[:3, :3] @ (t_bw[:3, :3] @ np.array([x, y, 1.0]) + t_bw[:3, 3] - t[:3, :3] @ [0, 0, 0.2])
              + t_wb[:3, 3] for x, y in path]
    k = _first_out(tool_w, wc.reach)
    assert at == pytest.approx([*path[k], 1.0], abs=1e-12) and s == pytest.approx(0.002 * k, abs=1e-12)
    assert why == f"tool0 {_shoulder_distance(tool_w[k]):.2f} m from the shoulder (reach 1.2 m)"
    # the apex's own distance would have put the edge elsewhere
    assert _first_out([np.array([x, y, 1.0]) for x, y in path], wc.reach) != k


def test_first_unreachable_goal_from_a_start_off_the_origin():
    aw0 = (0.05, -0.1)
    tool, q, aw = _start(aw0)
    goal = np.array([0.05, 0.9])
    s, at, why = first_unreachable(WC, tool, q, aw, goal, swing=0.0)
    line = [np.array([0.05, y, 1.0]) for y in np.linspace(-0.1, 0.9, 51)]  # 1 m in 50 steps
    k = _first_out(line, WC.reach)
    assert at == pytest.approx(line[k], abs=1e-12) and s == pytest.approx(0.02 * k, abs=1e-12)
    # a goal less than one 2 cm step away is one step: with the edge 3 mm past the start and the goal 15 mm,
    # the goal is reported (not a point between)
    lo, hi = 0.0, 0.9
    for _ in range(60):  # the edge along x = 0.05, by bisection on the shoulder distance
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _shoulder_distance([0.05, mid, 1.0]) <= WC.reach else (lo, mid)
    y0 = hi - 0.003
    tool2, q2, aw2 = _start((0.05, y0))
    s, at, _ = first_unreachable(WC, tool2, q2, aw2, np.array([0.05, y0 + 0.015]), swing=0.0)
    assert at == pytest.approx([0.05, y0 + 0.015, 1.0], abs=1e-12) and s == pytest.approx(0.015, abs=1e-12)


def test_first_unreachable_sides_follow_the_path_s_direction_at_each_point():
    tool, q, aw = _start()
    # the sides of a point are across the path there: from its neighbours (at the ends: the one neighbour)
    for path in ([[0.0, 0.0], [0.0, 0.05]], [[0.0, 0.0], [0.0, 0.05], [0.05, 0.05]]):
        s, at, _ = first_unreachable(WC, tool, q, aw, np.array(path), swing=0.8)
        assert s == 0.0 and at == pytest.approx([-0.8, 0.0, 1.0], abs=1e-12), path
    # at the last point of a path with a bend before it: across the last segment only (the earlier points' sides
    # are within reach, the last one's x sides are not)
    s, at, _ = first_unreachable(WC, tool, q, aw, np.array([[-0.05, -0.25], [0.0, 0.0], [0.0, 0.25]]), swing=0.4)
    assert at == pytest.approx([-0.4, 0.25, 1.0], abs=1e-12)
    assert s == pytest.approx(math.hypot(0.05, 0.25) + 0.25, abs=1e-12)
    # no direction (a path standing still): the sides are along y
    s, at, _ = first_unreachable(WC, tool, q, aw, np.array([[0.0, 0.0], [0.0, 0.0]]), swing=0.8)
    assert at == pytest.approx([0.0, 0.8, 1.0], abs=1e-12)


def test_first_unreachable_ur10e_shoulder_decides_the_edge():
    # the UR10e's shoulder is 54 mm higher than the UR10's: with points every 2 mm, the edge moves
    tool, q, aw = _start()
    path = np.array([[0.0, 0.002 * k] for k in range(200)])
    got = {}
    for arm, params in (("ur10", ur10.UR10), ("ur10e", ur10.UR10E)):
        wc = dataclasses.replace(WC, arm=arm)
        s, at, _ = first_unreachable(wc, tool, q, aw, path, swing=0.0)
        shoulder = np.array([0.0, -0.9, 1.0 + params.d1])
        k = next(i for i, (x, y) in enumerate(path) if np.linalg.norm([x, y, 1.0] - shoulder) > 1.2)
        assert s == pytest.approx(0.002 * k, abs=1e-12), arm
        got[arm] = s
    assert got["ur10e"] < got["ur10"]


def test_first_unreachable_checks_the_right_side_too():
    # a walk along +y at x = 0.3: its right side (+x) is farther from the base than its left and goes out first
    tool, q, aw = _start((0.3, 0.0))
    path = np.array([[0.3, 0.02 * k] for k in range(40)])
    s, at, _ = first_unreachable(WC, tool, q, aw, path, swing=0.2)
    band = [np.array([x, y, 1.0]) for y in path[:, 1] for x in (0.3, 0.1, 0.5)]
    k = _first_out(band, WC.reach)
    assert at == pytest.approx(band[k], abs=1e-12) and at[0] == pytest.approx(0.5, abs=1e-12)


def test_first_unreachable_uses_the_workcell_arm_s_ik():
    # claiming more reach than either arm has, the edge is where the workcell's arm has no IK solution; the UR10
    # and the UR10e differ there (their wrists), so the other arm's IK would put it elsewhere
    tool, q, aw = _start()
    t_bw = np.linalg.inv(WC.world_from_base())
    path = np.array([[0.0, 0.001 * k] for k in range(480)])

    def first_without_ik(params):
        for k, (x, y) in enumerate(path):
            t = tool.copy()
            t[:3, 3] = t_bw[:3, :3] @ np.array([x, y, 1.0]) + t_bw[:3, 3]
            try:
                ur10_fast.ik_nearest(t, q, params)
            except ValueError:
                return k
    k10, k10e = first_without_ik(ur10.UR10), first_without_ik(ur10.UR10E)
    assert k10 is not None and k10e is not None and k10 != k10e
    for arm, k in (("ur10", k10), ("ur10e", k10e)):
        s, at, why = first_unreachable(dataclasses.replace(WC, arm=arm, reach=1.4), tool, q, aw, path, swing=0.0)
        assert why == "no IK solution" and s == pytest.approx(0.001 * k, abs=1e-12), arm


def test_first_unreachable_a_point_exactly_at_the_reach_is_inside():
    tool, q, aw = _start()
    wc0 = WC
    t_bw = np.linalg.inv(wc0.world_from_base())
    tcp = np.asarray(wc0.tcp_offset, dtype=float)
    shoulder = np.array([0.0, 0.0, ur10.UR10.d1])
    aw1 = np.array([0.0, 0.25, 1.0])
    ab = t_bw[:3, :3] @ aw1 + t_bw[:3, 3]  # tool0 there, as the check computes it
    dist = float(np.linalg.norm(ab - tool[:3, :3] @ tcp - shoulder))
    wc = dataclasses.replace(WC, reach=dist)
    assert first_unreachable(wc, tool, q, aw, np.array([[0.0, 0.0], [0.0, 0.25]]), swing=0.0) is None
    wc = dataclasses.replace(WC, reach=float(np.nextafter(dist, 0.0)))
    assert first_unreachable(wc, tool, q, aw, np.array([[0.0, 0.0], [0.0, 0.25]]), swing=0.0)[1] == pytest.approx(aw1)


# ---- the pedestal: the object's distance from what the arm stands on ------------------------------------------
from twin.control.workspace import box_distance, object_distance, pedestal_clearance  # noqa: E402

BOX = Workcell(base_position=(1.0, 2.0, 1.0), pedestal_half_size=(0.2, 0.1))  # x 0.8..1.2, y 1.9..2.1


def _square(cx, cy, half, z=0.0):
    return np.array([[cx + half, cy + half, z], [cx - half, cy + half, z], [cx - half, cy - half, z],
                     [cx + half, cy - half, z]])


def test_box_distance_against_closed_forms():
    # a square beside the box along +x: the gap between the facing sides
    assert box_distance(_square(1.5, 2.0, 0.1), BOX) == pytest.approx(0.2, abs=1e-12)
    # off a corner: the corner-to-corner distance
    assert box_distance(_square(1.4, 2.3, 0.1), BOX) == pytest.approx(math.hypot(0.1, 0.1), abs=1e-12)
    # a shape whose edge passes a box corner closer than any of its vertices (a big diamond)
    diamond = np.array([[1.5, 2.6, 0.0], [1.5 - 0.4, 2.2, 0.0], [1.5, 1.8, 0.0], [1.9, 2.2, 0.0]])
    # the edge (1.1, 2.2) -> (1.5, 1.8), i.e. x + y = 3.3, against the corner (1.2, 2.1): (3.3 - 3.3) / sqrt 2 = 0
    assert box_distance(diamond, BOX) == pytest.approx(0.0, abs=1e-12)
    moved = diamond + np.array([0.1, 0.0, 0.0])  # x + y = 3.4: 0.1 / sqrt 2 from the corner
    assert box_distance(moved, BOX) == pytest.approx(0.1 / math.sqrt(2), abs=1e-12)
    # overlapping: the vertex (1.17, 2.08) 0.03 inside the +x face and 0.02 inside the +y face: 0.02 deep
    assert box_distance(_square(1.25, 2.0, 0.08), BOX) == pytest.approx(-0.02, abs=1e-12)
    # a box corner inside a shape whose vertices are all outside the box
    assert box_distance(_square(1.3, 2.2, 0.15), BOX) < 0
    # a rod (a polyline) right across the box with both ends outside: overlapping, not the ends' distance
    rod = np.array([[0.5, 2.0, 0.1], [1.5, 2.0, 0.1]])
    assert box_distance(rod, BOX, closed=False) <= 0.0
    assert box_distance(rod + np.array([0.0, 0.3, 0.0]), BOX, closed=False) == pytest.approx(0.2, abs=1e-12)
    # above the box's top, or no pedestal: nothing to keep clear of
    assert box_distance(_square(1.0, 2.0, 0.05, z=1.5), BOX) == math.inf
    assert box_distance(_square(1.0, 2.0, 0.05), dataclasses.replace(BOX, pedestal_half_size=None)) == math.inf


def test_object_distance_is_a_lower_bound_of_the_twins_collision_distance():
    """Against PyBullet's own closest-point query between the twin's object (rim disk, rod and supports, built from
    the URDF) and its pedestal, over random configurations near the pedestal: where they are apart, never over
    PyBullet's distance (the sampled rim's chords: sub-millimetre); an overlap always seen as one (its depth is
    only about right); and how much under the distance the bound is stays what docs/gait.md reports (the hull's
    wedges between the rod and the rim)."""
    import pybullet as p

    from twin.sim.scene import Scene
    from twin.sim.scene_config import SceneConfig

    cfg = SceneConfig()
    rng = np.random.default_rng(7)
    pairs = []
    with Scene(cfg) as sc:
        wc = Workcell(base_position=cfg.arm_base_position, pedestal_half_size=cfg.pedestal_half_size)
        while len(pairs) < 120:
            apex = np.array([rng.uniform(-0.5, 0.8), rng.uniform(-0.6, -0.2), rng.uniform(1.1, 1.3)])
            try:
                conf = sc.kin.rest_configuration(apex, math.radians(rng.uniform(-16, 16)),
                                                 math.radians(rng.uniform(-60, 60)))
            except ValueError:
                continue
            sc.set_object_pose(conf.rotation, conf.disk_centre)
            cps = p.getClosestPoints(sc.object, sc.pedestal, distance=0.3, physicsClientId=sc.client)
            if not cps:
                continue
            pairs.append((object_distance(conf, sc.kin.geometry, wc), min(c[8] for c in cps)))
    ours, pb = np.array(pairs).T
    near = pb > 0
    assert np.all(ours[near] <= pb[near] + 1e-3)
    assert np.all(ours[pb < 0] < 0)
    assert near.sum() > 30
    assert np.median(pb[near] - ours[near]) < 0.08  # the bound's slack (0.04 m median over this sample)


def test_pedestal_clearance_over_a_swing_is_the_nearest_of_its_configurations():
    from twin.model.geometry import load_preset
    from twin.model.kinematics import ConeKinematics

    kin = ConeKinematics(load_preset("cad_1p04kg").geometry, 1.35)
    wc = Workcell()
    apex = np.array([0.4, -0.4, 1.26])
    psi = kin.psi_for_lean(0.25, 1.26, 0.0)
    swing = pedestal_clearance(kin, wc, apex, psi, 0.25, -0.25, n_phi=5)
    each = [object_distance(kin.configuration(apex, psi + kin.heading_change(0.25, f, 1.26), f), kin.geometry, wc)
            for f in np.linspace(0.25, -0.25, 5)]
    assert swing == min(each)
    assert pedestal_clearance(kin, dataclasses.replace(wc, pedestal_half_size=None), apex, psi, 0.25, -0.25) == math.inf


# ---- the pedestal distances against an independent geometry library (shapely / GEOS) ---------------------------
shapely = pytest.importorskip("shapely")
from shapely.geometry import LineString, Point, Polygon  # noqa: E402
from shapely.geometry import box as shapely_box  # noqa: E402

from twin.control.workspace import RIM_SAMPLES, rim_points  # noqa: E402


def _box_shape(wc: Workcell):
    bx, by = wc.base_position[:2]
    hx, hy = wc.pedestal_half_size
    return shapely_box(bx - hx, by - hy, bx + hx, by + hy)


def _reference(xy: np.ndarray, wc: Workcell, closed: bool) -> float:
    """What box_distance promises, from shapely's predicates and distances: apart, the distance; overlapping, minus
    the deepest of the shape's vertices inside the box (their distance to the box's boundary) and the box's corners
    inside the shape (their distance to the shape's boundary), 0 where only edges cross."""
    box = _box_shape(wc)
    shape = Polygon(xy) if closed else LineString(xy)
    if not shape.intersects(box):
        return shape.distance(box)
    depth = [box.exterior.distance(Point(p)) for p in xy if box.covers(Point(p))]
    if closed:
        depth += [shape.exterior.distance(Point(c)) for c in box.exterior.coords[:-1] if shape.covers(Point(c))]
    return -max(depth, default=0.0)


@pytest.mark.parametrize("half", [(0.15, 0.1), (0.1, 0.25)])
@pytest.mark.parametrize("closed", [True, False])
def test_box_distance_matches_shapely_over_random_shapes(closed, half):
    """Random convex shapes (either winding) and polylines round a box (wider along x, then along y): apart, near,
    overlapping a little or a lot, crossing it with every vertex outside."""
    from scipy.spatial import ConvexHull

    wc = Workcell(base_position=(0.3, -0.8, 1.0), pedestal_half_size=half)
    rng = np.random.default_rng((11 if closed else 12) + int(100 * half[1]))
    kinds = {"apart": 0, "overlap": 0, "edges only": 0}
    for k in range(600):
        centre = np.array(wc.base_position[:2]) + rng.uniform(-0.6, 0.6, 2)
        spread = rng.uniform(0.02, 0.5, 2)
        pts = centre + rng.normal(size=(rng.integers(3, 12), 2)) * spread
        if k % 5 == 0:  # long and thin: crosses the box with its vertices outside
            d = rng.normal(size=2)
            pts = centre + np.outer(rng.uniform(-0.8, 0.8, 4), d / np.linalg.norm(d)) + rng.normal(size=(4, 2)) * 0.01
        if closed:
            try:
                pts = pts[ConvexHull(pts).vertices]
            except Exception:  # degenerate (collinear) draw
                continue
            if k % 2:
                pts = pts[::-1]  # clockwise
        z = rng.uniform(0.0, 0.9, (len(pts), 1))
        got = box_distance(np.hstack([pts, z]), wc, closed=closed)
        want = _reference(pts, wc, closed)
        assert got == pytest.approx(want, abs=1e-12), (k, pts.tolist())
        kinds["apart" if want > 0 else ("overlap" if want < 0 else "edges only")] += 1
    assert min(kinds.values()) >= (5 if closed else 10), kinds  # every case drawn


def test_box_distance_collinear_with_a_face_but_beyond_it_is_apart():
    # a polyline whose first segment lies on the line of the box's +y face, beyond its end, the rest outside: the
    # segments touch nothing (collinear is not crossing unless they overlap); the nearest is that segment's end
    wc = Workcell(base_position=(0.0, 0.0, 1.0), pedestal_half_size=(0.2, 0.1))
    line = np.array([[0.3, 0.1, 0.0], [0.5, 0.1, 0.0], [0.5, -0.6, 0.0], [-0.7, -0.6, 0.0]])
    assert box_distance(line, wc, closed=False) == pytest.approx(0.1, abs=1e-12)
    assert _reference(line[:, :2], wc, False) == pytest.approx(0.1, abs=1e-12)


def test_box_distance_the_box_s_top_is_the_base_height_above_the_floor():
    # heights are above the floor; the box's top is the base's height less the floor's: a shape between the two
    # heights is beside the box, one at the top or over it is not
    wc = Workcell(base_position=(1.0, 2.0, 1.0), pedestal_half_size=(0.2, 0.1), floor_height=0.05)
    assert box_distance(_square(1.5, 2.0, 0.1, z=0.97), wc) == math.inf  # above the top (0.95)
    assert box_distance(_square(1.5, 2.0, 0.1, z=0.93), wc) == pytest.approx(0.2, abs=1e-12)
    assert box_distance(_square(1.5, 2.0, 0.1, z=0.95), wc) == math.inf  # standing on the top's height


def test_rim_points_are_the_rim_circle_evenly_from_b():
    from types import SimpleNamespace

    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 90 deg about z
    conf = SimpleNamespace(rotation=rot, disk_centre=np.array([1.0, 2.0, 0.3]))
    pts = rim_points(conf, 0.35, 8)
    assert pts.shape == (8, 3)
    assert np.allclose(pts[0], [1.0, 2.35, 0.3], atol=1e-15)  # body +x (B's side) first
    chords = np.linalg.norm(np.diff(np.vstack([pts, pts[:1]]), axis=0), axis=1)
    assert np.allclose(chords, 2 * 0.35 * math.sin(math.pi / 8), atol=1e-15)  # evenly round, no point twice
    assert np.allclose(np.linalg.norm(pts - conf.disk_centre, axis=1), 0.35, atol=1e-15)
    assert len(rim_points(conf, 0.35)) == RIM_SAMPLES


def _object_reference(conf, geom, wc: Workcell, n_dense: int = 2000) -> tuple[float, float]:
    """(the bound object_distance describes, the skeleton's distance), both from dense samples and shapely: the
    convex hull of the rim and of the rod below the box's top, less the thicker tube, and the rod above the top
    in 3D less its radius; the skeleton: the rim's and the whole rod's own distances (3D: the box stands from the
    floor to its top), each less its tube's radius."""
    bx, by, bz = wc.base_position
    hx, hy = wc.pedestal_half_size
    top = bz - wc.floor_height
    rot, c = np.asarray(conf.rotation), np.asarray(conf.disk_centre)
    a = np.linspace(0.0, 2 * math.pi, n_dense, endpoint=False)
    rim = (np.stack([geom.rim_radius * np.cos(a), geom.rim_radius * np.sin(a), 0 * a], axis=1) @ rot.T) + c
    b, u = c + rot @ geom.b_body, rot @ geom.rod_direction
    rod = b + np.linspace(0.0, geom.rod_length, n_dense)[:, None] * u

    def box3(p):
        ex = np.maximum(np.abs(p[:, 0] - bx) - hx, 0.0)
        ey = np.maximum(np.abs(p[:, 1] - by) - hy, 0.0)
        ez = np.maximum(p[:, 2] - top, 0.0)
        return np.sqrt(ex * ex + ey * ey + ez * ez)

    low = rod[rod[:, 2] < top]
    hull = Polygon(np.vstack([rim, low])[:, :2]).convex_hull if len(low) else Polygon(rim[:, :2]).convex_hull
    box = _box_shape(wc)
    thick = 0.5 * max(geom.rim_tube_diameter, geom.rod_diameter)
    if hull.intersects(box):
        hull_d = -1.0  # overlapping: only the sign is promised
    else:
        hull_d = hull.distance(box) - thick
    high = rod[rod[:, 2] >= top]
    bound = min(hull_d, float(box3(high).min()) - 0.5 * geom.rod_diameter) if len(high) else hull_d
    skeleton = min(float(box3(rim).min()) - 0.5 * geom.rim_tube_diameter,
                   float(box3(rod).min()) - 0.5 * geom.rod_diameter)
    return bound, skeleton


def test_object_distance_matches_the_hull_it_describes_over_random_poses():
    """Random object poses round a box (the rod crossing the box's top, passing over it, the rim beside it): the
    distance object_distance gives is the one its docstring describes, within the rim's sampling (72 chords: 0.3
    mm sagitta); never over the skeleton's own distance by more than that; and overlaps are overlaps. (Before
    the rod above the box's top was minimised along it, its 33 samples stood up to 1 mm over the skeleton.)"""
    from types import SimpleNamespace

    from scipy.spatial.transform import Rotation

    from twin.model.geometry import load_preset

    geom = load_preset("cad_1p04kg").geometry
    wc = Workcell(base_position=(0.0, -0.9, 1.0), pedestal_half_size=(0.15, 0.15), floor_height=0.01)
    rng = np.random.default_rng(3)
    seen = {"apart": 0, "overlap": 0, "over the top": 0}
    for k in range(300):
        tilt = rng.uniform(0.1, 0.6)
        rot = Rotation.from_euler("zxz", [rng.uniform(-math.pi, math.pi), tilt, rng.uniform(-math.pi, math.pi)])
        m = rot.as_matrix()
        c = np.array([rng.uniform(-1.2, 1.2), -0.9 + rng.uniform(-1.2, 1.2), 0.0])
        c[2] = geom.rim_radius * math.sin(tilt) + 0.01  # the rim's lowest point on the floor
        conf = SimpleNamespace(rotation=m, disk_centre=c)
        got = object_distance(conf, geom, wc)
        bound, skeleton = _object_reference(conf, geom, wc)
        assert got <= skeleton + 3.5e-4, k
        if bound < 0:
            assert got < 0, k
            seen["overlap"] += 1
        else:
            assert got == pytest.approx(bound, abs=5e-4), k
            seen["apart"] += 1
            top_rod = (np.asarray(c) + m @ geom.b_body + geom.rod_length * (m @ geom.rod_direction))
            if top_rod[2] > wc.base_position[2] and abs(top_rod[0]) < 0.4 and abs(top_rod[1] + 0.9) < 0.4:
                seen["over the top"] += 1
    assert min(seen.values()) >= 5, seen


def test_object_distance_samples_the_rim_n_times():
    # the rim beside the box, nearest to a face: an octagon inscribed in it stands further off than 72 chords
    from types import SimpleNamespace

    from twin.model.geometry import load_preset

    geom = load_preset("cad_1p04kg").geometry
    wc = Workcell(base_position=(0.0, 0.0, 1.0), pedestal_half_size=(0.15, 0.15))
    a = math.radians(200.0)  # the rod leans away from the box (-x): the rim is what is nearest
    rot = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
    conf = SimpleNamespace(rotation=rot, disk_centre=np.array([0.15 + 0.35 + 0.1, 0.0, 0.0]))
    fine, coarse = object_distance(conf, geom, wc, n=720), object_distance(conf, geom, wc, n=8)
    assert fine == pytest.approx(0.1 - 0.0045, abs=1e-4)
    assert coarse > fine + 0.005


@pytest.mark.parametrize("apex_xy, lean", [((0.0, -0.3), math.pi), ((0.4, -0.4), math.pi)])
def test_pedestal_clearance_turns_the_heading_with_the_roll_and_samples_n_phi(apex_xy, lean):
    # the first: nearest at the swing's end, where the heading has turned (by the rolling kinematics' sign);
    # the second: nearest mid-swing, which two samples (the ends) cannot see and 21 do
    from twin.model.geometry import load_preset
    from twin.model.kinematics import ConeKinematics

    kin = ConeKinematics(load_preset("cad_1p04kg").geometry, 1.35)
    wc = Workcell()
    apex = np.array([*apex_xy, 1.26])
    psi = kin.psi_for_lean(0.25, 1.26, lean)

    def at(f):
        return object_distance(kin.configuration(apex, psi + kin.heading_change(0.25, f, 1.26), f), kin.geometry, wc)

    ends = pedestal_clearance(kin, wc, apex, psi, 0.25, -0.25, n_phi=2)
    assert ends == min(at(0.25), at(-0.25))
    fine = pedestal_clearance(kin, wc, apex, psi, 0.25, -0.25, n_phi=21)
    assert fine == min(at(float(f)) for f in np.linspace(0.25, -0.25, 21))
    if apex_xy == (0.4, -0.4):
        assert fine < ends - 1e-4
    else:
        assert ends == at(-0.25) < at(0.25) - 0.05


def test_segment_box_distance_against_closed_forms_and_dense_samples():
    from twin.control.workspace import _segment_box_distance as seg

    c, h, top = (1.0, 2.0), (0.2, 0.1), 1.0
    # parallel to the +x face, 0.3 off it, below the top: 0.3; over the top by 0.2: 0.2; through the box: 0
    assert seg([1.5, 1.5, 0.5], [0.0, 1.0, 0.0], 0.0, 1.0, c, h, top) == pytest.approx(0.3, abs=1e-15)
    assert seg([1.0, 1.5, 1.2], [0.0, 1.0, 0.0], 0.0, 1.0, c, h, top) == pytest.approx(0.2, abs=1e-15)
    assert seg([0.5, 2.0, 0.5], [1.0, 0.0, 0.0], 0.0, 1.0, c, h, top) == 0.0
    # diagonally past the vertical edge (1.2, 2.1): the line x + y = 3.5 is 0.2 / sqrt 2 from it
    u = np.array([1.0, -1.0, 0.0]) / math.sqrt(2)
    assert seg([1.2, 2.3, 0.5], u, -1.0, 1.0, c, h, top) == pytest.approx(0.2 / math.sqrt(2), abs=1e-15)
    # only the segment, not its line: the nearest end
    assert seg([1.5, 2.0, 0.5], [1.0, 0.0, 0.0], 0.0, 1.0, c, h, top) == pytest.approx(0.3, abs=1e-15)
    assert seg([1.5, 2.0, 0.5], [1.0, 0.0, 0.0], 0.2, 0.2, c, h, top) == pytest.approx(0.5, abs=1e-15)
    rng = np.random.default_rng(5)
    for _ in range(120):
        b = np.array([*c, 0.0]) + rng.uniform(-1.0, 1.0, 3) * [0.8, 0.8, 1.0] + [0, 0, 1.0]
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        if rng.random() < 0.2:
            u[rng.integers(0, 3)] = 0.0  # along a face's plane
            u /= np.linalg.norm(u)
        s = np.linspace(0.0, 1.0, 100001)
        p = b + s[:, None] * u
        ex = np.maximum(np.abs(p[:, 0] - c[0]) - h[0], 0.0)
        ey = np.maximum(np.abs(p[:, 1] - c[1]) - h[1], 0.0)
        ez = np.maximum(p[:, 2] - top, 0.0)
        dense = float(np.sqrt(ex * ex + ey * ey + ez * ez).min())
        got = seg(b, u, 0.0, 1.0, c, h, top)
        assert got <= dense + 1e-12
        assert got == pytest.approx(dense, abs=1e-5)  # the samples 10 um apart
