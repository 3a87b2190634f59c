"""twin.control.relocation: the apex's path (arc about the contact's vertical, chord), the ring's lead, and the
joint-path planner's duration (the shortest within the caps) -- checked against geometry and the arm's FK."""
from __future__ import annotations

import math

import numpy as np
import pytest

from twin.control.config import Workcell
from twin.control.relocation import JointPathPlanner, Relocation, Unreachable
from twin.model import ur10, ur10_fast
from twin.model.gait import rotate_about

DOWN = np.diag([1.0, -1.0, -1.0])  # tool z pointing down (base frame)


def _move(path="arc", angle=math.radians(12.0), duration=0.8, push_mass=0.0, pivot=(0.05, 0.02)):
    apex0 = np.array([0.0, 0.0, 1.26])
    rod0 = np.array([0.3, 0.0, 1.0]) / math.hypot(0.3, 1.0)
    force0 = np.array([-4.0, 1.0, 2.0])
    return Relocation(index=1, t_zero=0.0, t_start=0.1, duration=duration, angle=angle, delta=abs(angle), turn=0.0,
                      amplitude=0.24, path=path, pivot=np.array(pivot), apex0=apex0, rod0=rod0, force0=force0,
                      hole0=apex0 + np.array([0.01, -0.02, 0.0]), push_mass=push_mass, clearance=0.0255,
                      tool_rot0=DOWN.copy(), tool_yaw=angle)


def _planner(**kw) -> JointPathPlanner:
    w = Workcell()
    caps = kw.pop("caps", tuple(0.25 * v for v in ur10.UR10.qd_max))
    return JointPathPlanner(ur10.UR10, np.linalg.inv(w.world_from_base()), w.tcp_offset, reach=w.reach,
                            joint_speed_caps=caps, tcp_speed_cap=kw.pop("tcp", 0.5), **kw)


def test_arc_turns_the_apex_about_the_contact_vertical_with_rest_at_both_ends():
    m = _move("arc")
    r0 = np.linalg.norm(m.apex0[:2] - m.pivot)
    us = np.linspace(0.0, 1.0, 41)
    pts = np.array([m.apex_at(u) for u in us])
    assert np.allclose(np.linalg.norm(pts[:, :2] - m.pivot, axis=1), r0, atol=1e-12)
    assert np.allclose(pts[:, 2], m.apex0[2], atol=1e-15)
    assert np.allclose(m.apex_end(), rotate_about(m.apex0, m.pivot, m.angle), atol=1e-12)
    ang = np.unwrap(np.arctan2(pts[:, 1] - m.pivot[1], pts[:, 0] - m.pivot[0]))
    assert np.all(np.diff(ang) > 0.0)  # a positive angle turns counter-clockwise, monotonically
    h = 1e-5  # minimum jerk: at rest at both ends
    for u in (0.0, 1.0 - h):
        assert np.linalg.norm(m.apex_at(u + h) - m.apex_at(u)) / h < 1e-6


def test_chord_is_the_straight_line_to_the_arcs_end():
    arc, chord = _move("arc"), _move("chord")
    end = arc.apex_end()
    assert np.allclose(chord.apex_end(), end, atol=1e-12)
    d = (end - chord.apex0) / np.linalg.norm(end - chord.apex0)
    for u in np.linspace(0.0, 1.0, 11):
        off = chord.apex_at(u) - chord.apex0
        assert np.linalg.norm(off - (off @ d) * d) < 1e-12


def test_ring_keeps_its_offset_turned_with_the_object_or_leads_by_the_clearance():
    m = _move(push_mass=0.0)
    off0 = m.hole0 - m.apex0
    c, s = math.cos(m.angle), math.sin(m.angle)
    assert np.allclose(m.hole_at(1.0) - m.apex_end(), [c * off0[0] - s * off0[1], s * off0[0] + c * off0[1], 0.0],
                       atol=1e-12)
    p = _move(push_mass=0.3)
    for u in (0.0, 0.3, 0.5, 1.0):
        lead = p.hole_at(u) - p.apex_at(u)
        assert math.isclose(np.linalg.norm(lead), p.clearance, rel_tol=1e-9)
    # at rest (ends) the lead is along the static force's part perpendicular to the rod
    f, u = p.force0, p.rod0
    perp = f - (f @ u) * u
    assert np.allclose(p.hole_at(0.0) - p.apex0, p.clearance * perp / np.linalg.norm(perp), atol=1e-12)


def test_planned_joint_path_puts_the_ring_on_the_move():
    planner, m = _planner(), _move()
    q_seed = ur10_fast.ik_nearest(planner.tool(m, 0.0), np.array([0.0, -1.6, 1.6, -1.57, -1.57, 0.0]), ur10.UR10)
    planner.plan(m, q_seed)
    for u in (0.0, 0.137, 0.5, 0.861, 1.0):  # between the 33 samples too
        t = m.t_start + u * m.duration
        tool = ur10_fast.fk(m.q_at(t), ur10.UR10)
        want = planner.tool(m, u)
        assert np.linalg.norm(tool[:3, 3] - want[:3, 3]) < 2e-4
        assert np.linalg.norm(tool[:3, :3] - want[:3, :3]) < 1e-3


@pytest.mark.parametrize("limit", ["joint", "tcp"])
def test_too_short_a_move_is_stretched_to_the_shortest_duration_within_the_caps(limit):
    kw = {"tcp": 0.08} if limit == "tcp" else {"caps": tuple(0.05 * v for v in ur10.UR10.qd_max)}
    planner, m = _planner(**kw), _move(duration=0.3)
    q_seed = ur10_fast.ik_nearest(planner.tool(m, 0.0), np.array([0.0, -1.6, 1.6, -1.57, -1.57, 0.0]), ur10.UR10)
    _, r_asked = planner.sample(m, q_seed)
    assert r_asked > 1.0
    assert planner.plan(m, q_seed) is True
    assert m.duration > 0.3
    _, r = planner.sample(m, q_seed)
    assert r <= 1.0
    m.duration *= 0.96  # the bisection's 2 % plus margin: any shorter breaks a cap
    _, r_shorter = planner.sample(m, q_seed)
    assert r_shorter > 1.0


def test_a_move_within_the_caps_keeps_its_duration():
    planner, m = _planner(), _move(duration=3.0)
    q_seed = ur10_fast.ik_nearest(planner.tool(m, 0.0), np.array([0.0, -1.6, 1.6, -1.57, -1.57, 0.0]), ur10.UR10)
    assert planner.plan(m, q_seed) is False
    assert m.duration == 3.0


def test_out_of_reach_is_unreachable_with_the_place_named():
    planner, m = _planner(), _move(pivot=(1.5, 0.0), angle=math.radians(-60.0))
    q_seed = np.array([0.0, -1.6, 1.6, -1.57, -1.57, 0.0])
    with pytest.raises(Unreachable, match="reach"):
        planner.plan(m, q_seed)


def test_what_is_sent_between_the_samples_keeps_within_the_caps_too():
    # a big push offset against a small holding force: the ring's lead turns fast in mid-move, and the cubic through
    # the 33 samples runs faster than their chords (a 24 deg walk's move: 1.04 m/s at tool0 against 0.81, and the
    # safety filter stopped the walk). Measured independently: the command every 1 ms through the arm's FK
    cap = 1.65  # m/s: the TCP cap is what binds (the joints' caps out of the way)
    planner = _planner(tcp=cap, caps=tuple(10.0 * v for v in ur10.UR10.qd_max))
    m = _move(angle=math.radians(25.0), duration=0.8, push_mass=1.0)
    m.force0 = np.array([-0.05, 0.0125, 0.025])
    q_seed = ur10_fast.ik_nearest(planner.tool(m, 0.0), np.array([0.0, -1.6, 1.6, -1.57, -1.57, 0.0]), ur10.UR10)
    chords = np.array([planner.tool(m, u)[:3, 3] for u in np.linspace(0.0, 1.0, planner.samples + 1)])
    chord_peak = float(np.max(np.linalg.norm(np.diff(chords, axis=0), axis=1))) * planner.samples / m.duration
    assert chord_peak < 0.85 * cap  # the samples' chords alone would keep the asked 0.8 s

    def sent_peak():
        ts = m.t_start + np.linspace(0.0, m.duration, int(round(m.duration / 1e-3)) + 1)
        p = np.array([ur10_fast.fk(m.q_at(t), ur10.UR10)[:3, 3] for t in ts])
        return float(np.max(np.linalg.norm(np.diff(p, axis=0), axis=1))) / (ts[1] - ts[0])

    from scipy.interpolate import CubicSpline

    qs, _ = planner.sample(m, q_seed)
    m.q_path = CubicSpline(np.linspace(0.0, 1.0, planner.samples + 1), qs, axis=0)
    assert sent_peak() > cap  # what would have been sent: over the cap itself
    assert planner.plan(m, q_seed) is True  # stretched
    assert m.duration > 0.8
    assert sent_peak() <= 0.85 * cap * 1.03  # within the margin, to the dense check's sampling
