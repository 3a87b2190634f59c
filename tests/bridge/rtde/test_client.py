"""The project's RTDE client against the emulator over loopback TCP (kinematic stand-in arm: protocol level)."""
import socket
import threading
import time

import pytest

from bridge.rtde import codec
from bridge.rtde.client import RtdeClient, stall_window
from bridge.rtde.emulator import UrEmulator
from rtde_fixtures import KinematicArm, loopback_host
from twin.robot.interfaces import LinkLost


@pytest.fixture
def emu():
    e = UrEmulator(KinematicArm(), host=loopback_host(), rtde_port=0, dashboard_port=0, script_port=0)
    yield e
    e.close()


def client(e, **kw) -> RtdeClient:
    return RtdeClient(e.host, e.ports["rtde"], timeout=2.0, **kw)


def test_handshake_version_and_default_rate(emu):
    with client(emu) as c:
        assert c.protocol == 2
        assert c.controller_version == (5, 11, 0, 0)
        assert c.default_frequency == 500.0


def test_cb3_controller_defaults_to_125_hz():
    e = UrEmulator(KinematicArm(), host=loopback_host(), rtde_port=0, dashboard_port=0, script_port=0,
                   controller_version="3.15")
    try:
        assert e.frequency == 125.0
        with client(e) as c:
            assert c.controller_version == (3, 15, 0, 0) and c.default_frequency == 125.0
            c.send_output_setup(["timestamp"])
            c.start()
            ts = [c.receive()["timestamp"] for _ in range(5)]
        steps = [b - a for a, b in zip(ts, ts[1:])]
        assert steps == pytest.approx([0.008] * 4, abs=1e-9)
    finally:
        e.close()


def test_values_equal_the_simulated_arm(emu):
    with client(emu) as c:
        c.send_output_setup(["timestamp", "actual_q", "robot_mode", "safety_mode", "runtime_state"])
        c.start()
        pkgs = [c.receive() for _ in range(20)]
    ts = [p["timestamp"] for p in pkgs]
    assert all(b - a == pytest.approx(0.002, abs=1e-9) for a, b in zip(ts, ts[1:]))  # no package lost
    assert pkgs[-1]["actual_q"] == pytest.approx(emu.arm.joint_positions(), abs=0)
    assert pkgs[-1]["robot_mode"] == 7 and pkgs[-1]["safety_mode"] == 1 and pkgs[-1]["runtime_state"] == 1


def test_not_found_names_the_fields(emu):
    with client(emu) as c:
        with pytest.raises(codec.RecipeError) as e:
            c.send_output_setup(["timestamp", "actual_qq", "bogus"])
        assert e.value.not_found == ("actual_qq", "bogus")
        with pytest.raises(codec.RecipeError, match="NOT_FOUND: output_int_register_0"):
            c.send_input_setup(["output_int_register_0"])


def test_in_use_across_clients_and_released_on_disconnect(emu):
    a = client(emu)
    b = client(emu)
    try:
        a.send_input_setup(["input_int_register_24", "input_double_register_24"])
        with pytest.raises(codec.RecipeError) as e:
            b.send_input_setup(["input_double_register_24", "input_double_register_25"])
        assert e.value.in_use == ("input_double_register_24",)
        a.close()
        deadline = time.monotonic() + 2
        while True:
            try:
                b.send_input_setup(["input_double_register_24"])
                break
            except codec.RecipeError:
                assert time.monotonic() < deadline, "input not released after its owner disconnected"
                time.sleep(0.02)
    finally:
        a.close()
        b.close()


def test_input_register_echo(emu):
    with client(emu) as c:
        inp = c.send_input_setup(["input_int_register_30", "input_double_register_30"])
        c.send_output_setup(["input_int_register_30", "input_double_register_30"])
        c.start()
        c.send(inp, {"input_int_register_30": -12345, "input_double_register_30": 0.5})
        deadline = time.monotonic() + 2
        while True:
            p = c.receive()
            if p["input_int_register_30"] == -12345:
                assert p["input_double_register_30"] == 0.5
                break
            assert time.monotonic() < deadline


def test_multiple_output_recipes_and_lower_frequency(emu):
    with client(emu) as c:
        fast = c.send_output_setup(["timestamp"], 500)
        slow = c.send_output_setup(["timestamp", "actual_q"], 125)
        assert (fast.recipe_id, slow.recipe_id) == (1, 2)
        c.start()
        got = [c.receive() for _ in range(25)]
    n_fast = sum(p.recipe_id == 1 for p in got)
    n_slow = sum(p.recipe_id == 2 for p in got)
    assert n_fast >= 4 * n_slow - 4 and n_slow >= 4


def test_protocol_v1(emu):
    with client(emu, protocol=1) as c:
        assert c.protocol == 1
        c.send_output_setup(["timestamp", "actual_q"])
        c.start()
        p1, p2 = c.receive(), c.receive()
        assert p2["timestamp"] - p1["timestamp"] == pytest.approx(0.002)


def _listening_socket():
    """A one-client TCP server socket on a fresh loopback address (a hand-written fake controller)."""
    srv = socket.socket()
    host = loopback_host()
    srv.bind((host, 0))
    srv.listen(1)
    return srv, host


def test_v1_fallback_when_v2_is_refused():
    srv, host = _listening_socket()

    def serve():
        conn, _ = srv.accept()
        r = codec.PacketReader(conn)
        for _ in range(3):
            t, payload = r.read(2.0)
            if t == ord("V"):
                v = codec.unpack_protocol_request(payload)
                conn.sendall(codec.pack_success(t, v == 1))
            elif t == ord("v"):
                conn.sendall(codec.pack_version_reply((3, 2, 19171, 0)))
        conn.close()

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    c = RtdeClient(host, srv.getsockname()[1], timeout=2.0)
    try:
        assert c.protocol == 1 and c.controller_version == (3, 2, 19171, 0)
    finally:
        c.close()
        srv.close()
        th.join(2)


def test_emulator_closed_mid_run_raises_linklost_within_two_periods():
    e = UrEmulator(KinematicArm(), host=loopback_host(), rtde_port=0, dashboard_port=0, script_port=0)
    c = client(e)
    try:
        c.send_output_setup(["timestamp"])
        c.start()
        c.receive()
        e.close()
        t0 = time.monotonic()
        with pytest.raises(LinkLost):
            while True:
                c.receive()  # drain what was in flight, then the drop
        assert time.monotonic() - t0 < 2 * 0.002 + 0.05  # +50 ms for thread scheduling on a shared machine
    finally:
        c.close()
        e.close()


def test_drop_link_is_immediate(emu):
    with client(emu) as c:
        c.send_output_setup(["timestamp"])
        c.start()
        c.receive()
        emu.drop_link()
        with pytest.raises(LinkLost, match="closed|lost|reset"):
            for _ in range(1000):
                c.receive()


def _seconds_until_stall_error(c, emu):
    """Stall the emulator's stream and time how long the client takes to raise LinkLost ('stalled')."""
    emu.stall()
    t0 = time.monotonic()
    with pytest.raises(LinkLost, match="stalled"):
        for _ in range(1000):
            c.receive()
    return time.monotonic() - t0


def test_stall_detected_after_n_periods(emu):
    with client(emu, stall_periods=25) as c:
        c.send_output_setup(["timestamp"])
        c.start()
        c.receive()
        waited = _seconds_until_stall_error(c, emu)
        assert 0.0 < waited < 25 * 0.002 + 0.1
        emu.unstall()
        assert c.receive(timeout=1.0)["timestamp"] > 0


def test_default_stall_window_is_max_of_two_periods_and_250_ms():
    assert stall_window(0.002) == 0.25 and stall_window(0.008) == 0.25  # 4 ms / 16 ms -> 0.25 s
    assert stall_window(0.2) == pytest.approx(0.4)  # a slow recipe (5 Hz): two periods
    assert stall_window(0.002, stall_periods=25) == pytest.approx(0.05)  # explicit periods: exactly that
    assert stall_window(0.002, stall_timeout=0.3) == 0.3
    c = RtdeClient("127.0.0.1", connect=False)
    c.frequency = 125.0
    assert c.stall_timeout == 0.25
    c = RtdeClient("127.0.0.1", connect=False, stall_periods=2)
    c.frequency = 500.0
    assert c.stall_timeout == pytest.approx(0.004)
    for kw, name in (({"stall_periods": 0}, "stall_periods"), ({"stall_timeout": -1.0}, "stall_timeout"),
                     ({"stall_timeout": float("nan")}, "stall_timeout"), ({"stall_periods": True}, "stall_periods")):
        with pytest.raises(ValueError, match=name):
            RtdeClient("127.0.0.1", connect=False, **kw)
    with pytest.raises(ValueError, match="not both"):
        RtdeClient("127.0.0.1", connect=False, stall_periods=2, stall_timeout=0.1)


def test_default_stall_window_rides_out_a_short_gap_and_detects_a_stall_within_it(emu):
    with client(emu) as c:  # defaults: 500 Hz -> window 0.25 s
        c.send_output_setup(["timestamp"])
        c.start()
        assert c.stall_timeout == 0.25
        c.receive()
        emu.stall()  # a 50 ms gap (25 periods; the old 2-period window called this a lost link)
        time.sleep(0.05)
        emu.unstall()
        for _ in range(20):
            c.receive()
        c.receive_latest()
        waited = _seconds_until_stall_error(c, emu)
        # from the last package (at most one period + in-flight before t0) to the error: the window, + slack
        # for thread scheduling on a shared machine
        assert 0.25 - 0.01 < waited < 0.25 + 0.1
        emu.unstall()
        assert c.receive(timeout=1.0)["timestamp"] > 0


def test_reconnect_redoes_handshake_and_recipes(emu):
    with client(emu) as c:
        inp = c.send_input_setup(["input_int_register_40"])
        c.send_output_setup(["timestamp", "input_int_register_40"])
        c.start()
        c.receive()
        emu.drop_link()
        with pytest.raises(LinkLost):
            for _ in range(1000):
                c.receive()
        c.reconnect()
        assert c.started
        c.send(inp, [77])
        deadline = time.monotonic() + 2
        while c.receive()["input_int_register_40"] != 77:
            assert time.monotonic() < deadline


def test_connect_refused_is_linklost():
    host = loopback_host()
    s = socket.socket()
    s.bind((host, 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(LinkLost, match="cannot connect"):
        RtdeClient(host, port, timeout=0.5)


def test_bad_arguments(emu):
    with pytest.raises(ValueError, match="port"):
        RtdeClient("127.0.0.1", 0)
    with client(emu) as c:
        with pytest.raises(ValueError, match="frequency"):
            c.send_output_setup(["timestamp"], 1000)
        with pytest.raises(ValueError, match="one string"):
            c.send_output_setup("timestamp")
        with pytest.raises(codec.RtdeError, match="not started"):
            c.receive()


def test_garbage_from_the_server_is_a_clear_error_not_a_hang():
    srv, host = _listening_socket()

    def serve():
        conn, _ = srv.accept()
        conn.recv(100)
        conn.sendall(b"\x00\x01XYZ")  # size 1 < header
        time.sleep(0.5)
        conn.close()

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    t0 = time.monotonic()
    with pytest.raises(LinkLost, match="malformed"):
        RtdeClient(host, srv.getsockname()[1], timeout=2.0)
    assert time.monotonic() - t0 < 1.0
    srv.close()
    th.join(2)


def test_text_messages_are_collected(emu):
    with client(emu) as c:
        c.send_output_setup(["timestamp"])
        c.start()
        emu.text_message("hello from the controller", codec.MessageLevel.INFO)
        deadline = time.monotonic() + 1
        while not (msgs := c.messages()):
            assert time.monotonic() < deadline
            time.sleep(0.01)
        assert msgs[0].message == "hello from the controller" and msgs[0].source == "UrEmulator"
        c.send_message("hello controller")
        deadline = time.monotonic() + 1
        while not emu.messages_received:
            assert time.monotonic() < deadline
            time.sleep(0.01)
        assert emu.messages_received[0].message == "hello controller"


def test_a_receive_after_a_frozen_host_reads_what_waits_in_the_socket_before_declaring_a_stall(emu):
    """A host frozen longer than the stall window (SIGSTOP, a VM pause) wakes with its reader thread behind: the
    packages sent meanwhile wait in the socket. Played here by holding the client's lock (the reader cannot queue
    anything) for more than the window while the emulator goes on publishing; the receive made on waking must
    return them, not report a stall of its own."""
    with client(emu, stall_timeout=0.1) as c:
        c.send_output_setup(["timestamp"])
        c.start()
        c.receive()
        for attempt in range(3):
            with c._cv:  # the reader is stuck at its next package
                time.sleep(0.25)
                waiting = c._unread_bytes()  # the precondition: the emulator published meanwhile (a loaded
                if waiting:  # machine may starve it: then try again)
                    pkg = c.receive()
                    break
        assert waiting, "the emulator published nothing in 0.25 s, three times"
        assert pkg["timestamp"] > 0
