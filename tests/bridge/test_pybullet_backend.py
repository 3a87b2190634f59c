"""bridge.pybullet_backend on twin.sim.arm.Ur10Arm: one period per sync, move_j/move_l arrive, caps hold,
watchdog, safety rejections, protective stop injection, scene hook."""
from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.pybullet_backend import PyBulletRobot, braking_target
from bridge.safety import SafetyConfig
from twin.model import ur10
from twin.sim.arm import Ur10Arm
from twin.robot.interfaces import LinkLost, ProtectiveStop, Robot, SafetyViolation
from twin.robot.trajectory import JointTrajectory
from robot_contract import check_robot_contract

Q0 = (0.0, -1.2, 1.5, -1.9, -1.5708, 0.0)
GOAL = (0.8, -1.0, 1.2, -1.7, -1.5708, 0.5)


@pytest.fixture
def arm():
    a = Ur10Arm.standalone(q0=Q0)
    yield a
    a.close()


def test_is_a_robot(arm):
    assert isinstance(PyBulletRobot(arm), Robot)


@pytest.mark.parametrize("period", [0.008, 0.002])
def test_sync_advances_exactly_one_period(arm, period):
    r = PyBulletRobot(arm, period)
    t0 = arm.time
    for k in range(1, 6):
        st = r.sync()
        assert arm.time == pytest.approx(t0 + k * period, abs=1e-12)
        assert st.timestamp == pytest.approx(arm.time, abs=1e-12)
    np.testing.assert_allclose(st.tcp_pose, ur10.tcp_pose(st.q), atol=1e-12)


def test_period_must_be_a_multiple_of_the_step(arm):
    with pytest.raises(ValueError, match="period"):
        PyBulletRobot(arm, 0.0025)


def test_scene_hook_steps_the_scene(arm):
    calls = []

    def scene_step(dt):
        calls.append(dt)
        arm.step(dt)

    r = PyBulletRobot(arm, 0.008, step_fn=scene_step)
    r.sync()
    r.sync()
    assert calls == [0.008, 0.008]


def _recording(r):
    states = []
    orig = r.sync

    def sync():
        s = orig()
        states.append(s)
        return s

    r.sync = sync
    return states


def test_move_j_reaches_target_in_profile_time(arm):
    cfg = SafetyConfig(tcp_speed_max=5.0)  # let the joint caps bind, not the TCP cap
    r = PyBulletRobot(arm, 0.008, safety=cfg)
    states = _recording(r)
    st = r.move_j(GOAL, speed=3.0, accel=2.0)
    assert np.max(np.abs(np.array(st.q) - GOAL)) <= r.settle_position_tol
    # duration against the closed-form trapezoid: joint 0 leads (0.8 rad at 0.98 x 0.5236 rad/s, 2 rad/s^2)
    v = 0.98 * 0.25 * ur10.UR10.qd_max[0]
    t_profile = 0.8 / v + v / 2.0
    assert JointTrajectory(Q0, GOAL, np.minimum(0.98 * cfg.speed_caps, 3.0), 2.0).duration == pytest.approx(t_profile)
    t_move = len(states) * r.period
    assert t_profile < t_move < t_profile + 0.5  # plus the servo lag to settle


def test_speed_caps_hold_during_move(arm):
    cfg = SafetyConfig(tcp_speed_max=5.0)
    r = PyBulletRobot(arm, 0.008, safety=cfg)
    states = _recording(r)
    r.move_j(GOAL, speed=3.0, accel=10.0)
    caps = cfg.speed_caps
    # the speed the joints really move at: finite differences of q over each period
    v = np.abs(np.diff(np.array([s.q for s in states]), axis=0)) / r.period
    assert np.all(v.max(axis=0) <= caps * 1.001)
    assert v[:, 0].max() >= 0.95 * caps[0]  # the leading joint does run at its cap (the test can fail)
    # and the velocities the state reports (PyBullet's, which read ~11 % low in cruise) stay under the caps too
    qd = np.abs(np.array([s.qd for s in states]))
    assert np.all(qd.max(axis=0) <= caps * 1.01)


def test_tcp_speed_cap_slows_move_j(arm):
    cfg = SafetyConfig(tcp_speed_max=0.2)
    r = PyBulletRobot(arm, 0.008, safety=cfg)
    states = _recording(r)
    r.move_j(GOAL)
    p = np.array([s.tcp_pose[:3] for s in states])
    v = np.linalg.norm(np.diff(p, axis=0), axis=1) / r.period
    assert v.max() <= 0.2 * 1.05


def test_move_l_straight(arm):
    r = PyBulletRobot(arm, 0.008)
    st = r.sync()
    goal = np.array(st.tcp_pose)
    goal[:3] += (0.05, 0.1, 0.05)
    states = _recording(r)
    st = r.move_l(goal, speed=0.1, accel=0.5)
    np.testing.assert_allclose(st.tcp_pose[:3], goal[:3], atol=2e-3)
    p = np.array([s.tcp_pose[:3] for s in states])
    d = (goal[:3] - p[0]) / np.linalg.norm(goal[:3] - p[0])
    off = p - p[0]
    dev = np.linalg.norm(off - np.outer(off @ d, d), axis=1)
    assert dev.max() < 2e-3  # the servo lag is along the line; sideways error stays small


def test_safety_rejection_moves_nothing(arm):
    r = PyBulletRobot(arm, 0.008)
    st = r.sync()
    with pytest.raises(SafetyViolation, match="not finite"):
        r.servo_j([float("nan")] * 6)
    q = np.array(st.q)
    q[0] += 0.1  # 0.1 rad in one period: far above the jump limit
    with pytest.raises(SafetyViolation, match="jump: joint 0"):
        r.servo_j(q)
    assert arm.joint_targets() == pytest.approx(st.target_q)
    with pytest.raises(ValueError, match="lookahead_time"):
        r.servo_j(st.q, lookahead_time=1.0)


def test_watchdog_stops_the_arm(arm):
    r = PyBulletRobot(arm, 0.008)
    st = r.sync()
    q = np.array(st.q)
    step = 0.9 * r.filter.max_step[0]
    for _ in range(60):
        q[0] += step
        r.servo_j(q)
        st = r.sync()
    assert abs(st.qd[0]) > 0.3  # moving at ~0.47 rad/s
    n = 0
    while r.watchdog_trips == 0 and n < 20:
        st = r.sync()
        n += 1
    assert r.watchdog_trips == 1
    assert n * r.period == pytest.approx(0.056, abs=0.0085)  # first check after 50 ms without a command
    for _ in range(40):
        st = r.sync()
    assert np.max(np.abs(st.qd)) < 1e-3
    with pytest.raises(SafetyViolation, match="host watchdog"):  # the broken stream is reported once
        r.servo_j(q)
    r.servo_j(st.target_q)  # then commands are measured from the held target again


def test_protective_stop_injection(arm):
    r = PyBulletRobot(arm, 0.008)
    st = r.sync()
    q = np.array(st.q)
    for _ in range(30):
        q[0] += 0.004
        r.servo_j(q)
        r.sync()
    r.trigger_protective_stop()
    with pytest.raises(ProtectiveStop):
        r.sync()
    with pytest.raises(ProtectiveStop):
        r.servo_j(q)
    for _ in range(40):
        with pytest.raises(ProtectiveStop):
            r.sync()
    assert np.max(np.abs(r.state().qd)) < 1e-3
    r.unlock_protective_stop()
    r.sync()


def test_setpoint_holds_until_reset_setpoint(arm):
    r = PyBulletRobot(arm, 0.008)
    r.sync()
    q_new = np.array(Q0) + (0.2, 0.0, 0.0, 0.0, 0.0, 0.0)
    arm.reset_joints(q_new)  # moved by other means: the controller's setpoint is still Q0 ...
    st = r.sync()
    np.testing.assert_allclose(st.target_q, Q0, atol=1e-12)
    assert st.qd[0] < -0.1 and st.q[0] < q_new[0] - 1e-3  # ... and the arm servos back towards it
    arm.reset_joints(q_new)
    r.reset_setpoint()  # now the setpoint is the arm's joints, at rest
    for _ in range(20):
        st = r.sync()
    np.testing.assert_allclose(st.target_q, q_new, atol=1e-9)
    np.testing.assert_allclose(st.q, q_new, atol=2e-3)  # holding under gravity


def test_braking_target_closed_form():
    np.testing.assert_allclose(braking_target([0, 1], [2.0, -1.0], 4.0), [0.5, 1 - 0.125])


# ---- one servo model in both backends: the twin's setpoints are the emulator's ---------------------------------
def servo_script(period: float, cfg: SafetyConfig | None = None, *, resume: bool = True, margin: float = 0.4):
    """A scripted servo_j stream, one entry per period: ("servo", q, lookahead, gain), ("stop",) or ("none",).

    A smooth (quintic) joint move, a step on the wrists, a second quintic move stopped at its peak speed (each
    with other servo parameters), the ramp to rest; with `resume`, a short ramp from the held setpoint (servo_j
    without lookahead/gain: the last ones stay) and a stop. Every per-period change is at most `margin` x the
    safety filter's jump limit (so a few commands the link delays, seen in the same period, are still a legal
    step for a filter with higher caps) and the TCP stays slow."""
    cfg = cfg or SafetyConfig()
    caps = cfg.speed_caps
    max_step = caps * period
    out = []
    q1 = np.array(Q0) + (0.15, -0.1, 0.12, 0.1, 0.15, 0.2)
    for q in JointTrajectory(Q0, q1, margin * caps, 1.0, profile="quintic").samples(period):
        out.append(("servo", q, 0.1, 300.0))
    q2 = q1 + np.array([0, 0, 0, 1, 1, 1]) * margin * max_step  # a step on the wrists
    n = lambda seconds: int(round(seconds / period))  # noqa: E731 (periods in so many seconds)
    out += [("servo", q2, 0.05, 1000.0)] * n(0.16)
    path = JointTrajectory(q2, q2 + (0.12, 0.08, -0.1, 0.0, 0.0, -0.1), margin * caps, 1.0,
                           profile="quintic").samples(period)
    out += [("servo", q, 0.15, 500.0) for q in path[: len(path) // 2]]  # stopped at peak speed
    out += [("stop",)] + [("none",)] * n(0.32)
    if resume:
        out += [("resume",)]  # servo from the held setpoint: filled in by the runner
        out += [("ramp", k) for k in range(1, n(0.24) + 1)]
        out += [("stop",)] + [("none",)] * n(0.16)
    return out


def _run_twin(r, script):
    """Play a script on a backend (PyBulletRobot or RtdeRobot): command, then sync. Returns the states and the
    commands actually sent (q per period, or None)."""
    states, sent = [r.sync()], []
    base = None
    for item in script:
        kind = item[0]
        if kind == "servo":
            r.servo_j(item[1], lookahead_time=item[2], gain=item[3])
            sent.append(np.array(item[1]))
        elif kind == "resume":
            base = np.array(states[-1].target_q)
            r.servo_j(base)
            sent.append(base)
        elif kind == "ramp":
            q = base.copy()
            q[0] += 0.4 * r.filter.max_step[0] * item[1]
            r.servo_j(q)
            sent.append(q)
        elif kind == "stop":
            r.stop()
            sent.append(None)
        else:
            sent.append(None)
        states.append(r.sync())
    return states, sent


@pytest.mark.parametrize("period,version", [(0.008, "3.15"), (0.002, "5.11")])
def test_servo_stream_gives_the_emulators_setpoints_exactly(period, version):
    """The same servo_j stream into PyBulletRobot (the twin) and into the RTDE emulator (ticked by hand, fed the
    register packages RtdeRobot writes, the project's servo program): the same target_q every period, the same
    arm motion. (Over TCP with RtdeRobot: tests/bridge/rtde/test_backend.py.)"""
    from bridge.rtde import script as rs
    from bridge.rtde.emulator import UrEmulator
    from rtde_fixtures import loopback_host

    T = period
    script = servo_script(T)
    twin_arm, emu_arm = Ur10Arm.standalone(q0=Q0), Ur10Arm.standalone(q0=Q0)
    emu = UrEmulator(emu_arm, host=loopback_host(), rtde_port=0, dashboard_port=0, script_port=0,
                     controller_version=version, protocols=[rs.RockwalkScriptProtocol], start=False)
    try:
        assert emu.period == T
        r = PyBulletRobot(twin_arm, T)
        states, sent = _run_twin(r, script)
        counter = 0

        def package(mode, q, la=0.1, g=300.0):
            nonlocal counter
            counter += 1
            d = {rs.IN_MODE_NAME: mode, rs.IN_COUNTER_NAME: counter, rs.IN_SERVO_T_NAME: T,
                 rs.IN_LOOKAHEAD_NAME: la, rs.IN_GAIN_NAME: g}
            d.update(zip(rs.IN_Q_NAMES, (float(v) for v in q)))
            return d

        emu.write_inputs(package(rs.MODE_IDLE, Q0))
        emu.load_script(rs.render_script(rs.ServoScriptConfig.for_period(T)))
        emu.tick()  # = the twin's first sync()
        emu_target, emu_actual = [tuple(emu.read_output("target_q"))], [emu.actual_q]
        mode, la, g = rs.MODE_IDLE, 0.1, 300.0
        for item, q in zip(script, sent):
            if q is not None:
                if item[0] == "servo":
                    la, g = item[2], item[3]  # servo_j without them keeps the last ones (as RtdeRobot sends)
                emu.write_inputs(package(rs.MODE_SERVO, q, la, g))
                mode = rs.MODE_SERVO
            else:  # stop(): STOP mode, repeated (as RtdeRobot's keepalive does)
                mode = rs.MODE_STOP if item[0] == "stop" or mode == rs.MODE_STOP else mode
                emu.write_inputs(package(mode, Q0))
            emu.tick()
            emu_target.append(tuple(emu.read_output("target_q")))
            emu_actual.append(emu.actual_q)
        assert emu.script_protocol is not None and emu.script_protocol.logic.fault == rs.FAULT_NONE
        assert r.servo.params == emu.motion.servo_params == (0.15, 500.0)

        tw_target = np.array([s.target_q for s in states])
        tw_actual = np.array([s.q for s in states])
        d_target = np.max(np.abs(tw_target - np.array(emu_target)))
        d_actual = np.max(np.abs(tw_actual - np.array(emu_actual)))
        print(f"\ntwin vs emulator over {len(script)} periods: max |target_q diff| {d_target:.3g} rad, "
              f"max |actual_q diff| {d_actual:.3g} rad")
        assert d_target <= 1e-9
        assert d_actual <= 1e-9  # the same setpoints into the same arm model, stepped alike

        # the test can fail: the setpoint does lag the stream (the old twin reached each target within a period)
        k_stop = next(i for i, it in enumerate(script) if it[0] == "stop")
        cmds = np.array([q for q in sent[:k_stop]])
        lag = np.max(np.abs(tw_target[1: 1 + len(cmds)] - cmds))
        n_after_stop = int(round(0.3 / T))
        v_max = np.max(np.abs(np.diff(cmds, axis=0))) / T
        assert lag > 0.5 * v_max * (0.1 + 1 / 300.0)
        # the stop ramps the setpoint down at stop_decel (4 rad/s^2) from where the stream left it
        v = np.diff(tw_target[k_stop:k_stop + n_after_stop], axis=0) / T
        j = int(np.argmax(np.abs(v[0])))
        dv = np.abs(np.diff(v[:, j]))
        n_ramp = int(np.argmax(np.abs(v[:, j]) == 0.0))
        assert n_ramp > 3 and np.allclose(dv[: n_ramp - 1], 4.0 * T, rtol=1e-6)
        assert n_ramp == math.ceil(np.abs(v[0, j]) / (4.0 * T) - 1e-9)  # v[0]: the first braked period
        assert np.max(np.abs(states[-1].qd)) < 1e-3  # at rest at the end
    finally:
        emu.close()
        twin_arm.close()
        emu_arm.close()


def test_the_robot_contract(arm):
    """Each documented failure raises its RobotError subclass (tests/robot_contract.py, shared with RtdeRobot):
    safety violation, move timeout, host watchdog trip, protective stop and link loss (injected), closed."""

    class Faults:
        def protective_stop(self):
            r.trigger_protective_stop()

        def cut_link(self):
            r.trigger_link_lost()

    r = PyBulletRobot(arm, 0.008)
    check_robot_contract(r, Faults())


def test_clock_is_simulation_time_and_sleeping_syncs(arm):
    r = PyBulletRobot(arm, 0.008)
    assert r.clock.now() == arm.time
    t0 = r.clock.now()
    r.clock.sleep_until(t0 + 0.1)  # 0.1 s of simulation time: 13 syncs of 8 ms (the last one reaches past it)
    assert r.syncs == 13 and r.clock.now() == pytest.approx(t0 + 0.104, abs=1e-12)
    r.clock.sleep_until(t0)  # the past: at once
    assert r.syncs == 13


def test_link_lost_injection_and_restore(arm):
    r = PyBulletRobot(arm, 0.008)
    st = r.sync()
    q = np.array(st.q)
    for _ in range(30):
        q[0] += 0.004
        r.servo_j(q)
        r.sync()
    t = arm.time
    r.trigger_link_lost()
    with pytest.raises(LinkLost):
        r.sync()
    with pytest.raises(LinkLost):
        r.servo_j(q)
    assert arm.time == t  # no package, no period
    for _ in range(300):  # the scene stepped by other means: the arm's own servo brakes it to rest
        arm.step(arm.time_step)
    assert np.max(np.abs(arm.joint_velocities())) < 1e-3
    r.restore_link()
    st = r.sync()
    assert st.can_move
    r.servo_j(st.target_q)  # streaming again from where the arm is


def test_realtime_paces_on_its_pace_clock(arm):
    class FakeWall:
        def __init__(self):
            self.t = 100.0
            self.sleeps = []

        def now(self):
            return self.t

        def sleep_until(self, t):
            self.sleeps.append(t)
            self.t = t

    wall = FakeWall()
    r = PyBulletRobot(arm, 0.008, realtime=True, pace_clock=wall)
    for _ in range(3):
        r.sync()
    assert wall.sleeps == pytest.approx([100.008, 100.016, 100.024])
    wall.t += 1.0  # the host fell behind by a second: re-anchor, no burst of catch-up syncs
    r.sync()
    assert wall.sleeps[-1] == pytest.approx(100.024)
    r.sync()
    assert wall.sleeps[-1] == pytest.approx(101.032)
