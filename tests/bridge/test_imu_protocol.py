"""The $RWIMU line protocol: format/parse, errors, the streaming framer, clock helpers."""
from __future__ import annotations

import functools
import math
import pathlib
import random
import shutil
import subprocess

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bridge import imu_protocol as P
from twin.robot.interfaces import ImuSample


def xor(body: bytes) -> int:
    return functools.reduce(lambda a, b: a ^ b, body, 0)


def line_with(body: str) -> bytes:
    """A line with a correct checksum computed independently of the module."""
    b = body.encode()
    return b"$" + b + b"*" + ("%02X" % xor(b)).encode() + b"\r\n"


def sample_from_raw(seq, t_us, q_raw, g_raw, a_raw, cal) -> ImuSample:
    return ImuSample(
        seq=seq, t_device=t_us * 1e-6, t_host=0.0,
        quat=tuple(v * P.QUAT_LSB for v in q_raw), gyro=tuple(v * P.GYRO_LSB for v in g_raw),
        accel=tuple(v * P.ACCEL_LSB for v in a_raw), calib=cal,
    )


def unit_quat_raw(draw_floats):
    w, x, y, z = draw_floats
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return tuple(int(round(v / n / P.QUAT_LSB)) for v in (w, x, y, z))


raw_samples = st.builds(
    lambda seq, t_us, q, g, a, cal: sample_from_raw(seq, t_us, unit_quat_raw(q), g, a, cal),
    st.integers(0, 65535),
    st.integers(0, 2**32 - 1),
    st.tuples(*[st.floats(-1, 1)] * 4).filter(lambda q: sum(v * v for v in q) > 0.01),
    st.tuples(*[st.integers(-32000, 32000)] * 3),
    st.tuples(*[st.integers(-3923, 3923)] * 3),  # 4 g range
    st.integers(0, 255),
)


# ---- formatting ---------------------------------------------------------------------------------------------
def test_fixed_rounds_half_away_from_zero_and_never_prints_minus_zero():
    assert P.fixed(0.015625, 5) == "0.01563"  # 256 / 2^14: a tie; '%.5f' would give 0.01562
    assert P.fixed(-0.015625, 5) == "-0.01563"
    assert P.fixed(-0.000004, 5) == "0.00000"
    assert P.fixed(9.81, 2) == "9.81"
    assert P.fixed(-156.9064, 2) == "-156.91"
    assert P.fixed(1.0, 5) == "1.00000"
    with pytest.raises(ValueError):
        P.fixed(float("nan"), 3)


def test_known_line_bytes():
    s = ImuSample(seq=7, t_device=1.5, t_host=0.0, quat=(1.0, 0.0, 0.0, 0.0), gyro=(0.0, -0.5, 1.25),
                  accel=(0.0, 0.0, 9.81), calib=252)
    assert P.format_line(s) == line_with("RWIMU,7,1500000,1.00000,0.00000,0.00000,0.00000,0.000,-0.500,1.250,"
                                         "0.00,0.00,9.81,252")


def test_format_refuses_what_it_cannot_represent():
    good = dict(seq=1, t_device=0.0, t_host=0.0, quat=(1.0, 0.0, 0.0, 0.0), gyro=(0.0,) * 3, accel=(0.0,) * 3)
    with pytest.raises(ValueError, match="seq"):
        P.format_line(ImuSample(**{**good, "seq": 65536}))
    with pytest.raises(ValueError, match="calib"):
        P.format_line(ImuSample(**good, calib=256))
    with pytest.raises(ValueError, match="gyro"):
        P.format_line(ImuSample(**{**good, "gyro": (0.0, 40.0, 0.0)}))
    with pytest.raises(ValueError, match="accel"):
        P.format_line(ImuSample(**{**good, "accel": (0.0, 0.0, 200.0)}))


def test_t_us_wraps_in_format():
    s = ImuSample(seq=0, t_device=(2**32 + 5) * 1e-6, t_host=0.0, quat=(1.0, 0.0, 0.0, 0.0), gyro=(0.0,) * 3,
                  accel=(0.0,) * 3)
    assert P.decode_line(P.format_line(s)).t_us == 5


@settings(max_examples=300, deadline=None)
@given(raw_samples)
def test_round_trip_is_lossless_on_the_bno055_grid(s):
    line = P.format_line(s)
    assert len(line) <= 113  # worst case at the 4 g range: fits 115200 baud at 100 Hz (11520 B/s)
    back = P.parse_line(line, t_host=3.25)
    assert back.seq == s.seq and back.calib == s.calib and back.t_host == 3.25
    assert round(back.t_device * 1e6) == round(s.t_device * 1e6)
    for got, want, lsb in [(back.quat, s.quat, P.QUAT_LSB), (back.gyro, s.gyro, P.GYRO_LSB),
                           (back.accel, s.accel, P.ACCEL_LSB)]:
        assert [round(v / lsb) for v in got] == [round(v / lsb) for v in want]


# ---- the firmware's integer formatting, mirrored exactly as written in rockwalk_imu.ino --------------------
def fw_fixed(n: int, decimals: int) -> str:
    """appendFixed(): sign, whole part, '.', zero-padded fraction of an integer count of 10^-decimals."""
    sign = "-" if n < 0 else ""
    n = abs(n)
    scale = 10**decimals
    return f"{sign}{n // scale}.{n % scale:0{decimals}d}"


def c_div(a: int, b: int) -> int:
    """C integer division (truncates towards zero)."""
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b > 0) else -q


def fw_quat(raw: int) -> str:  # (raw * 100000 +- 8192) / 16384, half away from zero
    return fw_fixed(c_div(raw * 100000 + (8192 if raw >= 0 else -8192), 16384), 5)


def fw_gyro(raw16: int) -> str:  # raw in 1/16 deg/s -> mrad/s: raw * 10908307825 / 10^10, half away
    num = raw16 * 10908307825
    return fw_fixed(c_div(num + (5000000000 if num >= 0 else -5000000000), 10000000000), 3)


def fw_accel(raw: int) -> str:
    return fw_fixed(raw, 2)


def test_firmware_quaternion_text_equals_format_line_for_every_raw_value():
    for raw in range(-16384, 16385):
        assert fw_quat(raw) == P.fixed(raw * P.QUAT_LSB, 5), raw


def test_firmware_gyro_text_equals_format_line_for_every_raw_value():
    for raw in range(-32000, 32001):
        assert fw_gyro(raw) == P.fixed(raw * P.GYRO_LSB, 3), raw


def test_firmware_accel_text_equals_format_line():
    for raw in range(-15691, 15692, 7):
        assert fw_accel(raw) == P.fixed(raw * P.ACCEL_LSB, 2), raw


def test_parse_a_firmware_shaped_line():
    q = [fw_quat(v) for v in (11585, 0, -11585, 0)]  # 45 deg about -y, raw int16 as readQuat* returns
    g = [fw_gyro(v) for v in (16, -480, 0)]  # 1 deg/s, -30 deg/s
    a = [fw_accel(v) for v in (-694, 0, 694)]
    line = line_with(",".join(["RWIMU", "65535", "4294967295", *q, *g, *a, "252"]))
    s = P.parse_line(line)
    assert s.seq == 65535 and s.calib == 252
    assert s.t_device == pytest.approx(4294.967295)
    assert s.quat == pytest.approx((11585 / 16384, 0.0, -11585 / 16384, 0.0), abs=1e-5)
    assert s.gyro == pytest.approx((math.radians(1), math.radians(-30), 0.0), abs=5e-4)
    assert s.accel == (-6.94, 0.0, 6.94)


FIRMWARE = pathlib.Path(__file__).resolve().parents[2] / "bridge" / "firmware" / "rockwalk_imu" / "rockwalk_imu.ino"

HARNESS = r"""
#include <stdint.h>
#include <stdio.h>
%s
int main(void) {
  for (long r = -16384; r <= 16384; r++) { len = 0; putFixed(quatFixed((int16_t)r), 5); line[len] = 0; puts(line); }
  for (long r = -32000; r <= 32000; r++) { len = 0; putFixed(gyroFixed((int16_t)r), 3); line[len] = 0; puts(line); }
  unsigned sq, cal; unsigned long t; int v[10];
  while (scanf("%%u %%lu %%d %%d %%d %%d %%d %%d %%d %%d %%d %%d %%u", &sq, &t, &v[0], &v[1], &v[2], &v[3], &v[4],
               &v[5], &v[6], &v[7], &v[8], &v[9], &cal) == 13) {
    int16_t q[4] = {(int16_t)v[0], (int16_t)v[1], (int16_t)v[2], (int16_t)v[3]};
    int16_t g[3] = {(int16_t)v[4], (int16_t)v[5], (int16_t)v[6]};
    int16_t a[3] = {(int16_t)v[7], (int16_t)v[8], (int16_t)v[9]};
    fwrite(line, 1, formatSample((uint16_t)sq, (uint32_t)t, q, g, a, (uint8_t)cal), stdout);
  }
  return 0;
}
"""


@pytest.mark.skipif(shutil.which("c++") is None, reason="no host C++ compiler to run the firmware's formatting")
def test_the_firmware_formatting_code_itself_prints_what_format_line_prints(tmp_path):
    src = FIRMWARE.read_text()
    region = src.split("==== BEGIN HOST-TESTABLE FORMATTING")[1].split("// ==== END HOST-TESTABLE FORMATTING")[0]
    region = region.split("\n", 1)[1]  # drop the rest of the marker comment
    (tmp_path / "fw.cpp").write_text(HARNESS % region)
    subprocess.run(["c++", "-std=c++11", "-Wall", "-Werror", "-o", str(tmp_path / "fw"), str(tmp_path / "fw.cpp")],
                   check=True, capture_output=True)
    rng = random.Random(7)
    raws = []
    for k in range(300):
        q = unit_quat_raw([rng.uniform(-1, 1) for _ in range(4)])
        raws.append((rng.randrange(65536), rng.randrange(2**32), *q, *(rng.randint(-32000, 32000) for _ in range(3)),
                     *(rng.randint(-3923, 3923) for _ in range(3)), rng.randrange(256)))
    raws.append((65535, 2**32 - 1, 16384, 0, 0, 0, -32000, 32000, 0, -3923, 3923, 0, 255))
    stdin = "\n".join(" ".join(map(str, r)) for r in raws) + "\n"
    out = subprocess.run([str(tmp_path / "fw")], input=stdin.encode(), capture_output=True, check=True).stdout
    text = out.split(b"\n", 32769 + 64001)
    quat_txt, gyro_txt, lines = text[:32769], text[32769 : 32769 + 64001], text[-1]
    assert [t.decode() for t in quat_txt] == [P.fixed(r * P.QUAT_LSB, 5) for r in range(-16384, 16385)]
    assert [t.decode() for t in gyro_txt] == [P.fixed(r * P.GYRO_LSB, 3) for r in range(-32000, 32001)]
    fw_lines = [ln + b"\n" for ln in lines.split(b"\n") if ln]
    assert len(fw_lines) == len(raws)
    for ln, r in zip(fw_lines, raws):
        assert ln == P.format_line(sample_from_raw(r[0], r[1], r[2:6], r[6:9], r[9:12], r[12]), t_us=r[1])


# ---- errors ---------------------------------------------------------------------------------------------------
GOOD_BODY = "RWIMU,12,345678,1.00000,0.00000,0.00000,0.00000,0.010,-0.020,0.030,0.10,0.20,9.81,255"


def test_good_body_parses():
    P.decode_line(line_with(GOOD_BODY))


@pytest.mark.parametrize(
    "line, err",
    [
        (b"RWIMU,1*00\r\n", P.FramingError),
        (line_with(GOOD_BODY)[:-5] + b"\r\n", P.FramingError),  # '*H' only
        (line_with(GOOD_BODY).replace(b"*", b"#"), P.FramingError),
        (line_with(GOOD_BODY)[:-4] + b"ZZ\r\n", P.FramingError),
        (line_with(GOOD_BODY.replace("RWIMU", "RWIM\xe9")), P.FramingError),
        (line_with(GOOD_BODY)[:-4] + b"00\r\n", P.ChecksumError),
        (line_with(GOOD_BODY.replace(",255", "")), P.FieldCountError),
        (line_with(GOOD_BODY + ",1"), P.FieldCountError),
        (line_with(GOOD_BODY.replace("RWIMU", "GPGGA")), P.FieldFormatError),
        (line_with(GOOD_BODY.replace("0.010", "nan")), P.FieldFormatError),
        (line_with(GOOD_BODY.replace("0.010", "1e-2")), P.FieldFormatError),
        (line_with(GOOD_BODY.replace("0.010", "0_010")), P.FieldFormatError),
        (line_with(GOOD_BODY.replace("0.010", "+0.010")), P.FieldFormatError),
        (line_with(GOOD_BODY.replace("0.010", "")), P.FieldFormatError),
        (line_with(GOOD_BODY.replace(",12,", ",-12,")), P.FieldFormatError),
        (line_with(GOOD_BODY.replace(",12,", ",65536,")), P.RangeError),
        (line_with(GOOD_BODY.replace("345678", "4294967296")), P.RangeError),
        (line_with(GOOD_BODY.replace(",255", ",256")), P.RangeError),
        (line_with(GOOD_BODY.replace("1.00000", "0.90000")), P.RangeError),  # |q| = 0.9
        (line_with(GOOD_BODY.replace("1.00000", "0.00000")), P.RangeError),  # fusion not started: q = 0
        (line_with(GOOD_BODY.replace("0.010", "35.000")), P.RangeError),  # > 2000 deg/s
        (line_with(GOOD_BODY.replace("9.81", "157.00")), P.RangeError),  # > 16 g
    ],
)
def test_each_fault_raises_its_own_error(line, err):
    with pytest.raises(err):
        P.decode_line(line)
    assert issubclass(err, P.ProtocolError) and issubclass(err, ValueError)


def test_lower_case_checksum_and_bare_lf_are_accepted():
    line = line_with(GOOD_BODY)
    P.decode_line(line[:-4] + line[-4:-2].lower() + b"\n")


# ---- framer -----------------------------------------------------------------------------------------------
def make_lines(n, seq0=0, t0=1_000_000):
    rng = random.Random(1)
    out = []
    for k in range(n):
        q = unit_quat_raw([rng.uniform(-1, 1) for _ in range(4)])
        s = sample_from_raw((seq0 + k) % 65536, (t0 + 10_000 * k) % 2**32, q,
                            [rng.randint(-3000, 3000) for _ in range(3)], [rng.randint(-2000, 2000) for _ in range(3)],
                            252)
        out.append(P.format_line(s))
    return out


def test_framer_any_chunking_gives_the_same_samples():
    lines = make_lines(50)
    stream = b"# RWIMU test banner\r\n" + b"".join(lines)
    whole = P.Framer().feed(stream)
    rng = random.Random(2)
    f = P.Framer()
    pieces, i = [], 0
    while i < len(stream):
        n = rng.randint(1, 40)
        pieces.extend(f.feed(stream[i : i + n]))
        i += n
    assert pieces == whole and len(whole) == 50
    assert f.stats.comments == 1 and f.stats.bad == 0 and list(f.comments) == [b"# RWIMU test banner"]


def test_framer_unwraps_micros():
    lines = make_lines(5, t0=2**32 - 15_000)  # wraps between the 2nd and the 3rd sample
    out = P.Framer().feed(b"".join(lines))
    t = [s.t_device for s in out]
    assert t == pytest.approx([(2**32 - 15_000 + 10_000 * k) * 1e-6 for k in range(5)], abs=1e-9)


def test_framer_bounds_memory_on_garbage_without_newlines():
    f = P.Framer()
    for _ in range(1000):
        f.feed(b"x" * 997)
        assert f.buffered <= f.max_line + 1
    assert f.stats.overflows > 0
    good = make_lines(3)
    out = f.feed(b"".join(good))
    assert len(out) == 3  # resynchronised on the next '$'


def test_framer_resyncs_on_the_next_dollar_within_a_line():
    a, b, c = make_lines(3)
    f = P.Framer()
    out = f.feed(a[:40] + b + b"\x00\xff$$*" + c)
    assert [s.seq for s in out] == [1, 2]
    assert f.stats.bad_framing == 2


def test_framer_resyncs_after_an_over_long_line_ending_in_a_good_one():
    (a,) = make_lines(1)
    out = P.Framer().feed(b"g" * 5000 + a)
    assert len(out) == 1


# ---- fuzz ---------------------------------------------------------------------------------------------------
POOL = make_lines(40)

segment = st.one_of(
    st.tuples(st.just("good"), st.integers(0, len(POOL) - 1)),
    st.tuples(st.just("garbage"), st.binary(min_size=1, max_size=300)),
    st.tuples(st.just("truncate"), st.integers(0, len(POOL) - 1), st.integers(0, 1000)),
    st.tuples(st.just("flip"), st.integers(0, len(POOL) - 1), st.integers(0, 1000), st.integers(1, 255)),
    st.tuples(st.just("digit"), st.integers(0, len(POOL) - 1), st.integers(0, 1000), st.integers(1, 9)),
    st.tuples(st.just("interleave"), st.integers(0, len(POOL) - 1), st.integers(0, len(POOL) - 1),
              st.integers(1, 1000)),
)


def build(segments):
    """The stream and the lines that must come out of it, in order."""
    stream, expect = b"", []
    for seg in segments:
        kind = seg[0]
        if kind == "good":
            stream += POOL[seg[1]]
            expect.append(POOL[seg[1]])
        elif kind == "garbage":
            stream += seg[1]
        elif kind == "truncate":  # lose at least the LF: the fragment runs into what follows
            line = POOL[seg[1]]
            stream += line[: seg[2] % (len(line) - 1)]
        elif kind == "flip":  # one byte changed: the line must not come out
            line = bytearray(POOL[seg[1]])
            i = seg[2] % len(line)
            line[i] ^= seg[3]
            stream += bytes(line)
        elif kind == "digit":  # one digit changed into another: still well formed, only the checksum tells
            line = bytearray(POOL[seg[1]])
            digits = [i for i in range(1, line.index(b"*")) if chr(line[i]).isdigit()]
            i = digits[seg[2] % len(digits)]
            line[i] = ord("0") + (line[i] - ord("0") + seg[3]) % 10
            stream += bytes(line)
        else:  # another writer's whole line lands inside this one
            a, b = POOL[seg[1]], POOL[seg[2]]
            k = 1 + seg[3] % (len(a) - 3)
            stream += a[:k] + b + a[k:]
            expect.append(b)
    return stream, expect


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(segment, max_size=25), st.lists(st.integers(1, 64), min_size=1, max_size=20))
def test_fuzz_no_crash_no_corrupt_sample_and_resync(segments, chunk_sizes):
    stream, expect = build(segments)
    stream += POOL[0]  # a good line at the end: recovered whatever came before
    expect.append(POOL[0])
    f = P.Framer()
    out, i, k = [], 0, 0
    while i < len(stream):
        n = chunk_sizes[k % len(chunk_sizes)]
        out.extend(f.feed(stream[i : i + n], t_host=float(k)))
        i, k = i + n, k + 1
        assert f.buffered <= f.max_line + 1
    want = [P.decode_line(line) for line in expect]
    got = [(s.seq, s.quat, s.gyro, s.accel, s.calib) for s in out]
    assert got == [(r.seq, r.quat, r.gyro, r.accel, r.calib) for r in want]


def test_every_single_byte_error_is_rejected():
    for line in POOL[:3]:
        for i in range(len(line) - 2):  # every byte but the terminator (a lost LF is a framing matter)
            for mask in range(1, 256):
                bad = bytearray(line)
                bad[i] ^= mask
                try:
                    rec = P.decode_line(bytes(bad))
                except P.ProtocolError:
                    continue
                # the only accepted change is the case of a hex letter in the checksum: same value
                assert i > line.index(b"*") and bytes(bad).upper() == line and rec == P.decode_line(line)


# ---- clock and sequence helpers --------------------------------------------------------------------------
def test_sequence_tracker_counts_gaps_across_the_wrap():
    t = P.SequenceTracker()
    for s in (65533, 65534, 1, 2, 2, 6):
        t.update(s)
    assert t.dropped == 2 + 3  # 65535, 0 missing; 3, 4, 5 missing
    assert t.duplicates == 1
    t.update(40000)  # a jump of more than half the range: a restart, not 33994 losses
    assert t.restarts == 1 and t.dropped == 5
    t.reset()
    assert t.update(7) == 0


def test_micros_unwrapper_wraps_and_detects_restart():
    u = P.MicrosUnwrapper()
    assert u.update(2**32 - 10) == 2**32 - 10
    assert u.update(5) == 2**32 + 5
    assert u.wraps == 1
    assert u.update(3) == 3 and u.restarts == 1


def test_clock_offset_is_the_latency_floor_and_tracks_changes():
    rng = random.Random(3)
    est = P.ClockOffsetEstimator(window=2.0)
    offs = []
    for k in range(1000):
        t_dev = 0.01 * k
        base = 100.0 if k < 500 else 100.05  # the host clock jumps 50 ms at t_dev = 5 s
        latency = 0.002 + (rng.expovariate(1 / 0.004) if k % 10 else 0.0)  # floor 2 ms, hit every 10th sample
        offs.append(est.update(t_dev, t_dev + base + latency))
    assert offs[400] == pytest.approx(100.002, abs=1e-12)
    assert offs[999] == pytest.approx(100.052, abs=1e-12)  # the old, lower minimum has left the window
    assert est.to_host(1.0) == pytest.approx(101.052)
    with pytest.raises(ValueError):
        P.ClockOffsetEstimator(window=0)


# ---- drift-compensated clock ---------------------------------------------------------------------------------
def link_trace(drift, seed, *, n=6000, rate=100.0, floor=0.003, mean_excess=0.001, jitter=0.0005, t0=1234.5):
    """A simulated link: samples every 1/rate s of device time; the host clock runs at (1 + drift) times the
    device's; each line is late by floor + Exp(mean_excess) + U(0, jitter); every 1-4 s the host stalls for
    50-150 ms and the lines due meanwhile arrive together at its end (a late burst).
    Returns (t_device, t_host, t_host over the fastest path) triples."""
    rng = random.Random(seed)
    out, stall_end, next_stall = [], None, rng.uniform(1.0, 4.0)
    for i in range(n):
        td = i / rate
        fastest = t0 + (1.0 + drift) * td + floor
        th = fastest + rng.expovariate(1.0 / mean_excess) + rng.uniform(0.0, jitter)
        if stall_end is None and th - t0 > next_stall:
            stall_end = th + rng.uniform(0.05, 0.15)
        if stall_end is not None:
            if th < stall_end:
                th = stall_end + rng.uniform(0.0, 2e-4)
            else:
                stall_end, next_stall = None, th - t0 + rng.uniform(1.0, 4.0)
        out.append((td, th, fastest))
    return out


# measured on 5 seeds x drifts 0/100/5000 ppm, window 10 s (see docs/imu.md):
#   mean excess 1.25 ms: mapping error <= 0.24 ms, drift error <= 24 ppm
#   mean excess 5.5 ms: mapping error <= 0.64 ms, drift error <= 72 ppm
@pytest.mark.parametrize("drift_ppm", [0.0, 100.0, -100.0, 5000.0, -5000.0])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_drift_clock_maps_device_time_to_the_fastest_path(drift_ppm, seed):
    drift = drift_ppm * 1e-6
    est = P.DriftClockEstimator(window=10.0)
    old = P.ClockOffsetEstimator(window=5.0)
    err, old_err, drift_err = [], [], []
    for td, th, fastest in link_trace(drift, seed):
        est.update(td, th)
        old.update(td, th)
        if td > 2.0:  # after a 2 s warm-up
            err.append(abs(est.device_to_host(td) - fastest))
            old_err.append(abs(old.to_host(td) - fastest))
            assert est.offset == pytest.approx(est.device_to_host(td) - td, abs=1e-9)
        if td > 10.0:  # after one full window
            drift_err.append(abs(est.drift_ppm - drift_ppm))
    mean_excess = 0.001 + 0.0005 / 2
    # the bound is a fraction of the jitter (mean excess latency), independent of drift x window (up to 50 ms)
    assert max(err) < 0.3 * mean_excess, max(err)
    assert max(drift_err) < 50.0, max(drift_err)
    if drift_ppm == 5000.0:  # the plain minimum is biased by drift x window: 25 ms over 5 s
        assert min(old_err[-1000:]) > 0.02


def test_drift_clock_bound_scales_with_the_jitter_not_the_drift():
    mean_excess = 0.005 + 0.001 / 2
    for drift_ppm in (0.0, 5000.0):
        est = P.DriftClockEstimator(window=10.0)
        err = []
        for td, th, fastest in link_trace(drift_ppm * 1e-6, 7, mean_excess=0.005, jitter=0.001):
            est.update(td, th)
            if td > 2.0:
                err.append(abs(est.device_to_host(td) - fastest))
        assert max(err) < 0.3 * mean_excess, (drift_ppm, max(err))


def test_drift_clock_solves_the_linear_programme_exactly():
    """Against scipy's LP: the highest line at the window's mid-point lying below every point, |slope| <= cap."""
    from scipy.optimize import linprog

    rng = random.Random(11)
    for trial in range(30):
        cap = rng.choice([0.01, 0.002, 1e-4])
        est = P.DriftClockEstimator(window=100.0, max_drift=cap)
        n = rng.randint(1, 60)
        ts = sorted(rng.uniform(0, 50) for _ in range(n))
        slope_true = rng.uniform(-0.02, 0.02)
        pts = [(t, 3.0 + slope_true * t + rng.expovariate(200.0)) for t in ts]
        for t, d in pts:
            est.update(t, t + d)
        t_mid = 0.5 * (ts[0] + ts[-1])
        # variables (a, b): line a + b (t - t_mid); maximise a
        res = linprog(c=[-1.0, 0.0], A_ub=[[1.0, t - t_mid] for t, _ in pts], b_ub=[d for _, d in pts],
                      bounds=[(None, None), (-cap, cap)], method="highs")
        assert res.status == 0
        assert est.offset_at(t_mid) == pytest.approx(res.x[0], abs=1e-9), trial
        # every point on or above the line
        assert all(d >= est.offset_at(t) - 1e-12 for t, d in pts)


def test_drift_clock_window_step_restart_and_bad_input():
    est = P.DriftClockEstimator(window=2.0)
    assert not est.ready and est.offset is None and est.drift is None
    with pytest.raises(ValueError, match="no clock estimate"):
        est.device_to_host(1.0)
    for k in range(400):  # host clock 200 ppm fast, constant latency: exact
        td = 0.01 * k
        est.update(td, 50.0 + td * (1 + 200e-6) + 0.004)
    assert est.drift_ppm == pytest.approx(200.0, abs=1e-6)
    assert est.device_to_host(3.99) == pytest.approx(50.0 + 3.99 * (1 + 200e-6) + 0.004, abs=1e-12)
    assert 2.0 <= est.span <= 2.2 + 1e-9 and est.n <= 221
    for k in range(400, 1000):  # the host side steps +30 ms at t_dev = 4 s: absorbed within one window
        td = 0.01 * k
        est.update(td, 50.03 + td * (1 + 200e-6) + 0.004)
    assert est.device_to_host(9.99) == pytest.approx(50.03 + 9.99 * (1 + 200e-6) + 0.004, abs=1e-12)
    est.update(1.0, 80.0)  # device time went back: a restart
    assert est.resets == 1 and est.n == 1 and est.offset == pytest.approx(79.0)
    with pytest.raises(ValueError, match="finite"):
        est.update(float("nan"), 1.0)
    with pytest.raises(ValueError, match="window"):
        P.DriftClockEstimator(window=0)
    with pytest.raises(ValueError, match="max_drift"):
        P.DriftClockEstimator(max_drift=-1e-3)


# ---- pinned by mutation testing (issue 15): each limit on both sides, the counters, host stamps, events ------
def _exact(exc, msg, fn, *args, **kw):
    with pytest.raises(exc) as e:
        fn(*args, **kw)
    assert str(e.value) == msg
    return e.value


GOOD = dict(seq=1, t_device=0.0, t_host=0.0, quat=(1.0, 0.0, 0.0, 0.0), gyro=(0.0,) * 3, accel=(0.0,) * 3, calib=0)


def test_fixed_zero_decimals_and_errors():
    assert P.fixed(0.5, 0) == "1" and P.fixed(-0.5, 0) == "-1" and P.fixed(0.49, 0) == "0"
    assert P.fixed(-0.49, 0) == "0" and P.fixed(12.5, 0) == "13"
    assert P.fixed(0.005, 2) == "0.01" and P.fixed(-0.004999, 2) == "0.00" and P.fixed(-0.0051, 2) == "-0.01"
    assert P.fixed(-3.0, 1) == "-3.0"
    for bad in (float("inf"), -float("inf"), float("nan")):
        _exact(ValueError, f"cannot format non-finite value {bad!r}", P.fixed, bad, 2)


def test_checksum_values():
    assert P.checksum(b"") == 0 and P.checksum(b"A") == 0x41 and P.checksum(b"AB") == 0x03
    assert P.checksum(bytes([0xFF, 0x0F])) == 0xF0


def test_format_limits_both_sides_and_messages():
    s = ImuSample(**{**GOOD, "seq": 65535, "calib": 255})
    assert P.decode_line(P.format_line(s, t_us=2**32 - 1)) == P.ImuRecord(65535, 2**32 - 1, (1.0, 0.0, 0.0, 0.0),
                                                                          (0.0,) * 3, (0.0,) * 3, 255)
    assert P.decode_line(P.format_line(ImuSample(**{**GOOD, "seq": 0}), t_us=0)).t_us == 0
    assert P.decode_line(P.format_line(ImuSample(**{**GOOD, "t_device": 2.5e-6}))).t_us == 2  # rounded
    for seq in (-1, 65536):
        _exact(ValueError, f"seq must be in 0..65535, got {seq}", P.format_line, ImuSample(**{**GOOD, "seq": seq}))
    for t in (-1, 2**32):
        _exact(ValueError, f"t_us must be in 0..4294967295, got {t}", P.format_line, ImuSample(**GOOD), t_us=t)
    for c in (-1, 256):
        _exact(ValueError, f"calib must be in 0..255, got {c}", P.format_line, ImuSample(**{**GOOD, "calib": c}))
    for kw in ({"quat": (1.0, 0.0, 0.0)}, {"gyro": (0.0,) * 4}, {"accel": (0.0,) * 2}):
        _exact(ValueError, "quat needs 4 numbers, gyro and accel 3 each", P.format_line, ImuSample(**{**GOOD, **kw}))
    # the full scales themselves (within half an LSB) are written; past them refused
    for sign in (1.0, -1.0):
        P.format_line(ImuSample(**{**GOOD, "gyro": (0.0, sign * (P.GYRO_MAX + 0.49 * P.GYRO_LSB), 0.0)}))
        P.format_line(ImuSample(**{**GOOD, "accel": (sign * (P.ACCEL_MAX + 0.49 * P.ACCEL_LSB), 0.0, 0.0)}))
        g = sign * (P.GYRO_MAX + 0.51 * P.GYRO_LSB)
        _exact(ValueError, f"gyro component {g!r} rad/s beyond the BNO055's 2000 deg/s", P.format_line,
               ImuSample(**{**GOOD, "gyro": (0.0, 0.0, g)}))
        a = sign * (P.ACCEL_MAX + 0.51 * P.ACCEL_LSB)
        _exact(ValueError, f"accel component {a!r} m/s^2 beyond 16 g", P.format_line,
               ImuSample(**{**GOOD, "accel": (0.0, a, 0.0)}))
    _exact(ValueError, "gyro component nan rad/s beyond the BNO055's 2000 deg/s", P.format_line,
           ImuSample(**{**GOOD, "gyro": (float("nan"), 0.0, 0.0)}))


def _body(seq="12", t_us="345678", quat=("1.00000", "0.00000", "0.00000", "0.00000"), gyro=("0.010", "-0.020", "0.030"),
          accel=("0.10", "0.20", "9.81"), cal="255", header="RWIMU"):
    return ",".join([header, seq, t_us, *quat, *gyro, *accel, cal])


def _padded_line(length: int) -> bytes:
    """A valid line of exactly `length` bytes before CR LF: decimals padded with trailing zeros."""
    fields = ["RWIMU", "0000000012", "0000345678", "1.0", "-0.0", "-0.0", "-0.0", "-0.0", "-0.0", "-0.0", "-0.0",
              "-0.0", "9.0", "0000000255"]
    for i in range(3, 13):
        while len(line_with(",".join(fields))) - 2 < length and len(fields[i].split(".")[1]) < 9:
            fields[i] += "0"
    line = line_with(",".join(fields))
    assert len(line) - 2 == length
    return line


def test_line_length_limit_both_sides():
    assert P.MAX_LINE == 160
    assert P.decode_line(_padded_line(160)).accel == (0.0, 0.0, 9.0)
    assert P.parse_line(_padded_line(160)).calib == 255
    _exact(P.FramingError, "line of 161 bytes is longer than 160", P.decode_line, _padded_line(161))
    f = P.Framer()
    assert len(f.feed(_padded_line(160) + _padded_line(161))) == 1 and f.stats.bad_framing == 1


def test_decode_messages_exact():
    good = line_with(GOOD_BODY)
    _exact(P.FramingError, "line does not start with '$'", P.decode_line, good[1:])
    _exact(P.FramingError, "line does not end with '*HH'", P.decode_line, good[:-5])
    _exact(P.FramingError, "line does not end with '*HH'", P.decode_line, good[:-2] + b"0")
    _exact(P.FramingError, "line does not end with '*HH'", P.decode_line, good.replace(b"*", b"#"))
    _exact(P.FramingError, "checksum b'G0' is not two hex digits", P.decode_line, good[:-4] + b"G0")
    _exact(P.FramingError, "non-printable or non-ASCII byte in the line", P.decode_line,
           line_with(GOOD_BODY.replace("RWIMU", "RWIM\x7f")))
    _exact(P.FramingError, "non-printable or non-ASCII byte in the line", P.decode_line,
           line_with(GOOD_BODY.replace("RWIMU", "RWIM\x1f")))
    # the printable range's ends pass framing (and fail later, on the field)
    for ch in (" ", "~"):
        with pytest.raises(P.FieldFormatError):
            P.decode_line(line_with(GOOD_BODY.replace("RWIMU", "RWIM" + ch)))
    want = xor(GOOD_BODY.encode())
    wrong = (want + 1) % 256
    _exact(P.ChecksumError, f"checksum {want:02X} computed, {wrong:02X} sent", P.decode_line,
           good[:-4] + b"%02X" % wrong)
    _exact(P.FieldCountError, "13 fields, expected 14", P.decode_line, line_with(GOOD_BODY.replace(",255", "")))
    _exact(P.FieldFormatError, "header b'GPGGA', expected b'RWIMU'", P.decode_line,
           line_with(GOOD_BODY.replace("RWIMU", "GPGGA")))
    _exact(P.FieldFormatError, "gy: b'x' is not a plain decimal number", P.decode_line,
           line_with(_body(gyro=("0.0", "x", "0.0"))))
    _exact(P.FieldFormatError, "t_us: b'1.5' is not an unsigned decimal integer", P.decode_line,
           line_with(_body(t_us="1.5")))
    _exact(P.FieldFormatError, "qz: b'1234567.0' is not a plain decimal number", P.decode_line,
           line_with(_body(quat=("1.0", "0.0", "0.0", "1234567.0"))))
    _exact(P.RangeError, "seq = 65536 outside 0..65535", P.decode_line, line_with(_body(seq="65536")))
    _exact(P.RangeError, "t_us = 4294967296 outside 0..4294967295", P.decode_line, line_with(_body(t_us="4294967296")))
    _exact(P.RangeError, "cal = 256 outside 0..255", P.decode_line, line_with(_body(cal="256")))
    _exact(P.RangeError, "quaternion norm 0.90000 is not 1 (tolerance 0.01)", P.decode_line,
           line_with(_body(quat=("0.9", "0.0", "0.0", "0.0"))))
    _exact(P.RangeError, "gz = -34.908 rad/s beyond the BNO055's 2000 deg/s", P.decode_line,
           line_with(_body(gyro=("0.0", "0.0", "-34.908"))))
    _exact(P.RangeError, "ax = -156.92 m/s^2 beyond 16 g", P.decode_line,
           line_with(_body(accel=("-156.92", "0.0", "0.0"))))
    # a '*' inside the body: the last one frames the checksum
    with pytest.raises(P.FramingError, match="non-printable|end with"):
        P.decode_line(b"$" + GOOD_BODY.encode() + b"*4*" + b"\r\n")


def test_decode_range_edges_both_sides():
    rec = P.decode_line(line_with(_body(gyro=("34.907", "-34.907", "0.0"), accel=("156.91", "-156.91", "0.0"),
                                        seq="65535", t_us="4294967295", cal="0")))
    assert rec.gyro == (34.907, -34.907, 0.0) and rec.accel == (156.91, -156.91, 0.0)
    assert (rec.seq, rec.t_us, rec.calib) == (65535, 4294967295, 0)
    for g in (("34.908", "0.0", "0.0"), ("0.0", "-34.908", "0.0")):
        with pytest.raises(P.RangeError):
            P.decode_line(line_with(_body(gyro=g)))
    for a in (("0.0", "0.0", "156.92"), ("0.0", "-156.92", "0.0")):
        with pytest.raises(P.RangeError):
            P.decode_line(line_with(_body(accel=a)))


@pytest.mark.parametrize("qw, ok", [("1.0099", True), ("1.0101", False), ("0.9901", True), ("0.9899", False)])
def test_quaternion_norm_tolerance_both_sides(qw, ok):
    line = line_with(_body(quat=(qw, "0.0", "0.0", "0.0")))
    if ok:
        assert P.decode_line(line).quat[0] == float(qw)
    else:
        with pytest.raises(P.RangeError):
            P.decode_line(line)


def test_quaternion_norm_tolerance_is_passed_through():
    line = line_with(_body(quat=("0.95", "0.0", "0.0", "0.0")))
    with pytest.raises(P.RangeError):
        P.parse_line(line)
    assert P.decode_line(line, quat_norm_tol=0.06).quat[0] == 0.95
    assert P.parse_line(line, 2.0, quat_norm_tol=0.06).t_host == 2.0
    f = P.Framer(quat_norm_tol=0.06)
    assert f.quat_norm_tol == 0.06 and len(f.feed(line)) == 1
    assert P.Framer().feed(line) == []


def test_parse_line_stamps():
    s = P.parse_line(line_with(_body(t_us="4294967295")), t_host=7.5)
    assert s.t_host == 7.5 and s.t_device == 4294.967295 and s.seq == 12 and s.calib == 255
    assert s.quat == (1.0, 0.0, 0.0, 0.0) and s.gyro == (0.01, -0.02, 0.03) and s.accel == (0.1, 0.2, 9.81)
    assert P.parse_line(line_with(GOOD_BODY)).t_host == 0.0


def test_framer_counters_host_stamps_and_last_error():
    a, b = make_lines(2)
    f = P.Framer()
    stream = (b"# comment one\r\n\r\n \r\n" + a + b"junk\r\n" + line_with(GOOD_BODY)[:-4] + b"00\r\n"
              + line_with(GOOD_BODY.replace(",255", "")) + line_with(GOOD_BODY.replace("RWIMU", "GPGGA"))
              + line_with(_body(cal="256")) + b)
    out = f.feed(stream, t_host=12.5)
    assert [s.t_host for s in out] == [12.5, 12.5] and [s.seq for s in out] == [0, 1]
    st_ = f.stats
    assert (st_.bytes, st_.lines, st_.samples, st_.comments) == (len(stream), 8, 2, 1)
    assert (st_.bad_framing, st_.bad_checksum, st_.bad_field_count, st_.bad_format, st_.bad_range) == (1, 1, 1, 1, 1)
    assert st_.bad == 5 and st_.overflows == 0 and f.buffered == 0
    assert isinstance(f.last_error, P.RangeError) and str(f.last_error) == "cal = 256 outside 0..255"
    assert P.FramerStats(bad_framing=1, bad_checksum=2, bad_field_count=4, bad_format=8, bad_range=16).bad == 31
    assert f.feed(b"") == [] and f.stats.bytes == len(stream)


def test_framer_fragment_before_dollar_counts_two_lines():
    (a,) = make_lines(1)
    f = P.Framer()
    out = f.feed(b"xyz" + a)
    assert len(out) == 1 and f.stats.lines == 2 and f.stats.bad_framing == 1
    assert str(f.last_error) == "bytes before '$' (truncated or garbled line)"
    g = P.Framer()
    g.feed(b"no dollar here\n")
    assert str(g.last_error) == "no '$' in the line" and g.stats.lines == 1
    h = P.Framer()  # a '#' line with a '$' is a fragment followed by a sample
    assert len(h.feed(b"# note" + a)) == 1 and h.stats.comments == 0 and h.stats.bad_framing == 1


def test_framer_comments_kept_and_feed_events_in_order():
    a, b = make_lines(2)
    f = P.Framer(keep_comments=2)
    ev = f.feed_events(b"# one\r\n" + a + b"# two\n# three\r\n" + b)
    assert [e if isinstance(e, bytes) else e.seq for e in ev] == [b"# one", 0, b"# two", b"# three", 1]
    assert list(f.comments) == [b"# two", b"# three"] and f.stats.comments == 3
    assert f.feed(b"# four\r\n" + a) != [] and all(isinstance(s, ImuSample) for s in f.feed(b"# five\r\n" + b))
    assert f.feed_events(b"# six\r\n") == [b"# six"]
    # an exception inside feed_events does not leave events on for the next feed
    g = P.Framer()
    with pytest.raises(TypeError):
        g.feed_events(12345)
    assert g.feed(b"# c\r\n" + a) != [] and len(g.feed(b"# d\r\n")) == 0


def test_framer_reset_restarts_the_clock_and_keeps_counters():
    a, b = make_lines(2, t0=5_000_000)
    f = P.Framer()
    assert f.feed(a)[0].t_device == 5.0
    f.feed(b[:20])
    assert f.buffered == 20
    f.reset()
    assert f.buffered == 0 and f.stats.samples == 1
    # after a reset a smaller t_us is a fresh start, not a restart counted by the unwrapper
    (c,) = make_lines(1, t0=1_000_000)
    assert f.feed(c)[0].t_device == 1.0 and f.unwrapper.restarts == 0
    f.feed(a)
    assert f.feed(c)[0].t_device == 1.0 and f.unwrapper.restarts == 1  # without a reset it is a restart


def test_framer_max_line_bound():
    assert P.Framer(max_line=16).max_line == 16
    _exact(ValueError, "max_line must be at least 16 bytes, got 15", P.Framer, max_line=15)


def test_framer_over_long_line_edges():
    (a,) = make_lines(1)
    n = P.MAX_LINE
    f = P.Framer()
    f.feed(b"x" * (n + 1) + b"\n")  # n + 1 bytes: one over MAX_LINE, not yet "over-long" (a CR may be in it)
    assert f.stats.overflows == 0 and f.stats.bad_framing == 1 and str(f.last_error) == "no '$' in the line"
    f.feed(b"x" * (n + 2) + b"\n")
    assert f.stats.overflows == 1 and f.stats.bad_framing == 2 and str(f.last_error) == "over-long line"
    assert f.stats.lines == 2
    out = f.feed(b"y" * (n + 5) + a)  # an over-long line whose tail is a good line
    assert len(out) == 1 and f.stats.overflows == 2 and f.stats.samples == 1
    g = P.Framer()
    assert g.feed(b"$" + b"z" * (n + 3) + b"\n") == [] and g.stats.overflows == 1 and g.stats.samples == 0


def test_framer_buffer_bound_keeps_the_last_dollar():
    (a,) = make_lines(1)
    n = P.MAX_LINE
    f = P.Framer()
    f.feed(b"x" * (n + 1))
    assert f.buffered == n + 1 and f.stats.overflows == 0  # at the bound: kept
    f.feed(b"x")
    assert f.buffered == 0 and f.stats.overflows == 1 and f.stats.lines == 1
    assert str(f.last_error) == "no newline within the buffer bound"
    g = P.Framer()
    g.feed(b"x" * 150 + a[:30])  # the start of a good line beyond the garbage: kept from its '$'
    assert g.buffered == 30 and g.stats.overflows == 1
    assert len(g.feed(a[30:])) == 1
    h = P.Framer()
    h.feed(b"$" + b"x" * (n + 1))  # a '$' at the very start: no progress possible, dropped
    assert h.buffered == 0
    k = P.Framer()
    k.feed(b"x" * 10 + b"$" + b"x" * n)  # the last '$' too far back to be a line: dropped
    assert k.buffered == 0


def test_record_to_sample():
    r = P.ImuRecord(3, 10, (1.0, 0.0, 0.0, 0.0), (0.1, 0.2, 0.3), (1.0, 2.0, 3.0), 7)
    s = r.to_sample(t_device=4.0, t_host=5.0)
    assert s == ImuSample(seq=3, t_device=4.0, t_host=5.0, quat=(1.0, 0.0, 0.0, 0.0), gyro=(0.1, 0.2, 0.3),
                          accel=(1.0, 2.0, 3.0), calib=7)


# ---- the clock models (bridge.imu_clock) at their edges ---------------------------------------------------------
def test_micros_unwrapper_half_range_edge_and_reset():
    u = P.MicrosUnwrapper()
    u.update(0)
    assert u.update(2**31 - 1) == 2**31 - 1 and u.restarts == 0  # just under half the range: elapsed time
    assert u.update(2**32 - 1) == 2**32 - 1  # another 2^31 us: half the range exactly is a restart ...
    u2 = P.MicrosUnwrapper()
    u2.update(100)
    assert u2.update(100 + 2**31) == 100 + 2**31 and u2.restarts == 1
    assert u2.update(100 + 2**31) == 100 + 2**31 and u2.restarts == 1  # ... a zero step is not
    u3 = P.MicrosUnwrapper()
    u3.update(2**32 - 1)
    assert u3.update(0) == 2**32 and u3.wraps == 1
    assert u3.update(7) == 2**32 + 7 and u3.wraps == 1
    u3.reset()
    assert u3.update(9) == 9 and (u3.wraps, u3.restarts) == (1, 0)


def test_sequence_tracker_edges():
    t = P.SequenceTracker(max_gap=10)
    assert t.update(100) == 0
    assert t.update(111) == 10 and t.dropped == 10  # a gap of exactly max_gap is losses
    assert t.update(123) == 0 and t.restarts == 1 and t.dropped == 10  # one more is a restart
    assert t.update(123) == 0 and t.duplicates == 1
    assert t.update(124) == 0 and t.dropped == 10
    assert t.update(65535) == 0 and t.restarts == 2
    assert t.update(3) == 3 and t.dropped == 13  # across the wrap: 0, 1, 2 missing
    assert P.SequenceTracker().max_gap == 32768


def test_clock_offset_window_edge_and_errors():
    est = P.ClockOffsetEstimator(window=1.0)
    assert est.offset is None and est.window == 1.0
    _exact(ValueError, "no clock offset yet: feed samples first", est.to_host, 0.0)
    assert est.update(0.0, 10.0) == 10.0
    assert est.update(0.5, 10.6) == 10.0
    assert est.update(1.0, 11.2) == 10.0  # the point at exactly window age is still in
    assert est.update(1.25, 11.5) == 10.1  # now it is out; the next minimum takes over
    assert est.offset == pytest.approx(10.1) and est.to_host(2.0) == pytest.approx(12.1)
    est.reset()
    assert est.offset is None
    for bad in (0.0, -1.0, float("inf"), float("nan")):
        _exact(ValueError, f"window must be a positive number of seconds, got {bad!r}", P.ClockOffsetEstimator, bad)


def test_drift_clock_config_and_errors_exact():
    for bad in (0.0, -2.0, float("inf"), float("nan"), "10"):
        _exact(ValueError, f"window must be a positive number of seconds, got {bad!r}", P.DriftClockEstimator,
               window=bad)
    for bad in (-1e-9, 1.0, float("nan"), float("inf"), None):
        _exact(ValueError, f"max_drift must be a relative rate in [0, 1), got {bad!r}", P.DriftClockEstimator,
               max_drift=bad)
    e = P.DriftClockEstimator(window=3, max_drift=0)
    assert e.window == 3.0 and isinstance(e.window, float) and e.max_drift == 0.0
    assert P.DriftClockEstimator().window == 10.0 and P.DriftClockEstimator().max_drift == 0.01
    assert e.span == 0.0 and e.n == 0 and e.drift_ppm is None and not e.ready
    _exact(ValueError, "no clock estimate yet: feed samples first", e.offset_at, 0.0)
    for td, th in ((float("inf"), 1.0), (1.0, float("nan"))):
        _exact(ValueError, f"t_device and t_host must be finite, got {td!r}, {th!r}", e.update, td, th)
    e.update(1.0, 2.0)
    _exact(ValueError, "t_device must be finite, got nan", e.device_to_host, float("nan"))
    assert e.to_host(5.0) == e.device_to_host(5.0) == 6.0
    assert e.ready and e.n == 1 and e.drift == 0.0


def test_drift_clock_slope_capped_both_signs():
    for sign in (1.0, -1.0):
        e = P.DriftClockEstimator(window=100.0, max_drift=0.001)
        for k in range(11):
            e.update(float(k), k + 5.0 + sign * 0.01 * k)  # 1 % drift, cap 0.1 %
        assert e.drift == sign * 0.001 and e.drift_ppm == pytest.approx(sign * 1000.0)
        # the capped line still lies under every point, touching the lowest one (t = 0 or 10)
        assert min(k + 5.0 + sign * 0.01 * k - k - e.offset_at(k) for k in range(11)) == pytest.approx(0, abs=1e-12)
        e2 = P.DriftClockEstimator(window=100.0, max_drift=0.02)
        for k in range(11):
            e2.update(float(k), k + 5.0 + sign * 0.01 * k)
        assert e2.drift == pytest.approx(sign * 0.01, abs=1e-12)  # below the cap: the true slope


def test_drift_clock_same_device_time_keeps_the_lower_point():
    e = P.DriftClockEstimator(window=100.0)
    e.update(0.0, 1.0)
    e.update(1.0, 2.5)
    e.update(1.0, 2.2)  # the same device time later, lower: replaces the hull's vertex
    e.update(1.0, 2.4)  # higher: ignored by the hull
    e.update(2.0, 3.0)
    assert e.offset_at(1.0) == pytest.approx(1.0) and e.drift == pytest.approx(0.0, abs=1e-12)
    assert e.n == 5
    f = P.DriftClockEstimator(window=100.0)
    for td, th in ((0.0, 1.0), (1.0, 2.0 + 0.004), (1.0, 2.0 + 0.001), (2.0, 3.0 + 0.002)):
        f.update(td, th)
    # the lower point at t = 1 is the hull's middle vertex: the fitted line passes through it
    assert f.offset_at(1.0) == pytest.approx(1.001, abs=1e-12)


def test_drift_clock_window_cut_edges():
    e = P.DriftClockEstimator(window=1.0)
    for k in range(12):  # 0.0 .. 1.1: the oldest point is exactly 10 % past the window: no cut yet
        e.update(0.1 * k if k < 11 else 1.1, 0.0)
    assert e.rebuilds == 0 and e.n == 12
    e.update(1.2, 0.0)  # now past: cut to the last window (points at 0.2 .. 1.2)
    assert e.rebuilds == 1 and e.n == 11 and e.span == pytest.approx(1.0)
    e.update(0.5, 0.0)  # backwards: a restart
    assert e.resets == 1 and e.n == 1 and e.rebuilds == 1
    e.update(0.5, 0.0)  # the same time again is not backwards
    assert e.resets == 1 and e.n == 2


def test_more_edges_found_by_mutation():
    _exact(P.FramingError, "checksum b'4X' is not two hex digits", P.decode_line, line_with(GOOD_BODY)[:-4] + b"4X")
    n = P.MAX_LINE
    # an over-long line whose tail from its last '$' is a line of exactly MAX_LINE bytes plus the CR: recovered
    f = P.Framer()
    out = f.feed(b"g" * 40 + _padded_line(n))
    assert len(out) == 1 and f.stats.overflows == 1
    # a partial line from its '$' of exactly MAX_LINE bytes is kept when the buffer bound is hit
    g = P.Framer()
    part = _padded_line(n)[:n]
    g.feed(b"x" * 5 + part)
    assert g.buffered == n and g.stats.overflows == 1
    assert len(g.feed(_padded_line(n)[n:])) == 1
    h = P.Framer()
    h.feed(b"x" * 5 + part + b"0")  # one more byte: the line from '$' is too long to keep
    assert h.buffered == 0
    k = P.Framer()  # the comments kept: the last 8 by default
    k.feed(b"".join(b"# c%d\r\n" % i for i in range(10)))
    assert list(k.comments) == [b"# c%d" % i for i in range(2, 10)]
    u = P.MicrosUnwrapper()
    u.update(50)
    u.update(50)
    assert u.wraps == 0 and u.restarts == 0


def test_drift_clock_cut_keeps_the_point_at_the_window_start():
    e = P.DriftClockEstimator(window=1.0)
    for k in range(5):  # 0 .. 1.0 in quarter seconds (exact in binary)
        e.update(0.25 * k, 0.0)
    assert e.rebuilds == 0 and e.n == 5
    e.update(1.25, 0.0)  # the oldest (0) is past 1.1 windows: cut at 1.25 - 1 = 0.25, which stays
    assert e.rebuilds == 1 and e.n == 5 and e.span == 1.0


def test_exact_full_scale_allowance_and_defaults():
    # exactly the full scale plus half an LSB is still written
    g = P.GYRO_MAX + P.GYRO_LSB / 2
    a = P.ACCEL_MAX + P.ACCEL_LSB / 2
    P.format_line(ImuSample(**{**GOOD, "gyro": (g, -g, 0.0), "accel": (a, -a, 0.0)}))
    (line,) = make_lines(1)
    f = P.Framer()
    assert f.feed(line)[0].t_host == 0.0  # the default host stamp
    assert f.feed_events(line)[0].t_host == 0.0
    assert f.feed_events(line, t_host=4.5)[0].t_host == 4.5
    f.feed(line[:10])
    assert f.stats.bytes == 3 * len(line) + 10  # cumulative
    t = P.SequenceTracker()
    for s in (5, 5, 5, 6):
        t.update(s)
    assert t.duplicates == 2
    e = P.DriftClockEstimator()
    e.update(1.0, 2.0)
    e.offset_at(1.0)
    e.reset()
    _exact(ValueError, "no clock estimate yet: feed samples first", e.offset_at, 1.0)


@pytest.mark.parametrize("axis", range(6))
def test_every_axis_is_named_in_its_errors(axis):
    names = ("gx", "gy", "gz", "ax", "ay", "az")
    gyro, accel = ["0.0"] * 3, ["0.0", "0.0", "9.81"]
    if axis < 3:
        g = list(gyro)
        g[axis] = "1e3"
        fmt = _body(gyro=g)
        g[axis] = "-40.000"
        rng = _body(gyro=g)
        want_range = f"{names[axis]} = -40.0 rad/s beyond the BNO055's 2000 deg/s"
    else:
        a = list(accel)
        a[axis - 3] = "1e3"
        fmt = _body(accel=a)
        a[axis - 3] = "200.00"
        rng = _body(accel=a)
        want_range = f"{names[axis]} = 200.0 m/s^2 beyond 16 g"
    _exact(P.FieldFormatError, f"{names[axis]}: b'1e3' is not a plain decimal number", P.decode_line, line_with(fmt))
    _exact(P.RangeError, want_range, P.decode_line, line_with(rng))


def test_framer_more_edges():
    (a,) = make_lines(1)
    assert len(P.Framer().feed(b"\n" + a)) == 1  # a newline first in the buffer is an empty line, not the end
    assert len(P.Framer().feed(b"\r\n\n" + a)) == 1
    n = P.MAX_LINE
    f = P.Framer()
    out = f.feed(b"y" * (n + 5) + a, t_host=6.25)  # the good tail of an over-long line keeps its host stamp
    assert [s.t_host for s in out] == [6.25] and str(f.last_error) == "over-long line" and f.stats.bad_framing == 1
    g = P.Framer()
    g.feed(b"x" * (n + 2))
    g.feed(b"x" * (n + 2))
    assert g.stats.overflows == 2 and g.stats.lines == 2
    assert P.ClockOffsetEstimator().window == 5.0
    one = P.DriftClockEstimator()  # one point: no slope to fit, so no drift (not the cap)
    one.update(3.0, 5.0)
    assert one.drift == 0.0 and one.offset == 2.0


def test_drift_clock_same_time_only_and_counters():
    e = P.DriftClockEstimator()
    e.update(1.0, 3.0)
    e.update(1.0, 3.5)  # the same device time, later and higher: no second hull vertex (no vertical edge)
    assert e.offset == 2.0 and e.drift == 0.0 and e.n == 2
    r = P.DriftClockEstimator(window=1.0)
    for t in (5.0, 1.0, 0.5):  # two restarts
        r.update(t, t + 1.0)
    assert r.resets == 2
    for k in range(1, 40):  # a cut every 0.1 s or so of device time past 1.1 windows: several rebuilds
        r.update(0.5 + 0.1 * k, 1.5 + 0.1 * k)
    assert r.rebuilds >= 2


@pytest.mark.parametrize("axis", range(4))
def test_every_quaternion_component_is_named(axis):
    q = ["1.0", "0.0", "0.0", "0.0"]
    q[axis] = "1e0"
    _exact(P.FieldFormatError, f"{('qw', 'qx', 'qy', 'qz')[axis]}: b'1e0' is not a plain decimal number", P.decode_line,
           line_with(_body(quat=tuple(q))))


def test_shown_fields_are_cut_at_16_bytes_and_counters_count_up():
    long = "x" * 20
    _exact(P.FieldFormatError, "gx: b'xxxxxxxxxxxxxxxx' is not a plain decimal number", P.decode_line,
           line_with(_body(gyro=(long, "0.0", "0.0"))))
    _exact(P.FieldFormatError, "seq: b'xxxxxxxxxxxxxxxx' is not an unsigned decimal integer", P.decode_line,
           line_with(_body(seq=long)))
    _exact(P.FieldFormatError, "header b'RWIMUXXXXXXXXXXX', expected b'RWIMU'", P.decode_line,
           line_with(_body(header="RWIMU" + "X" * 15)))
    with pytest.raises(P.FramingError, match=r"^line does not end with '\*HH'$"):
        P.decode_line(line_with(GOOD_BODY)[:-2] + b" \r\n")  # only CR / LF are stripped, not spaces
    (a,) = make_lines(1)
    f = P.Framer()
    assert f.last_error is None
    assert len(f.feed(b"x" + a)) == 1 and f.stats.bad_framing == 1 and f.stats.lines == 2  # '$' at index 1
    u = P.MicrosUnwrapper()
    for t in (2**32 - 5, 5, 2**31, 2**32 - 5, 5):  # two wraps, always forward
        u.update(t)
    assert u.wraps == 2 and u.restarts == 0
    u.update(1)
    u.update(0)  # two restarts
    assert u.restarts == 2
