"""SerialImu over a real pty pair and real loopback TCP (the streamer and imu-emulate: tests/bridge/test_imu_stream.py)."""
from __future__ import annotations

import os
import random
import socket
import threading
import time
import tty

import numpy as np
import pytest

from bridge import imu_protocol as P
from bridge.serial_imu import ImuLinkLost, SerialImu, SerialImuConfig
from twin.robot import interfaces
from twin.robot.interfaces import Imu, ImuSample
from imu_helpers import collect, wait_for

BANNER = b"# RWIMU test device\r\n"


def line(seq, t_us, gz=0.0):
    return P.format_line(ImuSample(seq=seq, t_device=0.0, t_host=0.0, quat=(1.0, 0.0, 0.0, 0.0), gyro=(0.0, 0.0, gz),
                                   accel=(0.0, 0.0, 9.81), calib=252), t_us=t_us)


class LineServer:
    """A loopback TCP server that plays a script (bytes to send, floats to sleep) to one client, then hangs up."""

    def __init__(self, port=0):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", port))
        self.sock.listen(1)
        self.sock.settimeout(5.0)
        self.port = self.sock.getsockname()[1]
        self.url = f"socket://127.0.0.1:{self.port}"
        self.sent_at: list[float] = []

    def play(self, script, *, close_listener=True, boot=0.2):
        """`boot`: pause after accept, like the Mega's reset on open (pyserial flushes input when it opens)."""
        def run():
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            time.sleep(boot)
            with conn:
                for item in script:
                    if isinstance(item, float):
                        time.sleep(item)
                    else:
                        conn.sendall(item)
            if close_listener:
                self.sock.close()

        th = threading.Thread(target=run, daemon=True)
        th.start()
        return th


# ---- through a real tty --------------------------------------------------------------------------------------
def test_pty_end_to_end_counts_gaps_and_bad_lines():
    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    good = [s for s in range(100) if s not in (30, 31, 32)]
    stream = BANNER
    for s in good:
        ln = line(s, 5_000_000 + 10_000 * s)
        if s == 60:
            ln = ln[:20] + (b"9" if ln[20:21] != b"9" else b"8") + ln[21:]  # one digit changed: checksum fails
        stream += ln
        if s == 70:
            stream += b"\x00\xffnoise$$\r\n"
    rng = random.Random(0)

    def writer():
        i = 0
        while i < len(stream):
            n = rng.randint(1, 200)
            os.write(master, stream[i : i + n])
            i += n
            time.sleep(0.002)

    imu = SerialImu(path, wait_banner=True, banner_timeout=5.0)
    try:
        assert isinstance(imu, Imu)
        th = threading.Thread(target=writer, daemon=True)
        th.start()
        got = collect(imu, len(good) - 1)
        th.join(5)
        st = imu.stats()
        assert [s.seq for s in got] == [s for s in good if s != 60]
        assert st.dropped == 3 + 1 and st.bad_checksum == 1 and st.banners == 1
        assert st.bad_framing == 2  # the noise: a fragment before its last "$", then the lone "$"
        assert st.last_banner == BANNER.decode().strip()
        assert np.allclose(np.diff([s.t_device for s in got]), [0.01 * (b.seq - a.seq) for a, b in zip(got, got[1:])])
        assert all(b.t_host >= a.t_host for a, b in zip(got, got[1:]))
        assert st.clock_offset_min is not None
        assert all(s.t_host - s.t_device >= st.clock_offset_min - 1e-12 for s in got)
        # the drift-compensated line lies below every sample of its window (here all of them)
        assert st.clock_offset is not None and st.clock_drift_ppm is not None
        assert all(s.t_host >= imu.device_to_host(s.t_device) - 1e-9 for s in got)
    finally:
        imu.close()
        os.close(master)
        os.close(slave)


# ---- over loopback TCP ----------------------------------------------------------------------------------------
def test_socket_url_against_a_real_server_and_the_clock_offset():
    srv = LineServer()
    boot = time.monotonic() - 1.0  # the device's micros() started 1 s ago: host - device = boot

    def run():
        conn, _ = srv.sock.accept()
        time.sleep(0.2)
        with conn:
            for k in range(30):
                conn.sendall(line(k, int((time.monotonic() - boot) * 1e6)))  # stamped, then sent
                time.sleep(0.005)
        srv.sock.close()

    th = threading.Thread(target=run, daemon=True)
    th.start()
    imu = SerialImu(srv.url, reopen=False)
    try:
        got = collect(imu, 30)
        assert [s.seq for s in got] == list(range(30))
        st = imu.stats()
        off = st.clock_offset_min
        # host minus device, including the transport latency floor, which is never negative
        assert off is not None and boot - 1e-5 <= off < boot + 0.5
        assert off == pytest.approx(min(s.t_host - s.t_device for s in got), abs=1e-9)
        # the drift-compensated estimate: never later than an actual arrival, and (the same clocks, no drift) not
        # below the true floor by more than an excess latency X_j of the first half of the window, scaled by
        # (t_end - t_mid) / (t_mid - t_j) (the estimate minus the floor is linear, >= 0 at t_mid, <= X_j at t_j)
        t_mid = 0.5 * (got[0].t_device + got[-1].t_device)
        eps = min((s.t_host - s.t_device - boot) * (got[-1].t_device - t_mid) / (t_mid - s.t_device)
                  for s in got if s.t_device < t_mid)
        assert boot - eps - 1e-5 <= st.clock_offset < boot + 0.5
        assert abs(st.clock_drift_ppm) <= 1e4
        assert imu.device_to_host(got[-1].t_device) <= got[-1].t_host + 1e-9
    finally:
        imu.close()
        th.join(5)


def test_port_disappears_and_is_reopened():
    srv = LineServer()
    port = srv.port
    first = [line(s, 10_000 * s) for s in range(20)]
    th = srv.play([*first, 0.05])  # then the device "unplugs": connection and listener closed
    imu = SerialImu(srv.url, backoff_initial=0.02, backoff_max=0.1, max_reopen_attempts=100)
    try:
        got = collect(imu, 20)
        th.join(5)
        assert wait_for(lambda: imu.stats().link_losses == 1)
        assert wait_for(lambda: imu.stats().open_failures >= 2)  # (pyserial's socket close sleeps 0.3 s first)
        srv2 = LineServer(port)
        th2 = srv2.play([line(s, 10_000 * s) for s in range(40, 60)])
        got += collect(imu, 20)
        th2.join(5)
        st = imu.stats()
        assert [s.seq for s in got] == list(range(20)) + list(range(40, 60))
        assert st.reopens == 1 and st.opens == 2 and st.open_failures >= 1
        assert st.dropped == 0  # a gap across an outage is not counted as dropped samples
    finally:
        imu.close()


def test_gives_up_after_the_retry_budget():
    srv = LineServer()
    th = srv.play([line(0, 0)])
    imu = SerialImu(srv.url, backoff_initial=0.01, backoff_max=0.02, max_reopen_attempts=3)
    try:
        assert imu.read(2.0) is not None
        th.join(5)
        with pytest.raises(ImuLinkLost):
            for _ in range(100):
                imu.read(0.1)
        st = imu.stats()
        assert st.gave_up and st.open_failures == 3 and not st.connected
    finally:
        imu.close()


def test_failures_are_typed_imu_errors():
    """ImuLinkLost and ImuClosed are twin.robot.interfaces.ImuError subclasses (the IMU's own hierarchy, not
    RobotErrors); bridge.serial_imu.ImuLinkLost is the same class. After close() read() raises ImuClosed, also
    to a read already waiting, and samples() ends."""
    assert ImuLinkLost is interfaces.ImuLinkLost
    assert issubclass(ImuLinkLost, interfaces.ImuError) and issubclass(interfaces.ImuClosed, interfaces.ImuError)
    assert not issubclass(interfaces.ImuError, interfaces.RobotError)
    imu = SerialImu("loop://")
    got = []
    waiter = threading.Thread(target=lambda: got.append(_raised(imu.read, 5.0)))
    waiter.start()
    time.sleep(0.1)
    imu.close()
    waiter.join(5.0)
    assert got and isinstance(got[0], interfaces.ImuClosed)
    with pytest.raises(interfaces.ImuClosed, match="closed"):
        imu.read(0.0)
    assert list(imu.samples()) == []


def _raised(fn, *args):
    try:
        fn(*args)
    except BaseException as exc:  # noqa: BLE001 - returned for the test to judge
        return exc
    return None


def test_open_failure_raises_and_bad_settings_are_refused():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    with pytest.raises(ImuLinkLost, match="cannot open"):
        SerialImu(f"socket://127.0.0.1:{port}")
    with pytest.raises(ValueError, match="url"):
        SerialImuConfig(url="")
    with pytest.raises(ValueError, match="port_timeout"):
        SerialImuConfig(url="loop://", port_timeout=0)
    with pytest.raises(ValueError, match="max_reopen_attempts"):
        SerialImuConfig(url="loop://", max_reopen_attempts=0)


def test_waits_for_the_banner_and_discards_what_came_before():
    srv = LineServer()
    stale = [line(s, 900_000 + 10_000 * s) for s in range(500, 505)]
    fresh = [line(s, 10_000 * s) for s in range(10)]
    th = srv.play([*stale, 0.1, BANNER, *fresh, 0.2])
    imu = SerialImu(srv.url, wait_banner=True, banner_timeout=3.0, reopen=False)
    try:
        got = collect(imu, 10)
        th.join(5)
        st = imu.stats()
        assert [s.seq for s in got] == list(range(10))
        assert st.pre_banner_discarded == 5 and st.banners == 1 and st.banner_timeouts == 0 and st.dropped == 0
        assert got[0].t_device == 0.0  # the clock restarted with the device
    finally:
        imu.close()


def test_banner_timeout_then_samples_are_accepted():
    srv = LineServer()
    th = srv.play([*(line(s, 10_000 * s) for s in range(5)), 0.6, *(line(s, 10_000 * s) for s in range(5, 10)), 0.2])
    imu = SerialImu(srv.url, wait_banner=True, banner_timeout=0.5, reopen=False)
    try:
        got = collect(imu, 5)
        th.join(5)
        st = imu.stats()
        assert [s.seq for s in got] == list(range(5, 10))
        assert st.pre_banner_discarded == 5 and st.banner_timeouts == 1
    finally:
        imu.close()


def test_a_slow_caller_loses_the_oldest_samples_counted():
    srv = LineServer()
    th = srv.play([b"".join(line(s, 10_000 * s) for s in range(40)), 0.3])
    imu = SerialImu(srv.url, queue_size=8, reopen=False)
    try:
        assert wait_for(lambda: imu.stats().samples == 40)
        got = imu.drain()
        assert [s.seq for s in got] == list(range(32, 40))
        assert imu.stats().queue_overflows == 32 and imu.stats().dropped == 0
        th.join(5)
    finally:
        imu.close()


def test_loop_url_uses_the_blocking_read_path():
    imu = SerialImu("loop://", reopen=False)
    try:
        assert imu.config.port_timeout > 0
        # loop:// is its own peer: what is written to the port comes back (the only way to feed it)
        imu._port.write(b"junk\r\n" + line(1, 100) + line(3, 20_100))
        got = collect(imu, 2)
        assert [s.seq for s in got] == [1, 3] and got[1].t_device == pytest.approx(0.0201)
        st = imu.stats()
        assert st.dropped == 1 and st.bad_framing == 1
    finally:
        imu.close()
