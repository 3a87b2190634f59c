"""twin.robot.trajectory and twin.robot.streaming: profiles against their closed forms, a fake streaming robot for the moves."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from twin.robot.interfaces import RobotState, RobotTimeout, SafetyViolation
from twin.robot.streaming import StreamingRobot, UnreachableMove
from twin.robot.trajectory import JointTrajectory, LineTrajectory, TimeScaling, joint_path_for_line, sample_times


# ---- time scalings against closed forms ---------------------------------------------------------------------
def test_trapezoid_duration_closed_form():
    # cruise reached: T = 1/v + v/a
    s = TimeScaling.fastest(0.5, 2.0)
    assert s.duration == pytest.approx(1 / 0.5 + 0.5 / 2.0)
    # triangular: T = 2 sqrt(1/a)
    s = TimeScaling.fastest(10.0, 4.0)
    assert s.duration == pytest.approx(2 * math.sqrt(1 / 4.0))
    assert s(s.duration / 2)[0] == pytest.approx(0.5)


def test_quintic_duration_and_peaks():
    s = TimeScaling.fastest(0.5, 100.0, "quintic")
    assert s.duration == pytest.approx(1.875 / 0.5)
    ts = np.linspace(0, s.duration, 2001)
    sd = np.array([s(t)[1] for t in ts])
    assert sd.max() == pytest.approx(0.5, rel=1e-4)
    s2 = TimeScaling.fastest(100.0, 2.0, "quintic")
    sdd = np.array([abs(s2(t)[2]) for t in np.linspace(0, s2.duration, 4001)])
    assert sdd.max() == pytest.approx(2.0, rel=1e-3)
    assert s2(0.0)[1] == 0.0 and s2(s2.duration)[1] == 0.0


def test_bad_profile_and_limits():
    with pytest.raises(ValueError, match="profile"):
        TimeScaling.fastest(1.0, 1.0, "cubic")
    with pytest.raises(ValueError, match="speed"):
        JointTrajectory([0] * 6, [1] * 6, 0.0, 1.0)
    with pytest.raises(ValueError, match="target q"):
        JointTrajectory([0] * 6, [1, 2, 3], 1.0, 1.0)
    with pytest.raises(ValueError, match="target q"):
        JointTrajectory([0] * 6, [float("nan")] * 6, 1.0, 1.0)


@pytest.mark.parametrize("profile", ["trapezoid", "quintic"])
def test_joint_trajectory_synchronised_and_within_limits(profile):
    q0 = np.array([0.0, -1.0, 1.0, 0.0, 0.5, 0.0])
    q1 = np.array([1.0, -0.5, 0.2, 0.3, 0.5, -2.0])
    vmax = np.array([0.5, 0.5, 0.8, 0.8, 0.8, 0.8])
    amax = 1.5
    tr = JointTrajectory(q0, q1, vmax, amax, profile)
    ts = np.linspace(0, tr.duration, 3001)
    qs, qds, qdds = zip(*(tr.at(t) for t in ts))
    qds, qdds = np.array(qds), np.array(qdds)
    assert np.all(np.abs(qds) <= vmax * (1 + 1e-9))
    assert np.all(np.abs(qdds) <= amax * (1 + 1e-3))
    # synchronised: each joint's progress fraction is the same at every time
    moving = q1 != q0
    frac = (np.array(qs) - q0)[:, moving] / (q1 - q0)[moving]
    assert np.allclose(frac, frac[:, :1], atol=1e-12)
    assert np.all(np.array(qs)[:, ~moving] == q0[~moving])
    # the limiting joint actually reaches its limit (time-optimal for the path): joint 5 (2 rad at 0.8 rad/s)
    if profile == "trapezoid":
        assert np.max(np.abs(qds[:, 5])) == pytest.approx(0.8, rel=1e-6)
    np.testing.assert_allclose(tr.at(tr.duration)[0], q1)


def test_samples_end_exactly_and_steps_bounded():
    tr = JointTrajectory([0] * 6, [0.3, 0, 0, 0, 0, -0.1], 0.5, 2.0)
    p = 0.008
    s = tr.samples(p)
    assert len(s) == math.ceil(tr.duration / p - 1e-9)
    np.testing.assert_array_equal(s[-1], [0.3, 0, 0, 0, 0, -0.1])
    steps = np.abs(np.diff(np.vstack([np.zeros(6), s]), axis=0))
    assert steps.max() <= 0.5 * p * (1 + 1e-9)
    assert sample_times(0.0, p).tolist() == [p]


def test_zero_move():
    tr = JointTrajectory([0.1] * 6, [0.1] * 6, 1.0, 1.0)
    assert tr.duration == 0.0
    assert tr.samples(0.008).shape == (1, 6)


def _tf(p, rotvec):
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    m[:3, 3] = p
    return m


def test_line_trajectory_straight_and_slerp():
    t0 = _tf([0.5, 0.1, 0.4], [0, 0, 0])
    t1 = _tf([0.7, -0.1, 0.5], [0, 0, 0.6])
    ln = LineTrajectory(t0, t1, 0.1, 0.5, angular_speed=1.0, angular_accel=2.0)
    dist = math.sqrt(0.2**2 + 0.2**2 + 0.1**2)
    assert ln.distance == pytest.approx(dist)
    assert ln.angle == pytest.approx(0.6)
    # the linear limit dominates: T = d/v + v/a
    assert ln.duration == pytest.approx(dist / 0.1 + 0.1 / 0.5)
    d = (t1[:3, 3] - t0[:3, 3]) / dist
    prev = None
    for t in np.linspace(0, ln.duration, 101):
        m = ln.at(t)
        off = m[:3, 3] - t0[:3, 3]
        assert np.linalg.norm(off - (off @ d) * d) < 1e-12  # on the line
        ang = Rotation.from_matrix(t0[:3, :3].T @ m[:3, :3]).as_rotvec()
        s = (off @ d) / dist
        np.testing.assert_allclose(ang, [0, 0, 0.6 * s], atol=1e-9)  # slerp in step with the translation
        if prev is not None:
            assert s >= prev - 1e-12
        prev = s


def test_line_rotation_only_uses_angular_limits():
    t0 = _tf([0.5, 0, 0.4], [0, 0, 0])
    t1 = _tf([0.5, 0, 0.4], [0.5, 0, 0])
    ln = LineTrajectory(t0, t1, 0.1, 0.5, angular_speed=0.25, angular_accel=1.0)
    assert ln.duration == pytest.approx(0.5 / 0.25 + 0.25 / 1.0)


def test_joint_path_for_line_detects_flip():
    t0 = _tf([0.5, 0, 0.4], [0, 0, 0])
    t1 = _tf([0.6, 0, 0.4], [0, 0, 0])
    ln = LineTrajectory(t0, t1, 0.1, 1.0)

    def ik_flip(T, q_ref):  # a fake IK with a branch flip half way
        x = T[0, 3]
        q = np.array([x, 0, 0, 0, 0, 0])
        if x > 0.55:
            q[3] += 1.0
        return q

    with pytest.raises(ValueError, match="joint 3"):
        joint_path_for_line(ln, 0.008, [0.5, 0, 0, 0, 0, 0], ik_flip, max_step=[0.02] * 6)

    def ik_none(T, q_ref):
        return None

    with pytest.raises(ValueError, match="unreachable"):
        joint_path_for_line(ln, 0.008, [0.5, 0, 0, 0, 0, 0], ik_none)


# ---- StreamingRobot on a fake first-order robot -------------------------------------------------------------
class _FakeKin:
    """Toy 'kinematics': TCP position = first three joints, orientation from the last three (rotvec)."""

    @staticmethod
    def fk(q):
        return _tf(q[:3], q[3:])

    @staticmethod
    def pose_to_matrix(x, y, z, rx, ry, rz):
        return _tf([x, y, z], [rx, ry, rz])

    @staticmethod
    def ik_nearest(T, q_ref):
        return np.concatenate([T[:3, 3], Rotation.from_matrix(T[:3, :3]).as_rotvec()])


class FakeRobot(StreamingRobot):
    """Tracks the last command exactly one period later (an ideal servo), records every command."""

    def __init__(self, q0, period=0.008, lag=True):
        self.period = period
        self.q = np.array(q0, dtype=float)
        self.qd = np.zeros(6)
        self.target = self.q.copy()
        self.t = 0.0
        self.sent = []
        self.stopped = 0
        self.freeze = False
        self.kinematics = _FakeKin()

    def sync(self):
        new = self.q if self.freeze else self.target.copy()
        self.qd = (new - self.q) / self.period
        self.q = new
        self.t += self.period
        return RobotState(self.t, tuple(self.q), tuple(self.qd), tuple(self.target), tuple(self.q))

    def servo_j(self, q, *, lookahead_time=0.1, gain=300.0):
        q = np.asarray(q, dtype=float)
        if not np.all(np.isfinite(q)):
            raise SafetyViolation("nan")
        self.sent.append(q.copy())
        self.target = q

    def stop(self):
        self.stopped += 1

    def close(self):
        pass


def test_move_j_reaches_goal_and_respects_caps():
    r = FakeRobot([0.0] * 6)
    r.joint_speed_caps = (0.5, 0.5, 0.8, 0.8, 0.8, 0.8)
    goal = [1.0, -0.5, 0.2, 0.3, 0.0, -1.0]
    st = r.move_j(goal, speed=3.0, accel=2.0)
    np.testing.assert_allclose(st.q, goal, atol=1e-12)
    cmds = np.array(r.sent)
    steps = np.abs(np.diff(np.vstack([np.zeros(6), cmds]), axis=0))
    assert np.all(steps <= np.array(r.joint_speed_caps) * r.period * (1 + 1e-9))
    # time-optimal-ish: joint 0 limits (1 rad at 0.49 rad/s, 2 rad/s^2) -> T = 1/0.49 + 0.49/2
    t_opt = 1 / 0.49 + 0.49 / 2
    n_profile = math.ceil(t_opt / r.period - 1e-9)
    assert abs(len(cmds) - n_profile) <= 2


def test_move_j_timeout_and_stop():
    r = FakeRobot([0.0] * 6)
    r.freeze = True  # the arm never follows
    with pytest.raises(RobotTimeout, match="move_j"):
        r.move_j([0.1] * 6, timeout=0.2)
    assert r.stopped == 1
    assert len(r.sent) <= math.ceil(0.2 / r.period)


def test_move_j_error_propagates_and_stops():
    r = FakeRobot([0.0] * 6)
    with pytest.raises(ValueError, match="q must have 6"):
        r.move_j([0.0] * 5)
    with pytest.raises(ValueError, match="speed"):
        r.move_j([0.0] * 6, speed=-1)
    with pytest.raises(ValueError, match="finite"):
        r.move_j([float("nan")] * 6)
    assert r.sent == [] and r.stopped == 0  # refused before anything moved
    # an error raised mid-stream stops the arm and propagates unchanged
    r2 = FakeRobot([0.0] * 6)
    calls = []

    def failing_servo(q, **kw):
        calls.append(q)
        if len(calls) == 5:
            raise SafetyViolation("jump: injected")

    r2.servo_j = failing_servo
    with pytest.raises(SafetyViolation, match="injected"):
        r2.move_j([0.5] * 6)
    assert r2.stopped == 1


def test_move_l_straight_line():
    q0 = [0.5, 0.0, 0.4, 0.0, 0.0, 0.0]
    r = FakeRobot(q0)
    goal = [0.6, 0.1, 0.4, 0.0, 0.0, 0.3]
    st = r.move_l(goal, speed=0.1, accel=0.5)
    np.testing.assert_allclose(st.q, goal, atol=1e-9)
    p = np.array(r.sent)[:, :3]
    d = (np.array(goal[:3]) - np.array(q0[:3]))
    d /= np.linalg.norm(d)
    off = p - np.array(q0[:3])
    assert np.max(np.linalg.norm(off - np.outer(off @ d, d), axis=1)) < 1e-9
    v = np.linalg.norm(np.diff(p, axis=0), axis=1) / r.period
    assert v.max() <= 0.1 * (1 + 1e-9)


def test_move_l_unreachable_refused_before_moving():
    r = FakeRobot([0.5, 0, 0.4, 0, 0, 0])
    r.joint_speed_caps = (0.01,) * 6  # the line needs more than this
    with pytest.raises(UnreachableMove, match="joint"):
        r.move_l([0.9, 0, 0.4, 0, 0, 0], speed=0.5)
    assert r.sent == []
