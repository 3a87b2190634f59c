"""The IMU line protocol between the Arduino (Mega 2560 + 9 Axes Motion Shield, BNO055) and the host.

One ASCII line per sample, CR LF terminated, 115200 baud, 100 Hz::

    $RWIMU,seq,t_us,qw,qx,qy,qz,gx,gy,gz,ax,ay,az,cal*HH

    seq     sample counter, 16-bit, 0..65535, wraps to 0 (gaps = dropped samples)
    t_us    the device's micros() at the read, 32-bit, wraps every 2^32 us (~71.6 min): the host unwraps it
    q*      quaternion sensor-to-world as the BNO055 reports it in IMUPLUS mode (heading relative), 5 decimals
    g*      angular rate, rad/s, sensor frame, 3 decimals
    a*      acceleration, m/s^2, sensor frame (the BNO055 ACC_DATA registers: +g up at rest), 2 decimals
    cal     the BNO055 CALIB_STAT byte, 0..255 (sys<<6 | gyro<<4 | accel<<2 | mag)
    HH      two upper-case hex digits: XOR of every byte strictly between '$' and '*' (NMEA style)

Lines starting with '#' are banners and comments; they never contain '$' (a '#' line with a '$' is taken as a
fragment followed by a sample, so a sample glued to a comment is not lost). The decimals are chosen so that every field is lossless with
respect to the BNO055's raw registers (quaternion 2^-14, gyro 1/16 deg/s = 1.09e-3 rad/s, accel 0.01 m/s^2) and
a worst-case line still fits the 115200-baud link at 100 Hz (see docs/imu.md for the byte budget).

Numbers are written by *integer* fixed-point formatting with rounding half away from zero (`fixed`), which is
exactly what the firmware does with its integers; Python's own `%.5f` rounds ties to even and would differ
(e.g. 0.015625 = 256 / 2^14).

This module is pure Python (no serial, no numpy): format/parse and a streaming `Framer`; the micros()
unwrapper, the sequence-gap tracker and the device-to-host clock estimators are in bridge.imu_clock (and
re-exported here).
"""
from __future__ import annotations

import math
import re
from collections import deque
from dataclasses import dataclass

from bridge.imu_clock import (  # noqa: F401 (re-exported: the stream's clock models)
    ClockOffsetEstimator,
    DriftClockEstimator,
    MicrosUnwrapper,
    SequenceTracker,
)
from twin.robot.interfaces import ImuSample

HEADER = b"RWIMU"
BANNER_PREFIX = b"# RWIMU"  # the firmware's boot banner starts so; other '#' lines are plain comments
from bridge.imu_clock import SEQ_MODULUS, T_US_MODULUS  # noqa: E402,F401 (one definition)
BAUD = 115200
RATE_HZ = 100.0

QUAT_DECIMALS = 5
GYRO_DECIMALS = 3
ACCEL_DECIMALS = 2

STANDARD_GRAVITY = 9.80665
GYRO_MAX = math.radians(2000.0)  # BNO055 full scale, rad/s
ACCEL_MAX = 16.0 * STANDARD_GRAVITY  # BNO055 largest range, m/s^2
QUAT_NORM_TOL = 0.01  # |(|q| - 1)| accepted; quantisation alone gives < 2e-4
N_FIELDS = 14  # header + 13 values
MAX_LINE = 160  # bytes, terminator excluded; a legal line is at most ~110

# Resolution of the wire for the three kinds of numbers (the BNO055's raw LSBs)
QUAT_LSB = 2.0**-14
GYRO_LSB = math.radians(1.0 / 16.0)
ACCEL_LSB = 0.01


# ---- errors ------------------------------------------------------------------------------------------------
class ProtocolError(ValueError):
    """A line that is not a valid sample."""


class FramingError(ProtocolError):
    """No '$' start, no '*HH' end, non-ASCII bytes or an over-long line."""


class ChecksumError(ProtocolError):
    """The XOR checksum does not match."""


class FieldCountError(ProtocolError):
    """Not exactly 14 comma-separated fields (header + 13 values)."""


class FieldFormatError(ProtocolError):
    """Wrong header, or a field that is not a plain decimal number."""


class RangeError(ProtocolError):
    """A field outside its physical or protocol range."""


# ---- formatting --------------------------------------------------------------------------------------------
def fixed(value: float, decimals: int) -> str:
    """`value` with `decimals` decimals, rounded half away from zero, no '-0' (the firmware's algorithm)."""
    if not math.isfinite(value):
        raise ValueError(f"cannot format non-finite value {value!r}")
    scale = 10**decimals
    n = math.floor(abs(value) * scale + 0.5)
    if n == 0:
        sign = ""
    else:
        sign = "-" if value < 0 else ""
    whole, frac = divmod(n, scale)
    return f"{sign}{whole}.{frac:0{decimals}d}" if decimals else f"{sign}{whole}"


def checksum(body: bytes) -> int:
    """XOR of the bytes between '$' and '*'."""
    c = 0
    for b in body:
        c ^= b
    return c


def format_line(sample: ImuSample, t_us: int | None = None) -> bytes:
    """One protocol line (with CR LF) for `sample`.

    `t_us` is the device's wrapped micros() value; by default round(sample.t_device * 1e6) mod 2^32.
    Raises ValueError if the sample cannot be represented (out-of-range fields are refused, not clipped).
    """
    seq = int(sample.seq)
    if not 0 <= seq < SEQ_MODULUS:
        raise ValueError(f"seq must be in 0..{SEQ_MODULUS - 1}, got {seq}")
    if t_us is None:
        t_us = int(round(sample.t_device * 1e6)) % T_US_MODULUS
    if not 0 <= int(t_us) < T_US_MODULUS:
        raise ValueError(f"t_us must be in 0..{T_US_MODULUS - 1}, got {t_us}")
    cal = int(sample.calib)
    if not 0 <= cal <= 255:
        raise ValueError(f"calib must be in 0..255, got {cal}")
    if len(sample.quat) != 4 or len(sample.gyro) != 3 or len(sample.accel) != 3:
        raise ValueError("quat needs 4 numbers, gyro and accel 3 each")
    for g in sample.gyro:
        if not abs(g) <= GYRO_MAX + GYRO_LSB / 2:
            raise ValueError(f"gyro component {g!r} rad/s beyond the BNO055's 2000 deg/s")
    for a in sample.accel:
        if not abs(a) <= ACCEL_MAX + ACCEL_LSB / 2:
            raise ValueError(f"accel component {a!r} m/s^2 beyond 16 g")
    parts = [
        HEADER.decode(),
        str(seq),
        str(int(t_us)),
        *(fixed(q, QUAT_DECIMALS) for q in sample.quat),
        *(fixed(g, GYRO_DECIMALS) for g in sample.gyro),
        *(fixed(a, ACCEL_DECIMALS) for a in sample.accel),
        str(cal),
    ]
    body = ",".join(parts).encode("ascii")
    return b"$" + body + b"*" + f"{checksum(body):02X}".encode("ascii") + b"\r\n"


# ---- parsing -----------------------------------------------------------------------------------------------
_UINT = re.compile(rb"[0-9]{1,10}")
_DEC = re.compile(rb"-?[0-9]{1,6}(\.[0-9]{1,9})?")
_HEX2 = re.compile(rb"[0-9A-Fa-f]{2}")


@dataclass(frozen=True)
class ImuRecord:
    """The fields of one line as sent (t_us still wrapped)."""

    seq: int
    t_us: int
    quat: tuple[float, float, float, float]
    gyro: tuple[float, float, float]
    accel: tuple[float, float, float]
    calib: int

    def to_sample(self, t_device: float, t_host: float) -> ImuSample:
        return ImuSample(
            seq=self.seq, t_device=t_device, t_host=t_host, quat=self.quat, gyro=self.gyro, accel=self.accel,
            calib=self.calib,
        )


def _uint(field: bytes, name: str, modulus: int) -> int:
    if not _UINT.fullmatch(field):
        raise FieldFormatError(f"{name}: {field[:16]!r} is not an unsigned decimal integer")
    v = int(field)
    if v >= modulus:
        raise RangeError(f"{name} = {v} outside 0..{modulus - 1}")
    return v


def _dec(field: bytes, name: str) -> float:
    if not _DEC.fullmatch(field):
        raise FieldFormatError(f"{name}: {field[:16]!r} is not a plain decimal number")
    return float(field)


def decode_line(line: bytes, *, quat_norm_tol: float = QUAT_NORM_TOL) -> ImuRecord:
    """Check and decode one line (terminator optional). Raises a ProtocolError subclass."""
    line = bytes(line).rstrip(b"\r\n")
    if len(line) > MAX_LINE:
        raise FramingError(f"line of {len(line)} bytes is longer than {MAX_LINE}")
    if not line.startswith(b"$"):
        raise FramingError("line does not start with '$'")
    star = line.rfind(b"*")
    if star < 0 or len(line) - star != 3:
        raise FramingError("line does not end with '*HH'")
    body, hh = line[1:star], line[star + 1 :]
    if any(b > 126 or b < 32 for b in body):
        raise FramingError("non-printable or non-ASCII byte in the line")
    if not _HEX2.fullmatch(hh):
        raise FramingError(f"checksum {hh!r} is not two hex digits")
    want = int(hh, 16)
    got = checksum(body)
    if got != want:
        raise ChecksumError(f"checksum {got:02X} computed, {want:02X} sent")
    fields = body.split(b",")
    if len(fields) != N_FIELDS:
        raise FieldCountError(f"{len(fields)} fields, expected {N_FIELDS}")
    if fields[0] != HEADER:
        raise FieldFormatError(f"header {fields[0][:16]!r}, expected {HEADER!r}")
    seq = _uint(fields[1], "seq", SEQ_MODULUS)
    t_us = _uint(fields[2], "t_us", T_US_MODULUS)
    quat = tuple(_dec(f, n) for f, n in zip(fields[3:7], ("qw", "qx", "qy", "qz")))
    gyro = tuple(_dec(f, n) for f, n in zip(fields[7:10], ("gx", "gy", "gz")))
    accel = tuple(_dec(f, n) for f, n in zip(fields[10:13], ("ax", "ay", "az")))
    cal = _uint(fields[13], "cal", 256)
    norm = math.sqrt(sum(q * q for q in quat))
    if abs(norm - 1.0) > quat_norm_tol:
        raise RangeError(f"quaternion norm {norm:.5f} is not 1 (tolerance {quat_norm_tol})")
    for g, n in zip(gyro, ("gx", "gy", "gz")):
        if abs(g) > GYRO_MAX + GYRO_LSB:
            raise RangeError(f"{n} = {g} rad/s beyond the BNO055's 2000 deg/s")
    for a, n in zip(accel, ("ax", "ay", "az")):
        if abs(a) > ACCEL_MAX + ACCEL_LSB:
            raise RangeError(f"{n} = {a} m/s^2 beyond 16 g")
    return ImuRecord(seq=seq, t_us=t_us, quat=quat, gyro=gyro, accel=accel, calib=cal)  # type: ignore[arg-type]


def parse_line(line: bytes, t_host: float = 0.0, *, quat_norm_tol: float = QUAT_NORM_TOL) -> ImuSample:
    """One line -> ImuSample. t_device is the line's own t_us / 1e6 (wrapped; a `Framer` unwraps)."""
    rec = decode_line(line, quat_norm_tol=quat_norm_tol)
    return rec.to_sample(t_device=rec.t_us / 1e6, t_host=t_host)


# ---- streaming ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FramerStats:
    """Counters of a `Framer` (cumulative)."""

    bytes: int = 0
    lines: int = 0
    samples: int = 0
    comments: int = 0
    bad_framing: int = 0
    bad_checksum: int = 0
    bad_field_count: int = 0
    bad_format: int = 0
    bad_range: int = 0
    overflows: int = 0  # stretches of bytes without a newline longer than the buffer bound

    @property
    def bad(self) -> int:
        return self.bad_framing + self.bad_checksum + self.bad_field_count + self.bad_format + self.bad_range


_ERROR_COUNTER = {
    ChecksumError: "bad_checksum",
    FieldCountError: "bad_field_count",
    FieldFormatError: "bad_format",
    RangeError: "bad_range",
    FramingError: "bad_framing",
}


class Framer:
    """Turns arbitrary byte chunks into good samples; counts and skips everything else.

    `feed(chunk, t_host)` returns the samples completed by `chunk`, each stamped with `t_host` and with t_device
    unwrapped from micros(). A line with bytes before its last '$' (a truncated line run into the next) has the
    fragment counted as one bad line and the rest parsed. The buffer never holds more than `max_line` bytes
    without a newline: beyond that it keeps only from the last '$' (or nothing), counting an overflow.
    Comment lines ('#...') are counted and the last few kept in `comments` (bytes, terminator stripped).
    """

    def __init__(self, *, max_line: int = MAX_LINE, quat_norm_tol: float = QUAT_NORM_TOL, keep_comments: int = 8):
        if max_line < 16:
            raise ValueError(f"max_line must be at least 16 bytes, got {max_line}")
        self.max_line = max_line
        self.quat_norm_tol = quat_norm_tol
        self._buf = bytearray()
        self._c = dict(FramerStats().__dict__)
        self.unwrapper = MicrosUnwrapper()
        self.comments: deque[bytes] = deque(maxlen=keep_comments)
        self.last_error: ProtocolError | None = None
        self._events = False

    @property
    def stats(self) -> FramerStats:
        return FramerStats(**self._c)

    @property
    def buffered(self) -> int:
        return len(self._buf)

    def reset(self) -> None:
        """Drop any partial line and restart the device clock (after a reopen); counters are kept."""
        self._buf.clear()
        self.unwrapper.reset()

    def _bad(self, err: ProtocolError) -> None:
        self._c[_ERROR_COUNTER[type(err)]] += 1
        self.last_error = err

    def _line(self, line: bytes, t_host: float, out: list) -> None:
        if line.endswith(b"\r"):
            line = line[:-1]
        if not line.strip():
            return
        self._c["lines"] += 1
        if line.startswith(b"#") and b"$" not in line:
            self._c["comments"] += 1
            self.comments.append(bytes(line))
            if self._events:
                out.append(bytes(line))
            return
        start = line.rfind(b"$")
        if start < 0:
            self._bad(FramingError("no '$' in the line"))
            return
        if start > 0:
            self._bad(FramingError("bytes before '$' (truncated or garbled line)"))
            self._c["lines"] += 1  # the fragment and the candidate are two lines
            line = line[start:]
        try:
            rec = decode_line(line, quat_norm_tol=self.quat_norm_tol)
        except ProtocolError as err:
            self._bad(err)
            return
        t_dev = self.unwrapper.update(rec.t_us) / 1e6
        self._c["samples"] += 1
        out.append(rec.to_sample(t_device=t_dev, t_host=t_host))

    def feed(self, chunk: bytes, t_host: float = 0.0) -> list[ImuSample]:
        """The good samples completed by `chunk`, in order."""
        self._events = False
        return self._feed(chunk, t_host)

    def feed_events(self, chunk: bytes, t_host: float = 0.0) -> list[ImuSample | bytes]:
        """Like feed, but comment lines are returned too (as bytes), in stream order."""
        self._events = True
        try:
            return self._feed(chunk, t_host)
        finally:
            self._events = False

    def _feed(self, chunk: bytes, t_host: float) -> list:
        out: list = []
        if not chunk:
            return out
        self._c["bytes"] += len(chunk)
        buf = self._buf
        buf += chunk
        start = 0
        while True:
            nl = buf.find(b"\n", start)
            if nl < 0:
                break
            if nl - start > self.max_line + 1:  # over-long line: not a sample
                self._c["lines"] += 1
                self._c["overflows"] += 1
                seg = bytes(buf[start:nl])
                dollar = seg.rfind(b"$")
                if 0 <= dollar and len(seg) - dollar <= self.max_line + 1:
                    self._bad(FramingError("over-long line"))
                    self._line(seg[dollar:], t_host, out)
                else:
                    self._bad(FramingError("over-long line"))
            else:
                self._line(bytes(buf[start:nl]), t_host, out)
            start = nl + 1
        del buf[:start]
        if len(buf) > self.max_line + 1:
            self._c["overflows"] += 1
            dollar = buf.rfind(b"$")
            if dollar > 0 and len(buf) - dollar <= self.max_line:
                del buf[:dollar]
            else:
                buf.clear()
            self._bad(FramingError("no newline within the buffer bound"))
            self._c["lines"] += 1
        return out


__all__ = [
    "ACCEL_DECIMALS", "ACCEL_LSB", "ACCEL_MAX", "BANNER_PREFIX", "BAUD", "ChecksumError", "ClockOffsetEstimator",
    "DriftClockEstimator", "FieldCountError", "FieldFormatError", "Framer", "FramerStats", "FramingError", "GYRO_DECIMALS", "GYRO_LSB",
    "GYRO_MAX", "HEADER", "ImuRecord", "MAX_LINE", "MicrosUnwrapper", "ProtocolError", "QUAT_DECIMALS", "QUAT_LSB",
    "RATE_HZ", "RangeError", "SEQ_MODULUS", "SequenceTracker", "T_US_MODULUS", "checksum", "decode_line", "fixed",
    "format_line", "parse_line",
]
