"""bridge.rtde.backend.RtdeRobot against C1's emulator (bridge.rtde.emulator.UrEmulator) backed by
twin.sim.arm.Ur10Arm, over TCP on 127.0.0.x, the emulator running the project's servo program semantics
(bridge.rtde.script.RockwalkScriptProtocol).

The emulator runs in a child process (like a robot: its own clock, no shared interpreter lock with the host);
a pipe lets the test inject faults and read the simulated arm's velocity. Killing the process is "the emulator
killed mid-run".
"""
from __future__ import annotations

import multiprocessing as mp
import time

import numpy as np
import pytest

from bridge.rtde import script as rs
from bridge.rtde.backend import ControllerRefused, RtdeRobot, period_for_version
from bridge.safety import NotArmed, SafetyConfig
from twin.robot.interfaces import LinkLost, NotRunning, ProtectiveStop, Robot, RobotError, RuntimeState, SafetyViolation
from robot_contract import check_robot_contract

Q0 = (0.0, -1.2, 1.5, -1.9, -1.5708, 0.0)
GOAL = (0.3, -1.1, 1.4, -1.8, -1.5708, 0.2)
HOST = "127.0.0.23"
# This 2-core machine is shared: the emulator process can be late by 100+ ms under load. Tests that are not
# about the stall window or the watchdogs run with wide ones (parameters of RtdeRobot / SafetyConfig /
# ServoScriptConfig), so a late package is not mistaken for a dead link; the watchdog and stall tests use the
# defaults (50 ms; stall window max(2 periods, 0.25 s)) or the 2-period window explicitly.
RELAXED = dict(
    stall_periods=50.0,
    safety=SafetyConfig(watchdog_timeout=0.5),
    script_config=rs.ServoScriptConfig.for_period(0.008, watchdog_hz=2.0, stale_limit=60, max_step=0.2),
)


def _emulator_main(conn, host, version):
    from bridge.rtde.emulator import UrEmulator
    from twin.sim.arm import Ur10Arm

    arm = Ur10Arm.standalone(q0=Q0)
    emu = UrEmulator(arm, host=host, rtde_port=0, dashboard_port=0, script_port=0, controller_version=version,
                     protocols=[rs.RockwalkScriptProtocol])
    conn.send(emu.ports)
    deadline = time.monotonic() + 120.0  # bounded, whatever the parent does
    while time.monotonic() < deadline:
        if not conn.poll(0.01):
            continue
        try:
            cmd = conn.recv()
        except EOFError:
            break
        if cmd == "pstop":
            emu.inject_protective_stop()
            conn.send(True)
        elif cmd == "status":
            with emu._lock:
                proto = emu.script_protocol
                conn.send({
                    "qd": tuple(emu.read_output("actual_qd")),
                    "runtime_state": emu.runtime_state,
                    "safety_mode": emu.safety_mode,
                    "program": proto.name if proto is not None else None,
                    "scripts": emu.scripts_received,
                })
        elif cmd == "quit":
            break
    emu.close()
    arm.close()
    conn.send("bye")


class EmulatorProcess:
    def __init__(self, host=HOST, version=(3, 15, 0, 0)):
        ctx = mp.get_context("fork")
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_emulator_main, args=(child, host, version), daemon=True)
        self.proc.start()
        if not self.conn.poll(20.0):
            self.kill()
            raise RuntimeError("emulator process did not start")
        self.ports = self.conn.recv()
        self.host = host

    def ask(self, cmd):
        self.conn.send(cmd)
        if not self.conn.poll(5.0):
            raise RuntimeError(f"emulator did not answer {cmd!r}")
        return self.conn.recv()

    def robot(self, relaxed=True, **kw) -> RtdeRobot:
        if relaxed:
            kw = {**RELAXED, **kw}
        return RtdeRobot(self.host, rtde_port=self.ports["rtde"], script_port=self.ports["script"], **kw)

    def kill(self):
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(5.0)

    def close(self):
        if self.proc.is_alive():
            try:
                self.conn.send("quit")
                self.conn.poll(5.0)
            except (BrokenPipeError, OSError):
                pass
        self.kill()


@pytest.fixture
def emu():
    e = EmulatorProcess()
    yield e
    e.close()


def _wait_still(emu, limit=1e-3, periods=200):
    for _ in range(periods):
        qd = np.abs(emu.ask("status")["qd"])
        if qd.max() < limit:
            return qd
        time.sleep(0.008)
    return qd


def test_non_loopback_refused_without_connecting(monkeypatch):
    import socket

    def no_connect(*a, **k):  # any connection attempt fails the test
        raise AssertionError("a connection was attempted")

    monkeypatch.setattr(socket, "create_connection", no_connect)
    with pytest.raises(NotArmed, match="armed=True"):
        RtdeRobot("192.168.1.10")
    with pytest.raises(NotArmed):
        rs.DashboardClient("10.0.0.5")
    with pytest.raises(NotArmed):
        rs.upload_script("ur10.lab", "def x():\nend\n")


def test_period_from_controller_version():
    assert period_for_version((3, 15, 0, 0)) == 0.008
    assert period_for_version((5, 11, 0, 0)) == 0.002


def test_script_renders_and_emulator_reads_back_its_parameters():
    text = rs.render_script(rs.ServoScriptConfig.for_period(0.008))
    assert "$" not in text and text.startswith("def rockwalk_servo():")
    assert 'rtde_set_watchdog("input_int_register_25", 10, "stop")' in text
    assert "servoj(q, 0, 0, servo_t, lookahead, gain)" in text
    assert rs.parse_script_config(text, 0.008) == rs.ServoScriptConfig.for_period(0.008)
    assert rs.RockwalkScriptProtocol.matches(text)


def test_move_j_and_servo_stream(emu):
    with emu.robot() as r:
        assert isinstance(r, Robot)
        assert r.period == 0.008
        assert emu.ask("status")["program"] == "rockwalk_servo"
        st = r.move_j(GOAL)
        assert np.max(np.abs(np.array(st.q) - GOAL)) <= r.settle_position_tol
        # a servo stream: a 0.1 rad sine on the base joint, 1 s
        st = r.sync()
        q0 = np.array(st.target_q)
        errs = []
        amp, omega_s = 0.05, 2 * np.pi
        for k in range(1, 126):
            q = q0.copy()
            q[0] += amp * (1 - np.cos(omega_s * k * r.period))
            r.servo_j(q)
            st = r.sync()
            errs.append(abs(st.target_q[0] - q[0]))
        # the controller's target follows through the emulated servoj filter (lookahead 0.1 s, gain 300 sent in
        # the registers): a critically damped filter of lag L = 0.1 + 1/300 s, omega = 2/L; for the sine its
        # steady error amplitude is amp |1 - H(j omega_s)|, H = omega^2 / (omega + j omega_s)^2 (continuous
        # approximation), plus up to a few periods of stream speed when packages come late on a loaded machine
        w = 2.0 / (r.lookahead_time + 1.0 / r.gain)
        lag_amp = amp * abs(1 - w * w / (w + 1j * omega_s) ** 2)
        slack = 5 * amp * omega_s * r.period
        assert 0.5 * lag_amp < max(errs) < 1.2 * lag_amp + slack
        assert r.faults_seen == []


def test_protective_stop_mid_stream(emu):
    with emu.robot() as r:
        st = r.sync()
        q = np.array(st.target_q)
        step = 0.9 * r.filter.max_step[0]
        with pytest.raises(ProtectiveStop):
            for k in range(400):
                q[0] += step
                r.servo_j(q)
                r.sync()
                if k == 60:
                    assert abs(emu.ask("status")["qd"][0]) > 0.05  # moving
                    emu.ask("pstop")
        assert k < 70
        qd = _wait_still(emu)
        assert qd.max() < 1e-3
        with pytest.raises((ProtectiveStop, NotRunning)):
            r.servo_j(q)


def test_emulator_killed_link_lost(emu):
    r = emu.robot()
    try:
        st = r.sync()
        q = np.array(st.target_q)
        for _ in range(20):
            q[0] += 0.002
            r.servo_j(q)
            r.sync()
        t_kill = time.monotonic()
        emu.kill()
        ok = 0
        with pytest.raises(LinkLost):
            for _ in range(100):  # bounded
                r.sync()
                ok += 1
        latency = time.monotonic() - t_kill
        assert ok <= 2  # at most the packages already on the wire
        assert latency < 1.0  # bounded (not a speed test); the figure is printed by benchmarks/
    finally:
        r.close()


@pytest.mark.parametrize("kw,window", [({"stall_periods": 2.0}, 0.016), ({"stall_periods": None}, 0.25)])
def test_stall_link_lost_within_stall_window(emu, kw, window):
    # stall detection: no package within the stall window -> LinkLost (emulator SIGSTOPped: sockets stay open).
    # {"stall_periods": None} overrides RELAXED: the default window, max(2 periods, 0.25 s)
    import os
    import signal

    r = emu.robot(**kw)
    try:
        assert r.client.stall_timeout == pytest.approx(window)
        r.sync()
        os.kill(emu.proc.pid, signal.SIGSTOP)
        t0 = time.monotonic()
        try:
            with pytest.raises(LinkLost, match="stalled|no data"):
                for _ in range(100):
                    r.sync()
            waited = time.monotonic() - t0
        finally:
            os.kill(emu.proc.pid, signal.SIGCONT)
        assert waited < window + 0.15  # within the window (+ scheduling slack on a shared machine)
    finally:
        r.close()


def _stream_until_moving(r, emu, attempts=5):
    """Stream 60 periods on the base joint at 0.9 x its cap. Under load on this shared machine a package can be
    late by more than 50 ms, which trips the host watchdog mid-stream (correctly); then start again (bounded)."""
    for _ in range(attempts):
        try:
            st = r.sync()  # inside the try: with keepalive=False a starved host can lose the program again here
            q = np.array(st.target_q)
            step = 0.9 * r.filter.max_step[0]
            for _ in range(60):
                q[0] += step
                r.servo_j(q)
                r.sync()
        except SafetyViolation as exc:
            assert any(w in str(exc).lower() for w in ("watchdog", "jump", "stale"))
            time.sleep(0.2)
            continue
        except NotRunning:  # the controller watchdog ended the program (keepalive=False): start it again
            r.restart_program()
            continue
        if abs(emu.ask("status")["qd"][0]) > 0.3:
            return r.watchdog_trips
    pytest.fail("could not stream 60 periods without a late package on this machine")


def test_host_watchdog_stops_the_arm(emu):
    # the host watchdog (default 50 ms) under test alone: the program's own STALE fault (40 ms of controller
    # time, tested in test_script_logic_servo_stale_jump_mode_exit) is pushed out to 480 ms here, because on a
    # loaded machine the two race (a starved host process lets the controller see the stale counter first;
    # both stop the arm, but this test is about the host side)
    script = rs.ServoScriptConfig.for_period(0.008, stale_limit=60)
    with emu.robot(relaxed=False, stall_periods=50.0, script_config=script) as r:
        trips = _stream_until_moving(r, emu)
        # the host stops commanding (keeps reading): after 50 ms the host watchdog sends STOP
        for _ in range(40):
            st = r.sync()
        assert r.watchdog_trips == trips + 1
        assert _wait_still(emu).max() < 1e-3
        assert emu.ask("status")["runtime_state"] == RuntimeState.PLAYING  # the program lives on
        with pytest.raises(SafetyViolation, match="host watchdog"):  # the broken stream is reported once
            r.servo_j(st.target_q)
        r.servo_j(st.target_q)  # then it takes commands again
        assert r.sync().can_move


def test_the_robot_contract(emu):
    """Each documented failure raises its RobotError subclass (tests/robot_contract.py, shared with the twin's
    PyBulletRobot): safety violation, move timeout, host watchdog trip, protective stop (the emulator's), link
    lost (the emulator child killed), closed. The host watchdog at 0.2 s and the program's STALE fault pushed
    out to 480 ms (60 periods), so that the host's watchdog is what stops a silent stream here, and late
    packages on this loaded machine neither trip it nor look like a dead link (stall window 50 periods)."""

    class Faults:
        def protective_stop(self):
            emu.ask("pstop")

        def cut_link(self):
            emu.kill()

    r = emu.robot(relaxed=False, stall_periods=50.0, safety=SafetyConfig(watchdog_timeout=0.2),
                  script_config=rs.ServoScriptConfig.for_period(0.008, watchdog_hz=2.0, stale_limit=60, max_step=0.2))
    try:
        check_robot_contract(r, Faults())
    finally:
        r.close()


def test_controller_refusal_is_a_robot_error(emu, monkeypatch):
    """A controller that refuses the set-up (here: a recipe) raises ControllerRefused, a RobotError."""
    monkeypatch.setattr("bridge.rtde.backend.OUTPUT_FIELDS", ("timestamp", "no_such_field"))
    with pytest.raises(ControllerRefused, match="no_such_field") as e:
        emu.robot()
    assert isinstance(e.value, RobotError)


def test_controller_watchdog_stops_the_arm_when_host_goes_silent(emu):
    r = emu.robot(relaxed=False, stall_periods=50.0, keepalive=False)
    try:
        _stream_until_moving(r, emu)
        time.sleep(0.3)  # the host sends nothing at all
        s = emu.ask("status")
        assert s["runtime_state"] == RuntimeState.STOPPED and s["program"] is None
        assert _wait_still(emu).max() < 1e-3
        with pytest.raises(NotRunning, match="runtime_state"):
            r.sync()
        r.restart_program()  # a new upload brings it back
        assert emu.ask("status")["program"] == "rockwalk_servo"
        r.sync()
    finally:
        r.close()


def test_safety_filter_on_the_real_path(emu):
    with emu.robot() as r:
        st = r.sync()
        with pytest.raises(SafetyViolation, match="not finite"):
            r.servo_j([float("nan")] * 6)
        q = np.array(st.target_q)
        q[1] += 0.2
        with pytest.raises(SafetyViolation, match="jump"):
            r.servo_j(q)
        with pytest.raises(ValueError, match="gain"):
            r.servo_j(st.target_q, gain=5000)
        st2 = r.sync()
        np.testing.assert_allclose(st2.target_q, st.target_q, atol=1e-9)  # nothing was sent


def test_dashboard_client(emu):
    with rs.DashboardClient(HOST, emu.ports["dashboard"]) as d:
        assert d.greeting.startswith("Connected: Universal Robots Dashboard Server")
        assert d.robotmode() == "RUNNING"
        assert d.safetystatus() == "NORMAL"
        with pytest.raises(rs.DashboardError, match="not in a protective stop"):
            d.unlock_protective_stop()
        emu.ask("pstop")
        assert d.safetystatus() == "PROTECTIVE_STOP"
        d.unlock_protective_stop()
        assert d.safetystatus() == "NORMAL"


# ---- the program's semantics, without sockets ---------------------------------------------------------------
class _Motion:
    def __init__(self):
        self.q = np.array(Q0)
        self.calls = []

    def servoj(self, q, lookahead_time=0.1, gain=300.0):
        self.calls.append(("servoj", tuple(q)))
        self.servo_params = (lookahead_time, gain)
        self.q = np.array(q)

    def stop(self, decel):
        self.calls.append(("stop", decel))


def _inputs(mode, counter, q):
    d = {rs.IN_MODE_NAME: mode, rs.IN_COUNTER_NAME: counter}
    d.update(zip(rs.IN_Q_NAMES, q))
    return d


def test_script_logic_servo_stale_jump_mode_exit():
    cfg = rs.ServoScriptConfig.for_period(0.008)
    lg, m = rs.RockwalkScriptLogic(cfg), _Motion()
    out = lg.start({rs.IN_COUNTER_NAME: 0})
    assert out[rs.OUT_STATUS_NAME] == rs.STATUS_READY
    q = np.array(Q0)
    for k in range(1, 4):
        q[0] += 0.01
        out = lg.period_step(_inputs(rs.MODE_SERVO, k, q), m)
    assert out[rs.OUT_STATUS_NAME] == rs.STATUS_SERVOING and out[rs.OUT_LAST_COUNTER_NAME] == 3
    assert m.calls[-1] == ("servoj", tuple(q))
    # stale counter in servo mode: after stale_limit periods -> stopj + FAULT_STALE (before the host's 50 ms)
    for _ in range(cfg.stale_limit + 1):
        out = lg.period_step(_inputs(rs.MODE_SERVO, 3, q), m)
    assert out[rs.OUT_FAULT_NAME] == rs.FAULT_STALE and m.calls[-1][0] == "stop"
    # the fault latches in servo mode and clears in IDLE
    out = lg.period_step(_inputs(rs.MODE_SERVO, 4, q), m)
    assert out[rs.OUT_STATUS_NAME] == rs.STATUS_FAULT
    out = lg.period_step(_inputs(rs.MODE_IDLE, 5, q), m)
    assert out[rs.OUT_STATUS_NAME] == rs.STATUS_READY and out[rs.OUT_FAULT_NAME] == rs.FAULT_NONE
    # a jump larger than max_step from the setpoint -> FAULT_JUMP, nothing servoed
    n = len(m.calls)
    out = lg.period_step(_inputs(rs.MODE_SERVO, 6, q + np.array([cfg.max_step * 1.5, 0, 0, 0, 0, 0])), m)
    assert out[rs.OUT_FAULT_NAME] == rs.FAULT_JUMP and all(c[0] != "servoj" for c in m.calls[n:])
    out = lg.period_step(_inputs(7, 7, q), m)
    assert out[rs.OUT_FAULT_NAME] == rs.FAULT_BAD_MODE
    # no watchdog in the loop itself: the program's rtde_set_watchdog arms the controller's (the emulator's
    # UrEmulator.set_watchdog, tested in test_rtde_emulator.py); an unchanged counter in IDLE is fine here
    for _ in range(100):
        out = lg.period_step(_inputs(rs.MODE_IDLE, 8, q), m)
    assert lg.running and out[rs.OUT_STATUS_NAME] == rs.STATUS_READY
    # exit
    lg2 = rs.RockwalkScriptLogic(cfg)
    lg2.start({})
    out = lg2.period_step(_inputs(rs.MODE_EXIT, 1, q), _Motion())
    assert not lg2.running and out[rs.OUT_STATUS_NAME] == rs.STATUS_EXITED


# ---- one servo model in both backends, over TCP -----------------------------------------------------------------
def _replay(r, per_tick, ticks_before):
    """Drive a PyBulletRobot with one command per period (None: no command; ("servo", q, la, g) / ("stop",)),
    after `ticks_before` idle periods. Returns target_q, actual_q per period and the modes."""
    for _ in range(ticks_before):
        r.sync()
    targets, actuals, modes = [], [], []
    for cmd in per_tick:
        if cmd is not None and cmd[0] == "servo":
            r.servo_j(cmd[1], lookahead_time=cmd[2], gain=cmd[3])
        elif cmd is not None and r.mode == "servo":  # STOP (or IDLE) while servoing: the program's stopj
            r.stop()
        modes.append(r.mode)
        st = r.sync()
        targets.append(st.target_q)
        actuals.append(st.q)
    return np.array(targets), np.array(actuals), modes


def test_servo_stream_over_tcp_gives_the_twins_setpoints(emu):
    """The scripted servo_j stream of test_pybullet_backend through RtdeRobot to the emulator (child process,
    TCP on 127.0.0.23, 125 Hz), every data package recorded by a second client. The emulator's target_q equals
    PyBulletRobot's for the commands the emulator actually had each period (read back from the program's
    LAST_COUNTER register) to 1e-9, and so does actual_q (same setpoints, same arm model, same number of steps).
    Against the twin fed on the ideal schedule (command k in effect from the period after the host's k-th sync)
    the setpoints differ only where the link delayed a command: within max |target difference| (the filter's
    impulse response is non-negative with unit sum) plus 2 x delay x top speed x period for each stop."""
    from bridge.pybullet_backend import PyBulletRobot
    from bridge.rtde.client import RtdeClient
    from test_pybullet_backend import Q0 as TWIN_Q0, _run_twin, servo_script
    from twin.sim.arm import Ur10Arm

    assert TWIN_Q0 == Q0
    T = 0.008
    script = servo_script(T, RELAXED["safety"])
    log: dict[int, tuple] = {}
    with emu.robot() as r:
        rec = RtdeClient(HOST, emu.ports["rtde"], queue_size=100_000, stall_periods=50.0)
        try:
            rec.send_output_setup(["timestamp", "target_q", "actual_q", rs.OUT_LAST_COUNTER_NAME], frequency=125.0)
            rec.start()
            first = rec.receive(timeout=2.0)  # the recorder is live: the stream starts after its first package
            while r.sync().timestamp <= first["timestamp"]:
                pass
            send = r.client.send

            def logged_send(recipe, values):
                log[int(values[1])] = tuple(values)
                send(recipe, values)

            r.client.send = logged_send
            states, sent = _run_twin(r, script)
            assert r.faults_seen == [] and r.watchdog_trips == 0
            time.sleep(0.1)
            pkgs = [first]
            while rec.pending():
                pkgs.append(rec.receive(timeout=1.0))
        finally:
            rec.close()
    ticks = np.array([round(p["timestamp"] / T) for p in pkgs])
    assert np.all(np.diff(ticks) == 1), "the recorder missed packages"
    last = round(states[-1].timestamp / T)
    keep = ticks <= last
    pkgs, ticks = [p for p, k in zip(pkgs, keep) if k], ticks[keep]
    host_ticks = [round(s.timestamp / T) for s in states]
    assert ticks[0] <= host_ticks[0] and ticks[-1] == last  # the recorder saw the whole stream

    def command(values):
        mode, q, la, g = int(values[0]), values[2:8], float(values[9]), float(values[10])
        if mode == rs.MODE_SERVO:
            return "servo", np.array(q, dtype=float), la, g
        return ("stop",) if mode == rs.MODE_STOP else None  # IDLE: the program stops a servoing arm; none here

    # what the emulator had each period (unknown counters: the IDLE packages before the log started)
    actual_cmds = [command(log[c]) if c in log else None for c in (int(p[rs.OUT_LAST_COUNTER_NAME]) for p in pkgs)]
    # the ideal schedule: script item n, sent after the host's sync n (states[n]), in effect from the next tick on
    ideal_cmds = [None] * len(pkgs)
    la_g = (0.1, 300.0)
    for n, (item, q) in enumerate(zip(script, sent)):
        if item[0] == "servo":
            la_g = (item[2], item[3])
        cmd = ("servo", q, *la_g) if q is not None else ("stop",) if item[0] == "stop" else None
        if cmd is None:
            continue
        k0 = host_ticks[n] + 1 - int(ticks[0])
        k1 = (host_ticks[n + 1] + 1 if n + 1 < len(host_ticks) else last + 1) - int(ticks[0])
        for k in range(max(k0, 0), k1):
            ideal_cmds[k] = cmd
        for k in range(k1, len(pkgs)):  # until the next command: STOP stays in effect
            if cmd[0] == "stop":
                ideal_cmds[k] = cmd
    emu_target = np.array([p["target_q"] for p in pkgs])
    emu_actual = np.array([p["actual_q"] for p in pkgs])
    # the replay's filter must pass every command unchanged, also when the link let the emulator see several
    # stream steps at once (a host catching up after a delay sends a burst): the stream's caps, not the filter's
    replay_safety = SafetyConfig(speed_fraction=1.0, tcp_speed_max=3.0, watchdog_timeout=0.5)

    def twin(cmds):
        arm = Ur10Arm.standalone(q0=Q0)
        try:
            return _replay(PyBulletRobot(arm, T, safety=replay_safety), cmds, int(ticks[0]) - 1)
        finally:
            arm.close()

    tw_target, tw_actual, tw_modes = twin(actual_cmds)
    d_target = float(np.max(np.abs(tw_target - emu_target)))
    d_actual = float(np.max(np.abs(tw_actual - emu_actual)))
    id_target, id_actual, id_modes = twin(ideal_cmds)
    # The bound. Each side, each period, is servoing (towards its command), braking, or at rest (= servoing
    # towards its held setpoint). Where neither brakes, the setpoints are the same linear filter (no cap binds
    # in this stream) of two target sequences, whose impulse response is non-negative with unit sum: they differ
    # by at most the largest target difference du. A period where one side brakes and the other does not (a
    # stop the link delayed) adds at most 2 v_max T (a period more at <= v_max, then a braking distance longer
    # by < v_max T); braking from speeds that differ by dv adds at most dv (v_max / decel + T).
    decel = SafetyConfig().stop_decel
    tw_v = np.diff(tw_target, axis=0, prepend=tw_target[:1]) / T
    id_v = np.diff(id_target, axis=0, prepend=id_target[:1]) / T
    v_max = float(max(np.max(np.abs(tw_v)), np.max(np.abs(id_v))))

    def target_of(cmds, modes, targets, k):
        if modes[k] == "servo":
            return cmds[k][1] if cmds[k] is not None and cmds[k][0] == "servo" else None
        if modes[k] == "hold":
            return targets[k - 1] if k > 0 else targets[0]
        return None  # braking

    du, mismatched, dv_stops = 0.0, 0, 0.0
    for k in range(len(pkgs)):
        ua, ui = target_of(actual_cmds, tw_modes, tw_target, k), target_of(ideal_cmds, id_modes, id_target, k)
        if ua is not None and ui is not None:
            du = max(du, float(np.max(np.abs(np.asarray(ua) - np.asarray(ui)))))
        elif (tw_modes[k] == "stop") != (id_modes[k] == "stop"):
            mismatched += 1
        if k > 0 and "stop" in (tw_modes[k], id_modes[k]) and "stop" not in (tw_modes[k - 1], id_modes[k - 1]):
            dv_stops += float(np.max(np.abs(tw_v[k - 1] - id_v[k - 1])))
    bound = du + 2 * mismatched * v_max * T + dv_stops * (v_max / decel + T) + 1e-9
    late = sum(1 for a, b in zip(actual_cmds, ideal_cmds) if (a is None) != (b is None) or (
        a is not None and (a[0] != b[0] or (a[0] == "servo" and not np.array_equal(a[1], b[1])))))
    i_target = float(np.max(np.abs(id_target - emu_target)))
    i_actual = float(np.max(np.abs(id_actual - emu_actual)))
    print(f"\nTCP, {len(pkgs)} periods at 125 Hz; {late} periods with a command other than the ideal schedule's; "
          f"replayed twin vs emulator: target_q {d_target:.3g} rad, actual_q {d_actual:.3g} rad; ideal-schedule twin "
          f"vs emulator: target_q {i_target:.3g} rad (bound {bound:.3g}), actual_q {i_actual:.3g} rad")
    assert d_target <= 1e-9
    assert d_actual <= 1e-9  # the same setpoints into the same arm model, stepped alike
    assert i_target <= bound
    assert i_actual <= bound  # the arm's own joint servo (a lag) does not amplify a setpoint difference
    if not late:
        assert i_target <= 1e-9
