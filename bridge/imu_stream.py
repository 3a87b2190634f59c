"""Stream a simulated IMU in the line protocol, in real time, to a pty or a loopback TCP client.

The motion source is any callable `motion(t) -> (R_world_body, omega_world, accel_world_at_sensor)` (SI units,
world frame, accel = kinematic acceleration of the sensor point). The exact 3D model with the apex held is
twin.model.motion.ModelMotion (what `rockwalk imu-emulate` streams by default). `RockingMotion` is a small analytic one:
the rim rolls without slipping along a straight line with constant heading psi and tilt theta while the spin
(rocking) angle follows phi(t) = phi0 cos(2 pi t / T), in the convention R = Rz(psi) Rz(pi/2) Ry(theta) Rz(phi)
(docs/sources.md s3), all derivatives analytic. (The real gait also precesses, psi(t), because the apex is held; this one
does not.) `RestThenRelease` holds either still at phi = 0 for a while, then pushes it into rocking (the two
recordings of a mount calibration).

`ImuStreamer` feeds a twin.sim.imu.SimImu at `feed_rate` and writes each sample, formatted by
bridge.imu_protocol.format_line, at wall time start + t_host (paced by time.monotonic, never drifting: deadlines
are absolute). Its device clock (t_us) can be given a rate error, to exercise the host's drift compensation. Sinks write whole lines:
- `PtySink`: a pseudo-terminal pair; clients open the slave path like a serial port. The master is
  non-blocking; when nobody reads and the pty buffer fills, the stale input is flushed (counted) so a client
  that opens later starts with recent lines.
- `TcpSink`: a server on host:port (127.0.0.1 by default; port 0 picks a free one), one client at a time; a
  client that disconnects or stalls is dropped and the next one accepted; lines with no client are counted
  as unsent (the sequence numbers show the gap to the next client). Like the Mega, which resets when its port
  opens, a new client gets nothing for `boot_delay` (0.25 s), then the banner, then the lines.
"""
from __future__ import annotations

import errno
import math
import os
import select
import socket
import termios
import threading
import time
import tty
from dataclasses import dataclass
from typing import Callable

import numpy as np

from bridge.imu_protocol import T_US_MODULUS, format_line
from twin.model.kinematics import rot_y, rot_z
from twin.sim.imu import SimImu, SimImuConfig

Motion = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]

BANNER = b"# RWIMU emulator (twin.sim.imu) 100 Hz 115200 baud, fields seq,t_us,qw,qx,qy,qz,gx,gy,gz,ax,ay,az,cal\r\n"


# ---- an analytic rocking motion ----------------------------------------------------------------------------
@dataclass(frozen=True)
class RockingMotion:
    """The rim rolling back and forth along a line: phi(t) = phi0 cos(2 pi t / period), theta and psi constant.

    Body frame as twin.model.geometry: origin at the disk centre D, base in x-y, B = (R, 0, 0). D starts at
    (0, 0, R sin theta) and moves along u = Rz(psi) x by R (phi(t) - phi0) (no slip at the contact G).
    """

    rock_amplitude: float = math.radians(14.0)  # phi0, rad (Table I row 1: arc BX 14 deg)
    tilt: float = math.acos(1.26 / 1.35)  # theta, rad (row 1: cos theta = hee / AB -> 21.0 deg)
    period: float = 3.1  # s: row 1 took 62 s for 40 steps, one half-swing each
    heading: float = 0.0  # psi, rad
    rim_radius: float = 0.35  # m
    sensor_position: tuple[float, float, float] = (0.0, 0.0, 0.0)  # body frame, m

    def __post_init__(self):
        for name in ("rock_amplitude", "tilt", "period", "rim_radius"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"{name} must be a finite number, got {v!r}")
        if not 0 <= self.rock_amplitude < math.pi / 2:
            raise ValueError(f"rock_amplitude must be in [0, pi/2) rad, got {self.rock_amplitude!r}")
        if not 0 < self.tilt <= math.pi / 2:
            raise ValueError(f"tilt must be in (0, pi/2] rad, got {self.tilt!r}")
        if self.period <= 0 or self.rim_radius <= 0:
            raise ValueError("period and rim_radius must be positive")
        if len(self.sensor_position) != 3:
            raise ValueError("sensor_position needs 3 numbers")

    @property
    def q_frame(self) -> np.ndarray:
        """Q = Rz(psi) Rz(pi/2) Ry(theta)."""
        return rot_z(self.heading) @ rot_z(math.pi / 2) @ rot_y(self.tilt)

    def angles(self, t: float) -> tuple[float, float, float]:
        """phi, phi_dot, phi_ddot at time t."""
        w = 2 * math.pi / self.period
        c, s = math.cos(w * t), math.sin(w * t)
        p0 = self.rock_amplitude
        return p0 * c, -p0 * w * s, -p0 * w * w * c

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """R_world_body and the disk centre D at time t."""
        phi, _, _ = self.angles(t)
        u = np.array([math.cos(self.heading), math.sin(self.heading), 0.0])
        d = np.array([0.0, 0.0, self.rim_radius * math.sin(self.tilt)]) + self.rim_radius * (phi - self.rock_amplitude) * u
        return self.q_frame @ rot_z(phi), d

    def sensor_position_world(self, t: float) -> np.ndarray:
        r, d = self.pose(t)
        return d + r @ np.asarray(self.sensor_position, dtype=float)

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        phi, phid, phidd = self.angles(t)
        q = self.q_frame
        n = q[:, 2]  # base normal, world frame (constant)
        u = np.array([math.cos(self.heading), math.sin(self.heading), 0.0])
        r_wb = q @ rot_z(phi)
        omega = phid * n
        alpha = phidd * n
        a_d = self.rim_radius * phidd * u
        r = r_wb @ np.asarray(self.sensor_position, dtype=float)
        acc = a_d + np.cross(alpha, r) + np.cross(omega, np.cross(omega, r))
        return r_wb, omega, acc


# ---- rest, then released (for mount calibration) ------------------------------------------------------------
def first_zero_time(motion, *, step: float = 1e-3, t_max: float = 30.0) -> float:
    """The first time the rocking angle of `motion` crosses zero (advancing it: ModelMotion only goes forwards).

    Works with twin.model.motion.ModelMotion (stepped by `step` until phi changes sign; it is left at the returned time)
    and RockingMotion (exactly period / 4)."""
    if isinstance(motion, RockingMotion):
        return motion.period / 4.0
    if not hasattr(motion, "state"):
        raise ValueError("first_zero_time needs a motion with state() (twin.model.motion.ModelMotion) or a RockingMotion")
    motion(0.0)
    t_prev, phi_prev = 0.0, motion.state()[1]
    if phi_prev == 0.0:
        return 0.0
    t = 0.0
    while t < t_max:
        t = t_prev + step
        motion(t)
        phi = motion.state()[1]
        if phi == 0.0 or (phi > 0) != (phi_prev > 0):
            return t  # phi(t) is within |phi_dot| x step of 0 (the motion cannot go back to refine)
        t_prev, phi_prev = t, phi
    raise ValueError(f"the motion does not cross phi = 0 within {t_max} s")


class RestThenRelease:
    """The object held still for `rest` seconds, then set rocking, for mount calibration.

    `motion` (a ModelMotion or RockingMotion released at rest at +phi0) is fast-forwarded to its first zero
    crossing t0, where phi = 0 and the rotation is the rest pose. For t < rest the body is still in that
    pose (omega = 0, no acceleration); from t = rest on it moves as motion(t0 + t - rest): an impulsive push at
    the equilibrium, after which it rocks freely with amplitude phi0. The orientation is continuous; the angular
    velocity jumps (a push). (With t0 found on a 1 ms grid, the rest pose is within phi_dot x 1 ms of phi = 0.)"""

    def __init__(self, motion, rest: float):
        if not (isinstance(rest, (int, float)) and math.isfinite(rest) and rest >= 0):
            raise ValueError(f"rest must be a non-negative number of seconds, got {rest!r}")
        self.motion = motion
        self.rest = float(rest)
        self.t0 = first_zero_time(motion)
        r, _, _ = motion(self.t0)
        self._rest_pose = np.array(r, dtype=float)

    def __call__(self, t: float):
        if t < self.rest:
            return self._rest_pose, np.zeros(3), np.zeros(3)
        return self.motion(self.t0 + (t - self.rest))


# ---- sinks -------------------------------------------------------------------------------------------------
class PtySink:
    """A pty pair; `where` is the slave path to open as a serial port."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # no echo, no CR/LF translation, before any client opens it
        os.set_blocking(self.master, False)
        self.where = os.ttyname(self.slave)
        self.flushes = 0
        self.truncated = 0

    def wait(self, timeout: float) -> None:
        self._discard_input()
        if timeout > 0:
            time.sleep(timeout)

    def _discard_input(self) -> None:
        try:
            while os.read(self.master, 4096):
                pass
        except (BlockingIOError, OSError):
            pass

    def write_line(self, line: bytes) -> bool:
        for attempt in range(2):
            try:
                n = os.write(self.master, line)
            except BlockingIOError:
                n = 0
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.EAGAIN):
                    n = 0
                else:
                    raise
            if n == len(line):
                return True
            if n == 0 and attempt == 0:
                termios.tcflush(self.slave, termios.TCIFLUSH)  # nobody reads: drop the stale backlog
                self.flushes += 1
                continue
            if n > 0:
                return self._finish(line[n:])
        return False

    def _finish(self, rest: bytes) -> bool:
        deadline = time.monotonic() + 0.1
        while rest and time.monotonic() < deadline:
            _, w, _ = select.select([], [self.master], [], max(0.0, deadline - time.monotonic()))
            if w:
                try:
                    rest = rest[os.write(self.master, rest):]
                except BlockingIOError:
                    pass
        if rest:
            self.truncated += 1
            return False
        return True

    def on_start(self) -> None:
        self.write_line(BANNER)

    def close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


class TcpSink:
    """One-client-at-a-time TCP server; `where` is the pyserial URL socket://host:port."""

    def __init__(self, port: int = 0, host: str = "127.0.0.1", send_timeout: float = 0.5, boot_delay: float = 0.25):
        if not (isinstance(port, int) and 0 <= port <= 65535):
            raise ValueError(f"port must be an integer 0..65535, got {port!r}")
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.server.bind((host, port))
        except OSError as exc:
            self.server.close()
            raise ValueError(f"host/port: cannot listen on {host}:{port}: {exc}") from exc
        self.server.listen(2)
        self.server.setblocking(False)
        self.host, self.port = self.server.getsockname()[:2]
        self.where = f"socket://{self.host}:{self.port}"
        self.send_timeout = send_timeout
        self.boot_delay = boot_delay
        self._ready_at = 0.0  # the "device" speaks this long after a client connects
        self._banner_due = False
        self.client: socket.socket | None = None
        self.clients = 0
        self.disconnects = 0

    def _accept(self) -> None:
        try:
            conn, _ = self.server.accept()
        except (BlockingIOError, InterruptedError):
            return
        conn.setblocking(True)
        conn.settimeout(self.send_timeout)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.client = conn
        self.clients += 1
        # like the Mega, which resets when the port opens: silent for boot_delay, then the banner. (pyserial
        # also discards whatever is in the input buffer when it opens a port, so an instant banner may be lost.)
        self._ready_at = time.monotonic() + self.boot_delay
        self._banner_due = True

    def wait(self, timeout: float) -> None:
        if self.client is None:
            r, _, _ = select.select([self.server], [], [], max(0.0, timeout))
            if r:
                self._accept()
        else:
            # notice a client that hung up even while we are not writing
            r, _, _ = select.select([self.client], [], [], max(0.0, timeout))
            if r:
                try:
                    data = self.client.recv(4096, socket.MSG_DONTWAIT)
                except (BlockingIOError, InterruptedError):
                    return
                except OSError:
                    data = b""
                if not data:
                    self._drop()

    def _drop(self) -> None:
        if self.client is not None:
            try:
                self.client.close()
            except OSError:
                pass
            self.client = None
            self.disconnects += 1

    def write_line(self, line: bytes) -> bool:
        if self.client is None:
            self.wait(0.0)
            if self.client is None:
                return False
        if time.monotonic() < self._ready_at:
            return False
        try:
            if self._banner_due:
                self._banner_due = False
                self.client.sendall(BANNER)
            self.client.sendall(line)
            return True
        except OSError:  # broken pipe, reset, send timeout (a stalled client)
            self._drop()
            return False

    def on_start(self) -> None:
        pass

    def close(self) -> None:
        self._drop()
        self.server.close()


# ---- the streamer ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StreamStats:
    lines_written: int
    lines_unsent: int
    samples: int
    sim_time: float
    wall_time: float
    late_max: float = 0.0  # s, worst lateness of a write against its deadline (the emulator falling behind)
    late_over_5ms: int = 0  # lines written more than 5 ms after their deadline


class ImuStreamer:
    """Real-time streamer of SimImu samples. `run()` returns when `duration` (sim s) is reached or on stop()."""

    def __init__(self, motion: Motion, sink, sim_config: SimImuConfig | None = None, *, feed_rate: float = 1000.0,
                 t_us_start: int = 0, device_rate_error: float = 0.0):
        """`device_rate_error`: the device clock (micros()) runs (1 + device_rate_error) times as fast as real
        time, e.g. 5e-3 for a ceramic resonator 0.5 % fast; samples are still sent on real-time deadlines."""
        if not (math.isfinite(feed_rate) and feed_rate > 0):
            raise ValueError(f"feed_rate must be positive, got {feed_rate!r}")
        if not (isinstance(device_rate_error, (int, float)) and math.isfinite(device_rate_error)
                and abs(device_rate_error) < 0.1):
            raise ValueError(f"device_rate_error must be a relative rate within +-0.1, got {device_rate_error!r}")
        self.device_rate_error = float(device_rate_error)
        self.motion = motion
        self.sink = sink
        self.imu = SimImu(sim_config or SimImuConfig())
        if feed_rate < self.imu.config.rate:
            raise ValueError("feed_rate must be at least the IMU rate")
        self.dt = 1.0 / feed_rate
        self.t_us_start = int(t_us_start) % T_US_MODULUS
        self._stop = threading.Event()
        self.written = 0
        self.unsent = 0
        self.samples = 0
        self.late_max = 0.0
        self.late_over_5ms = 0
        self._t = 0.0
        self._wall = 0.0
        self.started_at: float | None = None  # time.monotonic() at run(): sample k is written at started_at + t_host

    def stop(self) -> None:
        self._stop.set()

    def _t_us(self, t_device: float) -> int:
        return (self.t_us_start + int(round(t_device * (1.0 + self.device_rate_error) * 1e6))) % T_US_MODULUS

    def stats(self) -> StreamStats:
        return StreamStats(self.written, self.unsent, self.samples, self._t, self._wall, self.late_max,
                           self.late_over_5ms)

    def run(self, duration: float | None = None) -> StreamStats:
        if duration is not None and not (math.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
        start = self.started_at = time.monotonic()
        self.sink.on_start()
        k = -1
        try:
            while not self._stop.is_set():
                k += 1
                t = k * self.dt
                if duration is not None and t > duration + 1e-12:
                    break
                self._t = t
                for s in self.imu.update(t, *self.motion(t)):
                    deadline = start + s.t_host
                    while not self._stop.is_set():
                        left = deadline - time.monotonic()
                        if left <= 0:
                            break
                        self.sink.wait(min(left, 0.05))
                    if self._stop.is_set():
                        break
                    self.samples += 1
                    late = time.monotonic() - deadline
                    if late > self.late_max:
                        self.late_max = late
                    if late > 0.005:
                        self.late_over_5ms += 1
                    if self.sink.write_line(format_line(s, t_us=self._t_us(s.t_device))):
                        self.written += 1
                    else:
                        self.unsent += 1
        finally:
            self._wall = time.monotonic() - start
        return self.stats()


__all__ = ["BANNER", "ImuStreamer", "Motion", "PtySink", "RestThenRelease", "RockingMotion", "StreamStats", "TcpSink",
           "first_zero_time"]
