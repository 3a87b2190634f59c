"""`SerialImu`: the IMU line protocol read from any pyserial URL (device path, socket://host:port, loop://).

A background thread reads whatever bytes arrive (the port always has a timeout), stamps each chunk with
time.monotonic() on arrival, frames lines (bridge.imu_protocol.Framer: checksum, field count and range checks),
tracks sequence gaps and the device-to-host clock offset, and queues good samples for `read()` / `samples()`.
A corrupt line is counted and skipped; it never raises to the caller. A port that fails (unplugged USB, closed
TCP server, EIO on a pty) is closed and reopened with bounded exponential backoff; after `max_reopen_attempts`
consecutive failures the reader gives up and `read()` raises `ImuLinkLost`; after close() it raises `ImuClosed`
(both twin.robot.interfaces.ImuError, the IMU's own error hierarchy; ImuLinkLost is also importable from here).

With `wait_banner=True` every (re)open waits up to `banner_timeout` for the boot banner (a line starting
'# RWIMU') before accepting samples (the Mega resets when the port opens and prints its banner after the
bootloader); samples before the banner are discarded (counted). A banner, awaited or not, also restarts the
sequence tracker, the micros() unwrapper and the clock-offset estimate (the device restarted).

Timing: `ImuSample.t_host` is the monotonic arrival time of the chunk holding the end of the line; `t_device`
is the unwrapped device clock. Two clock estimates run side by side:
- `device_to_host(t_device)` and `stats().clock_offset` / `stats().clock_drift_ppm` come from the
  drift-compensated lower-envelope line (bridge.imu_protocol.DriftClockEstimator, over `drift_window` seconds):
  the host time at which a line stamped t_device arrives over the fastest path, corrected for the device clock's
  rate error (a ceramic resonator can be 0.5 % off);
- `stats().clock_offset_min` is the plain minimum of t_host - t_device over the last `offset_window` seconds
  (ClockOffsetEstimator), kept for comparison: it is biased by up to drift x window.
"""
from __future__ import annotations

import math
import select
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Iterator

import serial

from bridge.imu_protocol import (BANNER_PREFIX, BAUD, MAX_LINE, ClockOffsetEstimator, DriftClockEstimator, Framer,
                                 SequenceTracker)
from twin.robot.interfaces import ImuClosed, ImuError, ImuLinkLost, ImuSample  # noqa: F401 (ImuError re-exported)


@dataclass(frozen=True)
class SerialImuConfig:
    """Settings of a SerialImu. Seconds and counts."""

    url: str
    baudrate: int = BAUD
    port_timeout: float = 0.05  # pyserial read timeout: how long the reader thread blocks at most per read
    read_timeout: float = 1.0  # default wait of read(timeout=None)
    wait_banner: bool = False
    banner_timeout: float = 3.0
    reopen: bool = True
    max_reopen_attempts: int = 20  # consecutive failed opens before giving up
    backoff_initial: float = 0.05
    backoff_max: float = 1.0
    offset_window: float = 5.0  # s of device time for the clock-offset minimum (clock_offset_min)
    drift_window: float = 10.0  # s of device time for the drift-compensated lower envelope (clock_offset)
    max_drift: float = 0.01  # cap on the fitted relative rate error (1 % = 10 000 ppm)
    queue_size: int = 1024  # samples buffered for read(); the oldest are dropped beyond this (counted)
    max_line: int = MAX_LINE

    def __post_init__(self):
        if not isinstance(self.url, str) or not self.url:
            raise ValueError(f"url must be a non-empty string (device path or pyserial URL), got {self.url!r}")
        if not (isinstance(self.baudrate, int) and self.baudrate > 0):
            raise ValueError(f"baudrate must be a positive integer, got {self.baudrate!r}")
        for name in ("port_timeout", "read_timeout", "banner_timeout", "backoff_initial", "backoff_max",
                     "offset_window", "drift_window"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number of seconds, got {v!r}")
        if not (isinstance(self.max_drift, (int, float)) and math.isfinite(self.max_drift) and 0 <= self.max_drift < 1):
            raise ValueError(f"max_drift must be a relative rate in [0, 1), got {self.max_drift!r}")
        for name in ("max_reopen_attempts", "queue_size", "max_line"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v > 0):
                raise ValueError(f"{name} must be a positive integer, got {v!r}")


@dataclass(frozen=True)
class SerialImuStats:
    """A snapshot of the reader's counters."""

    samples: int  # good samples framed
    delivered: int  # samples handed to the caller
    bad_framing: int
    bad_checksum: int
    bad_field_count: int
    bad_format: int
    bad_range: int
    overflows: int  # runs of bytes without newline beyond the line bound
    comments: int
    dropped: int  # samples missing according to the sequence numbers
    duplicates: int
    device_restarts: int  # micros() or seq went backwards without a banner
    queue_overflows: int  # samples discarded because the caller did not keep up
    pre_banner_discarded: int  # samples discarded while waiting for the banner
    opens: int  # successful opens, the first included
    reopens: int  # successful reopens after a loss
    link_losses: int
    open_failures: int  # failed open attempts
    banner_timeouts: int
    banners: int  # boot banners seen (each restarts the sequence and clock tracking)
    bytes: int
    connected: bool
    gave_up: bool
    clock_offset: float | None  # s, host minus device at the newest sample, fastest path, drift-compensated
    clock_drift_ppm: float | None  # host clock rate relative to the device's, minus 1, in ppm
    clock_offset_min: float | None  # s, plain minimum of host minus device over offset_window (drift-biased)
    last_banner: str | None
    last_error: str | None

    @property
    def bad(self) -> int:
        return self.bad_framing + self.bad_checksum + self.bad_field_count + self.bad_format + self.bad_range


class SerialImu:
    """twin.robot.interfaces.Imu over pyserial. The first open happens in the constructor and raises on failure."""

    def __init__(self, url: str | SerialImuConfig, **kwargs):
        self.config = cfg = url if isinstance(url, SerialImuConfig) else SerialImuConfig(url=url, **kwargs)
        if isinstance(url, SerialImuConfig) and kwargs:
            raise ValueError("give either a SerialImuConfig or keyword settings, not both")
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._queue: deque[ImuSample] = deque()
        self._framer = Framer(max_line=cfg.max_line)
        self._seq = SequenceTracker()
        self._clock = ClockOffsetEstimator(cfg.offset_window)
        self._drift = DriftClockEstimator(cfg.drift_window, cfg.max_drift)
        self._n = dict(delivered=0, queue_overflows=0, pre_banner_discarded=0, opens=0, reopens=0, link_losses=0,
                       open_failures=0, banner_timeouts=0, banners=0)
        self._stop = threading.Event()
        self._gave_up = False
        self._last_error: str | None = None
        self._last_banner: str | None = None
        self._awaiting_banner_until: float | None = None
        self._port: serial.SerialBase | None = None
        try:
            self._port = self._open()
        except (serial.SerialException, OSError, ValueError) as exc:
            raise ImuLinkLost(f"cannot open IMU port {cfg.url!r}: {exc}") from exc
        self._n["opens"] += 1
        self._after_open()
        self._thread = threading.Thread(target=self._run, name=f"SerialImu({cfg.url})", daemon=True)
        self._thread.start()

    # ---- port handling
    def _open(self) -> serial.SerialBase:
        port = serial.serial_for_url(self.config.url, baudrate=self.config.baudrate,
                                     timeout=self.config.port_timeout, write_timeout=1.0)
        # Ports with a file descriptor (ttys, socket://) are waited on with select (bounded by port_timeout) and
        # then read without blocking, so that a chunk is stamped the moment it arrives and read whole (pyserial's
        # socket in_waiting only says 0 or 1). Others (loop://, ...) use the blocking read with its timeout.
        try:
            port.fileno()
        except (AttributeError, NotImplementedError, OSError, serial.SerialException):
            return port
        port.timeout = 0
        return port

    def _after_open(self) -> None:
        self._framer.reset()
        self._seq.reset()
        self._clock.reset()
        self._drift.reset()
        if self.config.wait_banner:
            self._awaiting_banner_until = time.monotonic() + self.config.banner_timeout

    def _close_port(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except Exception:  # noqa: BLE001 - a failed close of a dead port is not an error worth raising
                pass

    def _reopen(self) -> bool:
        cfg = self.config
        delay = cfg.backoff_initial
        for _ in range(cfg.max_reopen_attempts):
            if self._stop.wait(delay):
                return False
            try:
                port = self._open()
            except (serial.SerialException, OSError, ValueError) as exc:
                with self._lock:
                    self._n["open_failures"] += 1
                    self._last_error = f"reopen: {exc}"
                delay = min(delay * 2.0, cfg.backoff_max)
                continue
            with self._lock:
                self._port = port
                self._n["opens"] += 1
                self._n["reopens"] += 1
                self._after_open()
            return True
        return False

    # ---- reader thread
    def _run(self) -> None:
        while not self._stop.is_set():
            port = self._port
            if port is None:
                if not (self.config.reopen and self._reopen()):
                    with self._cond:
                        self._gave_up = not self._stop.is_set()
                        self._cond.notify_all()
                    return
                continue
            try:
                if port.timeout == 0:
                    ready, _, _ = select.select([port.fileno()], [], [], self.config.port_timeout)
                    data = port.read(65536) if ready else b""
                    if ready and not data:
                        # readable but nothing to read: pyserial raises for ttys; be explicit for the rest
                        raise serial.SerialException("port readable but returned no data (disconnected)")
                else:
                    data = port.read(max(1, port.in_waiting))
            except (serial.SerialException, OSError, TypeError, AttributeError, ValueError) as exc:
                # TypeError/AttributeError: pyserial internals after the fd was closed under it
                with self._lock:
                    self._n["link_losses"] += 1
                    self._last_error = f"read: {exc}"
                self._close_port()
                continue
            if data:
                self._ingest(data, time.monotonic())
            elif self._awaiting_banner_until is not None and time.monotonic() > self._awaiting_banner_until:
                with self._lock:
                    self._awaiting_banner_until = None
                    self._n["banner_timeouts"] += 1

    def _ingest(self, data: bytes, t_host: float) -> None:
        with self._cond:
            events = self._framer.feed_events(data, t_host)
            added = 0
            for ev in events:
                if isinstance(ev, bytes):
                    if not ev.startswith(BANNER_PREFIX):
                        continue  # a plain comment: counted by the framer
                    # the boot banner: the device (re)started
                    self._last_banner = ev.decode("ascii", "replace")
                    self._awaiting_banner_until = None
                    self._n["banners"] += 1
                    self._seq.reset()
                    self._clock.reset()
                    self._drift.reset()
                    self._framer.unwrapper.reset()
                    continue
                if self._awaiting_banner_until is not None:
                    if time.monotonic() <= self._awaiting_banner_until:
                        self._n["pre_banner_discarded"] += 1
                        continue
                    self._awaiting_banner_until = None
                    self._n["banner_timeouts"] += 1
                restarts = self._seq.restarts + self._framer.unwrapper.restarts
                self._seq.update(ev.seq)
                if self._seq.restarts + self._framer.unwrapper.restarts != restarts:
                    self._clock.reset()
                    self._drift.reset()
                self._clock.update(ev.t_device, ev.t_host)
                self._drift.update(ev.t_device, ev.t_host)
                if len(self._queue) >= self.config.queue_size:
                    self._queue.popleft()
                    self._n["queue_overflows"] += 1
                self._queue.append(ev)
                added += 1
            if added:
                self._cond.notify_all()

    # ---- twin.robot.interfaces.Imu
    def read(self, timeout: float | None = None) -> ImuSample | None:
        """The oldest queued sample, waiting up to `timeout` s (None: config.read_timeout); None on timeout.

        Raises ImuLinkLost once the port is gone for good (retries exhausted, or reopen disabled), ImuClosed
        after close() (also to a read waiting when close() is called)."""
        wait = self.config.read_timeout if timeout is None else timeout
        if not (isinstance(wait, (int, float)) and math.isfinite(wait) and wait >= 0):
            raise ValueError(f"timeout must be a non-negative number of seconds, got {timeout!r}")
        deadline = time.monotonic() + wait
        with self._cond:
            if self._stop.is_set():
                raise ImuClosed(f"IMU {self.config.url!r} is closed")
            while not self._queue:
                if self._gave_up:
                    raise ImuLinkLost(f"IMU link {self.config.url!r} lost: {self._last_error}")
                if self._stop.is_set():
                    raise ImuClosed(f"IMU {self.config.url!r} is closed")
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)
            self._n["delivered"] += 1
            return self._queue.popleft()

    def samples(self) -> Iterator[ImuSample]:
        """Yields samples until close() (each wait bounded by config.read_timeout)."""
        while not self._stop.is_set():
            try:
                s = self.read()
            except ImuClosed:
                return
            if s is not None:
                yield s

    def drain(self) -> list[ImuSample]:
        """All samples queued now, without waiting."""
        with self._cond:
            out = list(self._queue)
            self._queue.clear()
            self._n["delivered"] += len(out)
            return out

    def stats(self) -> SerialImuStats:
        with self._lock:
            f = self._framer.stats
            return SerialImuStats(
                samples=f.samples, delivered=self._n["delivered"], bad_framing=f.bad_framing,
                bad_checksum=f.bad_checksum, bad_field_count=f.bad_field_count, bad_format=f.bad_format,
                bad_range=f.bad_range, overflows=f.overflows, comments=f.comments, dropped=self._seq.dropped,
                duplicates=self._seq.duplicates,
                device_restarts=self._seq.restarts + self._framer.unwrapper.restarts,
                queue_overflows=self._n["queue_overflows"], pre_banner_discarded=self._n["pre_banner_discarded"],
                opens=self._n["opens"], reopens=self._n["reopens"], link_losses=self._n["link_losses"],
                open_failures=self._n["open_failures"], banner_timeouts=self._n["banner_timeouts"], banners=self._n["banners"],
                bytes=f.bytes,
                connected=self._port is not None, gave_up=self._gave_up, clock_offset=self._drift.offset,
                clock_drift_ppm=self._drift.drift_ppm, clock_offset_min=self._clock.offset,
                last_banner=self._last_banner, last_error=self._last_error,
            )

    def device_to_host(self, t_device: float) -> float:
        """Host (time.monotonic) time at which a line stamped `t_device` arrives over the fastest path, from the
        drift-compensated clock estimate. Raises ValueError before the first sample (and after a restart)."""
        with self._lock:
            return self._drift.device_to_host(t_device)

    def close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        t = getattr(self, "_thread", None)
        if t is not None and t is not threading.current_thread():
            t.join(timeout=2.0 + self.config.port_timeout)
        self._close_port()

    def __enter__(self) -> "SerialImu":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


__all__ = ["ImuClosed", "ImuError", "ImuLinkLost", "SerialImu", "SerialImuConfig", "SerialImuStats"]
