"""The UR emulator served from the PyBullet arm (twin.sim.arm.Ur10Arm): data, dashboard, script port, faults,
malformed input. The project's client reads it; ur_rtde is tested in test_ur_rtde_compat.py."""
import socket
import time

import numpy as np
import pytest

from bridge.rtde import codec, dashboard
from bridge.rtde.client import RtdeClient
from bridge.rtde.emulator import UrEmulator, parse_controller_version
from rtde_fixtures import UR10_HOME, KinematicArm, loopback_host, pybullet_arm
from twin.robot.interfaces import RuntimeState, SafetyMode
from twin.model import ur10


@pytest.fixture(scope="module")
def emu():
    arm = pybullet_arm()
    e = UrEmulator(arm, host=loopback_host(), rtde_port=0, dashboard_port=0, script_port=0)
    yield e
    e.close()
    arm.close()


def _client(e):
    return RtdeClient(e.host, e.ports["rtde"], timeout=2.0)


class Dash:
    def __init__(self, e):
        self.s = socket.create_connection((e.host, e.ports["dashboard"]), timeout=2.0)
        self.f = self.s.makefile("r")
        self.greeting = self.f.readline().strip()

    def __call__(self, cmd):
        self.s.sendall((cmd + "\n").encode())
        return self.f.readline().strip()

    def close(self):
        self.f.close()
        self.s.close()


def _upload(e, text):
    with socket.create_connection((e.host, e.ports["script"]), timeout=2.0) as s:
        s.sendall(text.encode())


def _wait(pred, timeout=3.0):
    deadline = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < deadline, "condition not reached in time"
        time.sleep(0.01)


def test_binds_loopback_by_default():
    e = UrEmulator(KinematicArm(), rtde_port=0, dashboard_port=0, script_port=0, start=False)
    try:
        assert e.rtde.address[0] == "127.0.0.1" and e.dashboard.address[0] == "127.0.0.1"
    finally:
        e.close()


def test_published_state_is_the_pybullet_arm(emu):
    with _client(emu) as c:
        c.send_output_setup(["timestamp", "actual_q", "actual_qd", "target_q", "actual_TCP_pose"])
        c.start()
        pkgs = [c.receive() for _ in range(10)]
    assert type(emu.arm).__name__ == "Ur10Arm"
    ts = [p["timestamp"] for p in pkgs]
    assert np.allclose(np.diff(ts), 0.002, atol=1e-9)
    # every package is the arm at that instant: the TCP pose is twin.model.ur10's FK of the published joints
    for p in pkgs:
        assert np.allclose(ur10.fk(p["actual_q"]), ur10.pose_to_matrix(*p["actual_TCP_pose"]), atol=1e-9)
    assert np.allclose(pkgs[-1]["actual_q"], UR10_HOME, atol=2e-3)  # holding home under gravity


def test_script_upload_dashboard_and_protective_stop(emu):
    d = Dash(emu)
    with _client(emu) as c:
        c.send_output_setup(["runtime_state", "output_int_register_0", "safety_mode", "safety_status_bits",
                             "robot_status_bits"])
        c.start()
        assert d.greeting == dashboard.GREETING
        _upload(emu, "def rtde_control():\n  global reg_offset_int = 0\n  rtde_cmd()\nend\n")
        _wait(lambda: c.receive_latest()["runtime_state"] == RuntimeState.PLAYING)
        p = c.receive_latest()
        assert p["output_int_register_0"] == 1 and p["robot_status_bits"] & 2
        assert d("programState").startswith("PLAYING") and d("running") == "Program running: true"
        emu.inject_protective_stop()
        _wait(lambda: c.receive_latest()["safety_mode"] == SafetyMode.PROTECTIVE_STOP)
        p = c.receive_latest()
        assert p["runtime_state"] == RuntimeState.STOPPED and p["safety_status_bits"] & (1 << 2)
        assert d("safetystatus") == "Safetystatus: PROTECTIVE_STOP"
        assert d("unlock protective stop") == "Protective stop releasing"
        _wait(lambda: c.receive_latest()["safety_mode"] == SafetyMode.NORMAL)
        assert d("unlock protective stop").startswith("Cannot unlock")
        emu.inject_emergency_stop()
        _wait(lambda: c.receive_latest()["safety_status_bits"] & (1 << 7))
        assert d("robotmode") == "Robotmode: POWER_OFF"
        emu.release_emergency_stop()
        assert d("power on") == "Powering on" and d("robotmode") == "Robotmode: IDLE"
        assert d("brake release") == "Brake releasing" and d("robotmode") == "Robotmode: RUNNING"
        assert d("load /programs/x.urp") == "Loading program: /programs/x.urp"
        assert d("play") == "Starting program" and d("pause") == "Pausing program"
        assert d("stop") == "Stopped" and d("programState") == "STOPPED /programs/x.urp"
        assert d("is in remote control") == "true"
        assert d("PolyscopeVersion").startswith("URSoftware 5.11.0.0")
        assert d("frobnicate").startswith("could not understand")
        assert d("quit") == "Disconnected"
    d.close()


def test_malformed_packets_get_a_message_and_a_drop_never_a_hang(emu):
    for garbage in (b"\x00\x01\x00", b"\x00\x05Z\x00\x00", b"GET / HTTP/1.1\r\n\r\n"):
        s = socket.create_connection((emu.host, emu.ports["rtde"]), timeout=2.0)
        s.sendall(garbage)
        r = codec.PacketReader(s)
        t, payload = r.read(2.0)
        assert t == ord("M")
        assert "malformed" in codec.unpack_text_message(payload, protocol=1).message
        with pytest.raises(codec.ConnectionClosed):
            r.read(2.0)
        s.close()
    # a bad data package keeps the client (the framing is intact) and is answered with a message
    with _client(emu) as c:
        c.send_input_setup(["input_int_register_44"])
        c.send_output_setup(["timestamp"])
        c.start()
        c._send_bytes(b"\x00\x05U\x01\x00")  # recipe 1 needs 5 payload bytes, got 2
        _wait(lambda: any("bad data package" in m.message for m in c.messages()))
        assert c.receive()["timestamp"] > 0
    # an output setup asking for more than the controller rate is refused
    with _client(emu) as c:
        with pytest.raises(codec.RecipeError, match="refused"):
            c._setup_outputs(("timestamp",), 1000.0)


def test_incomplete_packet_is_dropped_after_a_deadline(emu):
    s = socket.create_connection((emu.host, emu.ports["rtde"]), timeout=5.0)
    s.sendall(b"\x00\x40U\x01")
    t0 = time.monotonic()
    r = codec.PacketReader(s)
    assert r.read(5.0)[0] == ord("M")
    with pytest.raises(codec.ConnectionClosed):
        r.read(5.0)
    assert 1.5 < time.monotonic() - t0 < 4.0
    s.close()


def test_constructor_validation():
    with pytest.raises(ValueError, match="controller_version"):
        parse_controller_version("five")
    assert parse_controller_version("3.15") == (3, 15, 0, 0)
    with pytest.raises(ValueError, match="frequency"):
        UrEmulator(KinematicArm(), frequency=-1, start=False)
    with pytest.raises(ValueError, match="rtde_port"):
        UrEmulator(KinematicArm(), rtde_port=70000, start=False)


# ---- the controller's RTDE watchdog (rtde_set_watchdog), deterministic: the emulator ticked by hand ------------
from bridge.rtde import script as rs  # noqa: E402


def _ticked_emulator(controller_version="3.15"):
    return UrEmulator(KinematicArm(), host=loopback_host(), rtde_port=0, dashboard_port=0, script_port=0,
                      controller_version=controller_version, protocols=[rs.RockwalkScriptProtocol], start=False)


def _package(mode, counter, q, lookahead=0.1, gain=300.0):
    d = {rs.IN_MODE_NAME: mode, rs.IN_COUNTER_NAME: counter, rs.IN_SERVO_T_NAME: 0.008,
         rs.IN_LOOKAHEAD_NAME: lookahead, rs.IN_GAIN_NAME: gain}
    d.update(zip(rs.IN_Q_NAMES, (float(v) for v in q)))
    return d


def test_watchdog_stop_host_goes_silent_arm_stops_program_stopped():
    e = _ticked_emulator()
    try:
        cfg = rs.ServoScriptConfig.for_period(0.008)  # watchdog 10 Hz on the counter register, "stop"
        e.load_script(rs.render_script(cfg))
        assert e.runtime_state == RuntimeState.PLAYING and rs.IN_COUNTER_NAME in e.watchdogs
        q = np.array(UR10_HOME)
        for k in range(1, 120):  # ramp the base at 1.5 rad/s (within the script's max step 3.14 x 8 ms)
            q[0] += 1.5 * 0.008
            e.write_inputs(_package(rs.MODE_SERVO, k, q))
            e.tick()
        assert e.runtime_state == RuntimeState.PLAYING and e.motion.qd[0] > 1.0
        silent = 0
        while e.runtime_state == RuntimeState.PLAYING:  # the host sends nothing from now on
            e.tick()
            silent += 1
            assert silent < 100
        # the watchdog window is 1/10 Hz = 100 ms: the program stops in the 13th silent period of 8 ms (12 x 8 =
        # 96 ms still inside). (The program's own STALE fault, 5 periods, stopped the arm first.)
        assert silent == 13
        assert e.runtime_state == RuntimeState.STOPPED and e.script_protocol is None and not e.watchdogs
        assert e.watchdog_trips[-1][1:] == (rs.IN_COUNTER_NAME, "stop")
        for _ in range(200):
            e.tick()
        assert np.max(np.abs(e.motion.qd)) == 0.0 and np.max(np.abs(e.arm.joint_velocities())) == 0.0
    finally:
        e.close()


def test_watchdog_stop_decelerates_the_arm_within_its_window():
    """No program fault in between: the watchdog alone stops a moving arm (speedj-like stream in IDLE can't
    move, so a protocol that servos without its own stale check is used)."""
    e = _ticked_emulator()
    try:
        e.load_script("def rtde_control():\n  global reg_offset_int = 0\n  rtde_cmd()\nend\n")  # ur_rtde's
        e.write_inputs({"input_int_register_0": 35, "input_double_register_0": 10.0})  # setWatchdog(10 Hz)
        e.tick()
        assert e.watchdogs["input_int_register_0"].action == "stop"
        e.write_inputs({"input_int_register_0": 0})
        e.tick()
        speed = [0.5, 0, 0, 0, 0, 0]
        for _ in range(60):  # speedJ is realtime: applied every period while the command register says so
            e.write_inputs({"input_int_register_0": 9, **{f"input_double_register_{j}": v for j, v in enumerate(speed)},
                            "input_double_register_6": 5.0})
            e.tick()
        assert e.motion.qd[0] == pytest.approx(0.5)
        silent = 0
        while e.runtime_state == RuntimeState.PLAYING:
            e.tick()
            silent += 1
            assert silent < 100
        assert silent == 13  # 100 ms window at 8 ms: the 13th silent period (12 x 8 = 96 ms still inside)
        # decelerating at the program-stop ramp: 0.5 rad/s at 10 rad/s^2 -> rest within 0.05 s (7 periods)
        n = 0
        while np.any(e.motion.qd != 0.0):
            e.tick()
            n += 1
            assert n < 100
        assert n <= 7
    finally:
        e.close()


def test_watchdog_same_value_keeps_the_program_alive():
    """An *update* is a package carrying the field: a host repeating the same counter (IDLE) keeps it alive."""
    e = _ticked_emulator()
    try:
        e.load_script(rs.render_script(rs.ServoScriptConfig.for_period(0.008)))
        pkg = _package(rs.MODE_IDLE, 42, UR10_HOME)
        for k in range(1000):  # 8 s of controller time, one identical package every 12 periods (96 ms < 100 ms)
            if k % 12 == 0:
                e.write_inputs(pkg)
            e.tick()
        assert e.runtime_state == RuntimeState.PLAYING and not e.watchdog_trips
        assert e.read_input(rs.IN_COUNTER_NAME) == 42
    finally:
        e.close()


def test_watchdog_pause_and_ignore_actions_and_resume():
    e = _ticked_emulator()
    try:
        e.load_script("def rtde_control():\n  global reg_offset_int = 0\n  rtde_cmd()\nend\n")
        e.set_watchdog("input_int_register_7", 50.0, "ignore")
        for _ in range(20):
            e.tick()
        assert e.runtime_state == RuntimeState.PLAYING and len(e.watchdog_trips) >= 5  # tripped, ignored
        e.set_watchdog("input_int_register_7", 0)  # removed
        e.set_watchdog("input_int_register_8", 50.0, "pause")
        for _ in range(4):
            e.tick()
        assert e.runtime_state == RuntimeState.PAUSED and e.script_protocol is not None
        assert e.db_play() and e.runtime_state == RuntimeState.PLAYING  # resumed from the dashboard
        with pytest.raises(ValueError, match="not an RTDE input"):
            e.set_watchdog("output_int_register_0", 10.0, "stop")
        with pytest.raises(ValueError, match="action"):
            e.set_watchdog("input_int_register_8", 10.0, "explode")
    finally:
        e.close()


def test_socket_client_repeating_the_same_package_keeps_the_program_alive():
    """The same over loopback TCP with the project's client (watchdog 5 Hz: robust on a loaded machine)."""
    e = UrEmulator(KinematicArm(), host=loopback_host(), rtde_port=0, dashboard_port=0, script_port=0,
                   controller_version="3.15", protocols=[rs.RockwalkScriptProtocol])
    try:
        with _client(e) as c:
            inp = c.send_input_setup(list(rs.INPUT_NAMES))
            c.send_output_setup(["runtime_state"])
            c.start()
            pkg = _package(rs.MODE_IDLE, 7, UR10_HOME)
            c.send(inp, pkg)
            _upload(e, rs.render_script(rs.ServoScriptConfig.for_period(0.008, watchdog_hz=5.0)))
            _wait(lambda: e.script_protocol is not None)
            t_end = time.monotonic() + 1.0  # five watchdog windows of 200 ms
            while time.monotonic() < t_end:
                c.send(inp, pkg)
                time.sleep(0.02)
            assert e.runtime_state == RuntimeState.PLAYING and not e.watchdog_trips
            time.sleep(0.5)  # silent for 2.5 windows
            assert e.runtime_state == RuntimeState.STOPPED and e.watchdog_trips
            assert c.receive_latest()["runtime_state"] == RuntimeState.STOPPED
    finally:
        e.close()
