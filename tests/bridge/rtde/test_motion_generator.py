"""bridge.rtde.motion.MotionGenerator alone: movej, movel, speedj, servoj and stop against analytic profiles, the
shared servo law, and the UR10 facts it reads from twin.model.ur10 (moved here from test_emulator.py, plus movel
and the speed caps)."""
import math

import numpy as np
import pytest

from bridge.rtde.motion import PROGRAM_STOP_DECEL, QD_MAX, MotionGenerator, MotionMode
from rtde_fixtures import UR10_HOME
from twin.model import ur10
from twin.robot.servo_model import ServoConfig, ServoJ


# ---- the motion generator against analytic profiles -------------------------------------------------------------
def test_movej_is_a_synchronised_trapezoid():
    m = MotionGenerator(UR10_HOME, 0.002)
    q1 = np.array(UR10_HOME) + [0.5, -0.25, 0.0, 0.0, 0.0, 0.1]
    m.movej(q1, 1.0, 2.0)
    n = 0
    while m.moving_to_goal:
        m.step()
        n += 1
    # leading joint: 0.5 rad at v 1, a 2: 0.5 s accel + 0.5 s ramp down... T = d/v + v/a = 0.5 + 0.5 = 1.0 s
    assert n * 0.002 == pytest.approx(1.0, abs=0.0021)
    assert np.allclose(m.q, q1)


def test_speedj_ramps_at_the_given_acceleration_then_stops():
    m = MotionGenerator(UR10_HOME, 0.002)
    m.speedj([0.2, 0, 0, 0, 0, 0], 1.0)
    for _ in range(100):  # 0.2 s: at 1 rad/s^2 the speed reaches 0.2 rad/s exactly at 0.2 s
        m.step()
    assert m.qd[0] == pytest.approx(0.2)
    # distance during the ramp: v^2 / (2a) = 0.02 rad (discrete: sum of k*a*T*T for k=1..100)
    assert m.q[0] == pytest.approx(sum(k * 0.002 * 0.002 for k in range(1, 101)))
    m.stop(2.0)
    steps = 0
    while m.mode is not MotionMode.HOLD:
        m.step()
        steps += 1
    assert steps == 50 and m.qd[0] == 0.0


# ---- servoj: the emulator runs twin.robot.servo_model (the law itself is tested in test_servo_model.py) --------------
def test_servoj_and_stop_are_the_shared_servo_model():
    """MotionGenerator's servoj mode is ServoJ.update, its stop mode ServoJ.brake, with the emulator's period,
    the UR10 joint maxima and 40 rad/s^2: the same setpoints, bit for bit, and the lookahead/gain of each call."""
    T = 0.008
    m = MotionGenerator(UR10_HOME, T)
    ref = ServoJ(ServoConfig(period=T), UR10_HOME)
    tgt = np.array(UR10_HOME)
    for k in range(300):
        la, g = (0.1, 300.0) if k < 150 else (0.05, 1000.0)
        tgt[0] += 0.003
        tgt[4] = UR10_HOME[4] + 0.05 * np.sin(0.05 * k)
        if k == 200:
            tgt[2] += 0.02  # a step
        m.servoj(tgt, la, g)
        m.step()
        ref.set_parameters(la, g)
        ref.update(tgt)
        np.testing.assert_array_equal(m.q, ref.q)
        np.testing.assert_array_equal(m.qd, ref.qd)
    assert m.servo_params == (0.05, 1000.0)
    v_stop = float(np.max(np.abs(m.qd)))
    assert v_stop > 0.3  # moving when stopped
    m.stop(4.0)
    n = 0
    while m.mode is not MotionMode.HOLD:
        m.step()
        ref.brake(4.0)
        np.testing.assert_array_equal(m.q, ref.q)
        n += 1
        assert n < 200
    assert np.all(m.qd == 0.0) and n == math.ceil(v_stop / (4.0 * T) - 1e-9)  # speed down by 4 T per period


def test_servoj_parameters_validated():
    m = MotionGenerator(UR10_HOME, 0.002)
    with pytest.raises(ValueError, match="lookahead_time"):
        m.servoj(UR10_HOME, 0.5, 300.0)
    with pytest.raises(ValueError, match="gain"):
        m.servoj(UR10_HOME, 0.1, 5000.0)
    with pytest.raises(ValueError, match="lookahead_time"):
        m.servoj(UR10_HOME, float("nan"), 300.0)
    with pytest.raises(ValueError, match="servo_accel_max"):
        MotionGenerator(UR10_HOME, 0.002, servo_accel_max=0.0)


def test_speed_caps_are_the_ur10s_from_twin_model():
    assert np.array_equal(QD_MAX, ur10.UR10.qd_max)
    m = MotionGenerator(UR10_HOME, 0.002)
    assert m.servo.config.speed_caps == tuple(ur10.UR10.qd_max)
    # speedj asks for more than the joints can: each joint is clipped to its own maximum
    m.speedj([10.0, -10.0, 10.0, -10.0, 10.0, -10.0], 1000.0)
    for _ in range(50):
        m.step()
    assert np.allclose(np.abs(m.qd), ur10.UR10.qd_max)
    # a movej faster than the joints: the leading (base) joint's peak speed is its maximum
    m = MotionGenerator(UR10_HOME, 0.002)
    m.movej(np.array(UR10_HOME) + [1.0, 0, 0, 0, 0, 0], 100.0, 40.0)
    peak = 0.0
    while m.moving_to_goal:
        m.step()
        peak = max(peak, abs(float(m.qd[0])))
    assert peak == pytest.approx(ur10.UR10.qd_max[0], rel=1e-9)


def test_movel_keeps_the_tool_on_the_straight_line():
    m = MotionGenerator(UR10_HOME, 0.008)
    t0 = ur10.fk(UR10_HOME)
    goal = t0.copy()
    goal[:3, 3] += [0.10, -0.05, 0.08]  # 0.137 m, orientation kept
    m.movel(ur10.matrix_to_pose(goal), 0.25, 1.0)
    assert m.mode is MotionMode.MOVEL and m.moving_to_goal
    p0, p1 = t0[:3, 3], goal[:3, 3]
    u = (p1 - p0) / np.linalg.norm(p1 - p0)
    n, s_prev = 0, 0.0
    while m.moving_to_goal:
        m.step()
        n += 1
        t = ur10.fk(m.q)
        d = t[:3, 3] - p0
        s = float(d @ u)
        assert np.linalg.norm(d - s * u) < 1e-9  # on the line
        assert s >= s_prev - 1e-12  # never backwards
        assert np.allclose(t[:3, :3], t0[:3, :3], atol=1e-9)  # orientation held
        assert (s - s_prev) / 0.008 <= 0.25 + 1e-9  # the TCP speed bound
        s_prev = s
    assert m.mode is MotionMode.HOLD and np.all(m.qd == 0.0)
    assert np.allclose(ur10.fk(m.q), goal, atol=1e-9) and np.allclose(m.q, m.goal)
    # trapezoid: d / v + v / a = 0.137 / 0.25 + 0.25 = 0.798 s
    assert n * 0.008 == pytest.approx(np.linalg.norm(p1 - p0) / 0.25 + 0.25, abs=0.0081)


def test_movel_unreachable_raises_before_anything_moves():
    m = MotionGenerator(UR10_HOME, 0.008)
    x, y, z, rx, ry, rz = ur10.tcp_pose(UR10_HOME)
    # 1 m further out: beyond the arm's reach (~1.3 m); the line ends outside the workspace and, before that, the
    # elbow straightening would need more than its speed cap (joint_path_for_line finds whichever comes first)
    with pytest.raises(ValueError, match="unreachable|singularity"):
        m.movel((x - 1.0, y, z, rx, ry, rz), 0.25, 1.0)
    with pytest.raises(ValueError, match="unreachable"):
        m.movel((x, y, z + 10.0, rx, ry, rz), 100.0, 1e6)  # one period later the TCP is out of reach
    assert m.mode is MotionMode.HOLD and np.allclose(m.q, UR10_HOME)
    with pytest.raises(ValueError, match="speed and acceleration"):
        m.movel(ur10.tcp_pose(UR10_HOME), 0.0, 1.0)


def test_movej_arguments_validated():
    m = MotionGenerator(UR10_HOME, 0.002)
    with pytest.raises(ValueError, match="6 finite"):
        m.movej([0.0] * 5, 1.0, 1.0)
    with pytest.raises(ValueError, match="6 finite"):
        m.movej([float("nan")] * 6, 1.0, 1.0)
    with pytest.raises(ValueError, match="speed and acceleration"):
        m.movej(UR10_HOME, 1.0, 0.0)
    with pytest.raises(ValueError, match="period"):
        MotionGenerator(UR10_HOME, 0.0)
    assert m.mode is MotionMode.HOLD


def test_stop_at_rest_is_hold_and_a_bad_deceleration_is_the_program_stop_ramp():
    m = MotionGenerator(UR10_HOME, 0.002)
    m.stop(4.0)
    assert m.mode is MotionMode.HOLD  # nothing to ramp down
    m.speedj([1.0, 0, 0, 0, 0, 0], 1000.0)
    m.step()
    assert m.qd[0] == pytest.approx(1.0)
    m.stop(0.0)  # no usable deceleration given: the controller's own program-stop ramp
    n = 0
    while m.mode is MotionMode.STOP:
        m.step()
        n += 1
    assert n == math.ceil(1.0 / (PROGRAM_STOP_DECEL * 0.002) - 1e-9) and np.all(m.qd == 0.0)
    q_rest = m.q.copy()
    for _ in range(10):
        m.step()
    assert np.array_equal(m.q, q_rest)  # HOLD holds
