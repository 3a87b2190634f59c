"""A simulated BNO055 in IMUPLUS mode, fixed to the object (pure numpy; no pybullet).

Feed it the rigid body's motion at a steady update rate (its filters are designed for that rate)::

    imu = SimImu(SimImuConfig(seed=3))
    delivered = imu.update(t, R_world_body, omega_world, accel_world_at_sensor)

`update_rows` is the same with plain floats (no numpy on the caller's side). A feeder that updates less often
than its own clock ticks (twin.sim.scene feeds every 2nd 1 kHz physics step) calls `deliver(t)` in between once
`next_delivery_time` has come, so that every sample comes out at the same tick as with an update every tick
(polls are taken at the first update at or after the poll time: exact while the update interval is <= latency).
A 500 Hz feed reads like a 1 kHz feed within the sensor's noise (gyro <= 0.05 deg/s apart on a fast turn; tests);
at 250 Hz the pre-warped bilinear gyro filter's delay drops to 6.65 ms (7.01 ms at 1 kHz, analog 7.03 ms).

`accel_world_at_sensor` is the kinematic acceleration of the sensor point (world frame); `sensor_point_motion`
computes it from the body's reference point.

Timing (each effect can be switched off):
- The host polls the fused output at `rate` (100 Hz) on its own schedule: poll k happens at t0 + k / rate (plus
  a uniform `read_jitter`); the device stamps it, t_device = poll time + device_clock_offset; it reaches the host
  `latency` later (transport: the serial line and the host's read), t_host = poll time + latency.
- Sample age: the BNO055 runs its fusion on its own 100 Hz clock and the Arduino library's MANUAL update mode
  reads whatever the last fusion cycle left in the registers, so the state of a sample is *older* than its poll
  by a random age, uniform in [0, sample_age_max) and independent per sample (default 10 ms: one fusion
  period; docs/sources.md s8). The state at poll - age is linearly interpolated between the physics updates (the
  quaternion by normalised lerp). 0 switches it off.
- Gyro low-pass: in fusion modes the BNO055's gyro runs at 32 Hz bandwidth (docs/sources.md s8). Its filter type is
  not published; it is modelled as a 2nd-order Butterworth (bilinear transform, pre-warped, at the update
  rate), whose low-frequency group delay is sqrt(2) / (2 pi f_c) = 7.0 ms at 32 Hz. The fusion integrates
  the filtered rate, so the quaternion lags too. `gyro_bandwidth = 0` switches it off.

What each field models:
- gyro: sensor-frame body rate x (1 + scale error per axis; drawn uniform within +-gyro_scale_error_max = 1 %,
  the datasheet's sensitivity tolerance, or fixed) + zero-rate offset (drawn within +-gyro_bias_max = 1 deg/s,
  or fixed) + a slow random walk of the offset (`gyro_bias_walk`; the datasheet gives a temperature
  coefficient of about 0.03 deg/s per K; 0.004 deg/s/sqrt(s) means ~0.03 deg/s after a minute, i.e. about 1 K
  of warming a minute: an assumption) + white noise of density `gyro_noise_density` (0.1 deg/s rms at 47 Hz
  bandwidth, the datasheet figure, = 0.0146 deg/s/sqrt(Hz)); the whole passes through the low-pass. With the
  low-pass off the noise is added per output sample as white over the output band (rms density * sqrt(rate/2)).
  Quantised to 1/16 deg/s. `gyro_bias` is the offset at t0; `SimImu.gyro_bias_now` the drifted one.
- quat (w, x, y, z): the *fusion's* sensor-to-world estimate in the IMUPLUS world frame (gravity aligned, the
  heading of the first sample zeroed; no magnetometer, so the heading starts at 0 wherever the object points),
  w >= 0, quantised to 2^-14. With `fusion_tau > 0` it comes from a complementary filter (Mahony-type,
  first order, time constant fusion_tau = 1 s): the filtered gyro minus the offset the fusion calibrated at
  start (the drift is not compensated) is integrated, and the estimated 'up' is pulled towards the direction of
  the measured specific force. That is a stand-in for Bosch's unpublished fusion: it mistakes the linear
  acceleration of the sensor point for tilt (steady error atan(a_h / g), reached with time constant fusion_tau)
  and lags with the gyro filter. The slow tilt error comes from the accelerometer's residual offset after the
  BNO055's own calibration (the datasheet gives +-80 mg before calibration; the residual is an ASSUMPTION:
  `accel_offset_sd` = 0.085 m/s^2 ~ 8.7 mg per axis, i.e. ~0.5 deg of tilt per horizontal axis, an
  Ornstein-Uhlenbeck process with time constant `accel_offset_tau` = 60 s (temperature), drawn from its
  stationary law at start: a bounded random walk). It also shows in the accel output. With fusion_tau = 0 the
  quaternion is the exact orientation (only quantised) and no complementary filter runs.
- accel: specific force in the sensor frame, f = R_ws^T (a - g) with g = (0, 0, -gravity) (+g up at rest, as
  the ACC_DATA registers read) + accel_offset (fixed) + the residual offset process, through the accelerometer's
  low-pass, + white noise of density accel_noise_density over accel_bandwidth, quantised to 0.01 m/s^2.
  Accelerometer low-pass: in fusion modes the BNO055's accelerometer runs at 4 g range, 62.5 Hz bandwidth
  (docs/sources.md s8); modelled like the gyro's as a 2nd-order Butterworth at accel_bandwidth (bilinear, pre-warped,
  designed for the update rate), low-frequency group delay sqrt(2) / (2 pi f_c) = 3.60 ms at 62.5 Hz
  (`SimImuConfig.accel_group_delay`). Both the accel output and the fusion's tilt correction see the filtered
  specific force (so a 2 ms contact jolt reads the same whether the sensor is fed every 1 ms or every 2 ms).
  The noise is not passed through it: it is added per output sample as white over accel_bandwidth (the filter's
  equivalent noise bandwidth is pi / (2 sqrt 2) f_c = 69.4 Hz, 5 % more in rms: not modelled).
  `accel_lowpass = False` switches the filter off. twin.estimation.estimator reads only quat and gyro, so the filter
  reaches it only through the fusion's (1 s) tilt correction; twin.estimation.mount reads accel at rest.

`SimImuConfig.ideal(**changes)` switches off every effect above except the white noise, the drawn offset and
the quantisation (the kind simulation of the first version, for analytic unit tests).
Deterministic for a seed: each effect draws from its own stream (numpy SeedSequence(seed).spawn), so turning
one effect off leaves the others' random numbers unchanged.

On a twin.sim.scene.Scene, `scene.attach_imu(SimImu(...))` returns a twin.sim.scene_imu.SceneImu: the scene feeds
the sensor and its samples are read through that Imu.

(Over 600 lines on purpose: one sensor model, of which this docstring is the specification; its configuration,
filters, fusion and sampling share the sensor's state and are read together.)
"""
from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass
from typing import Iterator, Sequence

import numpy as np

from twin.config import finite_tuple
from twin.robot.interfaces import ImuClosed, ImuSample
from twin.model.kinematics import rot_y, rot_z

STANDARD_GRAVITY = 9.80665
SEQ_MODULUS = 1 << 16
DATASHEET_GYRO_NOISE_DENSITY = math.radians(0.1) / math.sqrt(47.0)  # rad/s/sqrt(Hz): 0.1 deg/s rms at 47 Hz


# ---- rotations (pure numpy) --------------------------------------------------------------------------------
def quat_to_matrix(q: Sequence[float]) -> np.ndarray:
    """Rotation matrix of a (w, x, y, z) quaternion (normalised first)."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """(w, x, y, z) with w >= 0 of a rotation matrix (Shepperd's method)."""
    r = np.asarray(r, dtype=float)
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    i = int(np.argmax([tr, r[0, 0], r[1, 1], r[2, 2]]))
    if i == 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = np.array([0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s])
    elif i == 1:
        s = 2.0 * math.sqrt(max(1.0 + r[0, 0] - r[1, 1] - r[2, 2], 0.0))
        q = np.array([(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s])
    elif i == 2:
        s = 2.0 * math.sqrt(max(1.0 - r[0, 0] + r[1, 1] - r[2, 2], 0.0))
        q = np.array([(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s])
    else:
        s = 2.0 * math.sqrt(max(1.0 - r[0, 0] - r[1, 1] + r[2, 2], 0.0))
        q = np.array([(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def _matrix_to_quat_rows(r) -> tuple[float, float, float, float]:
    """matrix_to_quat on 3 rows of plain floats (the same branches and formulas), as a tuple."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = r
    tr = r00 + r11 + r22
    best = max(tr, r00, r11, r22)  # np.argmax: the first of equal maxima
    if tr == best:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    elif r00 == best:
        s = 2.0 * math.sqrt(max(1.0 + r00 - r11 - r22, 0.0))
        q = ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    elif r11 == best:
        s = 2.0 * math.sqrt(max(1.0 - r00 + r11 - r22, 0.0))
        q = ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    else:
        s = 2.0 * math.sqrt(max(1.0 - r00 - r11 + r22, 0.0))
        q = ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[0] < 0:
        n = -n
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def heading(r: np.ndarray) -> float:
    """Yaw (ZYX) of a rotation: the heading of its x axis; falls back to the y axis when x is vertical."""
    r = np.asarray(r, dtype=float)
    if math.hypot(r[0, 0], r[1, 0]) > 1e-6:
        return math.atan2(r[1, 0], r[0, 0])
    return math.atan2(-r[0, 1], r[1, 1])


def sensor_point_motion(p_ref_acc, R_world_body, omega_world, alpha_world, r_body) -> np.ndarray:
    """Acceleration of the body point at `r_body` (body frame, from the reference point), world frame:
    a = a_ref + alpha x r + omega x (omega x r), r = R r_body."""
    r = np.asarray(R_world_body, dtype=float) @ np.asarray(r_body, dtype=float)
    w = np.asarray(omega_world, dtype=float)
    return np.asarray(p_ref_acc, dtype=float) + np.cross(alpha_world, r) + np.cross(w, np.cross(w, r))


def _qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def _qexp(vx, vy, vz):
    """Unit quaternion of the rotation vector v."""
    a = math.sqrt(vx * vx + vy * vy + vz * vz)
    if a < 1e-12:
        return (1.0, 0.5 * vx, 0.5 * vy, 0.5 * vz)
    s = math.sin(0.5 * a) / a
    return (math.cos(0.5 * a), s * vx, s * vy, s * vz)


def butterworth2(cutoff: float, dt: float, name: str = "gyro_bandwidth") -> tuple[float, float, float, float, float]:
    """(b0, b1, b2, a1, a2) of a 2nd-order Butterworth low-pass at sampling interval dt (bilinear, pre-warped).
    `name` is the parameter named in the error when the cutoff is not below the Nyquist frequency."""
    if not (0 < cutoff < 0.5 / dt):
        raise ValueError(f"{name} {cutoff} Hz must be below the update rate's Nyquist {0.5 / dt:.6g} Hz")
    k = math.tan(math.pi * cutoff * dt)
    r2 = math.sqrt(2.0)
    n = 1.0 / (1.0 + r2 * k + k * k)
    b0 = k * k * n
    return b0, 2 * b0, b0, 2 * (k * k - 1) * n, (1 - r2 * k + k * k) * n


class _LowPass2:
    """The 2nd-order Butterworth of `butterworth2` on 3 axes (direct form II transposed, plain floats). It starts
    in steady state with its first input and is re-designed when the update interval changes (designed for the
    feed rate)."""

    def __init__(self, cutoff: float, name: str):
        self.cutoff, self.name = cutoff, name
        self._y = None  # output
        self._z = None  # state
        self._dt = None  # design interval
        self._coef = None

    def step(self, x: list, dt: float) -> list:
        if self._y is None or dt <= 0:
            if self._y is None:
                self._y = list(x)
            return self._y
        if self._dt is None or abs(dt - self._dt) > 1e-9 * dt:
            self._coef = butterworth2(self.cutoff, dt, self.name)
            self._dt = dt
        b0, b1, b2, a1, a2 = self._coef
        if self._z is None:  # steady state at the held output
            z2 = [(b2 - a2) * v for v in self._y]
            self._z = ([(b1 - a1) * v + u for v, u in zip(self._y, z2)], z2)
        (p0, p1, p2), (q0, q1, q2) = self._z
        x0, x1, x2 = x
        y = [b0 * x0 + p0, b0 * x1 + p1, b0 * x2 + p2]
        y0, y1, y2 = y
        self._z = ([b1 * x0 - a1 * y0 + q0, b1 * x1 - a1 * y1 + q1, b1 * x2 - a1 * y2 + q2],
                   [b2 * x0 - a2 * y0, b2 * x1 - a2 * y1, b2 * x2 - a2 * y2])
        self._y = y
        return y


class _Normals:
    """Standard normal 3-vectors drawn in blocks from one generator (same numbers as one draw at a time)."""

    def __init__(self, rng: np.random.Generator, block: int = 512):
        self._rng, self._block = rng, block
        self._buf: list = []
        self._i = 0

    def next(self) -> list[float]:
        if self._i >= len(self._buf):
            self._buf = self._rng.standard_normal((self._block, 3)).tolist()
            self._i = 0
        v = self._buf[self._i]
        self._i += 1
        return v


# ---- configuration -----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SimImuConfig:
    """Parameters of the simulated BNO055. SI units and radians. Defaults: a realistic BNO055 (module doc)."""

    rate: float = 100.0  # output data rate = host polling rate, Hz
    mount_quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)  # sensor-in-body rotation (w, x, y, z)
    mount_position: tuple[float, float, float] = (0.0, 0.0, 0.0)  # sensor origin, body frame, m
    # timing
    latency: float = 0.005  # s, transport: t_host = poll time + latency (a 50-byte line at 115200 baud ~4.3 ms)
    sample_age_max: float = 0.010  # s, state age uniform in [0, sample_age_max) per sample; 0: off
    read_jitter: float = 0.0  # s, each poll late by uniform [0, read_jitter) (micros()-scheduled firmware: ~0)
    device_clock_offset: float = 0.0  # s, t_device = poll time + device_clock_offset
    # gyro
    gyro_bandwidth: float = 32.0  # Hz, 2nd-order Butterworth low-pass at the update rate; 0: off
    gyro_noise_density: float = DATASHEET_GYRO_NOISE_DENSITY  # rad/s/sqrt(Hz)
    gyro_bias: tuple[float, float, float] | None = None  # zero-rate offset at start, rad/s; None: drawn per seed
    gyro_bias_max: float = math.radians(1.0)  # bound of the drawn offset (uniform), rad/s
    gyro_bias_walk: float = math.radians(0.004)  # rad/s/sqrt(s), offset drift (temperature); 0: off
    gyro_scale_error: tuple[float, float, float] | None = None  # per axis (0.01 = +1 %); None: drawn per seed
    gyro_scale_error_max: float = 0.01  # bound of the drawn scale errors (uniform)
    # fusion
    fusion_tau: float = 1.0  # s, complementary-filter time constant; 0: the quaternion is the exact orientation
    accel_offset_sd: float = 0.085  # m/s^2 per axis, residual accel offset (OU process); 0: off
    accel_offset_tau: float = 60.0  # s, its correlation time
    # accelerometer
    accel_noise_density: float = 150e-6 * STANDARD_GRAVITY  # m/s^2/sqrt(Hz) (150 ug/sqrt(Hz))
    accel_bandwidth: float = 62.5  # Hz: rms per sample = density * sqrt(bandwidth); the low-pass' cutoff
    accel_lowpass: bool = True  # 2nd-order Butterworth at accel_bandwidth on the specific force; False: off
    accel_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s^2, sensor frame, fixed
    # output
    quantize: bool = True
    quat_lsb: float = 2.0**-14
    gyro_lsb: float = math.radians(1.0 / 16.0)  # 1/16 deg/s
    accel_lsb: float = 0.01  # m/s^2
    gravity: float = 9.81  # m/s^2, g = (0, 0, -gravity)
    calib: int = 0xFC  # CALIB_STAT: sys 3, gyro 3, accel 3, mag 0 (no magnetometer in IMUPLUS)
    seed: int = 0
    buffer: int = 4096  # samples kept for read(); older ones are dropped (counted)

    def __post_init__(self):
        for name in ("rate", "gravity", "accel_offset_tau"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        for name in ("gyro_noise_density", "gyro_bias_max", "accel_noise_density", "accel_bandwidth", "latency",
                     "quat_lsb", "gyro_lsb", "accel_lsb", "sample_age_max", "read_jitter", "gyro_bandwidth",
                     "gyro_bias_walk", "gyro_scale_error_max", "fusion_tau", "accel_offset_sd"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a non-negative number, got {v!r}")
        period = 1.0 / self.rate
        if self.sample_age_max > period * (1 + 1e-9):
            raise ValueError(f"sample_age_max ({self.sample_age_max} s) must not exceed one output period ({period} s)")
        if self.read_jitter >= period:
            raise ValueError(f"read_jitter ({self.read_jitter} s) must be shorter than one output period ({period} s)")
        if self.gyro_scale_error_max >= 0.5:
            raise ValueError(f"gyro_scale_error_max must be below 0.5, got {self.gyro_scale_error_max!r}")
        if not isinstance(self.accel_lowpass, bool):
            raise ValueError(f"accel_lowpass must be true or false, got {self.accel_lowpass!r}")
        if self.accel_lowpass and self.accel_bandwidth <= 0:
            raise ValueError(
                f"accel_bandwidth must be positive while accel_lowpass is on, got {self.accel_bandwidth!r}")
        if not math.isfinite(self.device_clock_offset):
            raise ValueError(f"device_clock_offset must be finite, got {self.device_clock_offset!r}")
        q = finite_tuple(self.mount_quat, 4, "mount_quat")
        if abs(math.sqrt(sum(x * x for x in q)) - 1.0) > 1e-6:
            raise ValueError(f"mount_quat must be a unit quaternion (w, x, y, z), got {self.mount_quat!r}")
        finite_tuple(self.mount_position, 3, "mount_position")
        finite_tuple(self.accel_offset, 3, "accel_offset")
        if self.gyro_bias is not None:
            finite_tuple(self.gyro_bias, 3, "gyro_bias")
        if self.gyro_scale_error is not None:
            s = finite_tuple(self.gyro_scale_error, 3, "gyro_scale_error")
            if any(abs(x) >= 0.5 for x in s):
                raise ValueError(f"gyro_scale_error must be within +-0.5 per axis, got {self.gyro_scale_error!r}")
        if not (isinstance(self.calib, int) and 0 <= self.calib <= 255):
            raise ValueError(f"calib must be an integer 0..255, got {self.calib!r}")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        if not (isinstance(self.buffer, int) and self.buffer > 0):
            raise ValueError(f"buffer must be a positive integer, got {self.buffer!r}")

    @classmethod
    def ideal(cls, **changes) -> "SimImuConfig":
        """No sample age, no gyro or accel filter, exact orientation, no scale error, no drift, no residual accel offset
        (white noise, the drawn zero-rate offset and quantisation stay; `changes` override anything)."""
        base = dict(sample_age_max=0.0, gyro_bandwidth=0.0, accel_lowpass=False, fusion_tau=0.0, accel_offset_sd=0.0,
                    gyro_bias_walk=0.0, gyro_scale_error=(0.0, 0.0, 0.0))
        base.update(changes)
        return cls(**base)

    def with_(self, **changes) -> "SimImuConfig":
        return dataclasses.replace(self, **changes)

    @staticmethod
    def mount_from_matrix(r_body_sensor) -> tuple[float, float, float, float]:
        """mount_quat from a sensor-in-body rotation matrix (columns: sensor axes in the body frame)."""
        r = np.asarray(r_body_sensor, dtype=float)
        if r.shape != (3, 3) or not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
            raise ValueError("mount rotation must be a proper 3x3 rotation matrix")
        return tuple(float(x) for x in matrix_to_quat(r))  # type: ignore[return-value]

    @property
    def accel_noise_rms(self) -> float:
        return self.accel_noise_density * math.sqrt(self.accel_bandwidth)

    @property
    def gyro_noise_rms(self) -> float:
        """rms of the gyro noise in one output sample, rad/s (before quantisation): density * sqrt(band), band =
        the low-pass's equivalent noise bandwidth (pi / (2 sqrt 2) f_c for a 2nd-order Butterworth) or, with the
        low-pass off, the output Nyquist band rate / 2."""
        if self.gyro_bandwidth > 0:
            return self.gyro_noise_density * math.sqrt(math.pi / (2 * math.sqrt(2)) * self.gyro_bandwidth)
        return self.gyro_noise_density * math.sqrt(0.5 * self.rate)

    @property
    def gyro_group_delay(self) -> float:
        """Low-frequency group delay of the gyro low-pass, s (sqrt(2) / (2 pi f_c); 0 when off)."""
        return math.sqrt(2.0) / (2 * math.pi * self.gyro_bandwidth) if self.gyro_bandwidth > 0 else 0.0

    @property
    def accel_group_delay(self) -> float:
        """Low-frequency group delay of the accelerometer low-pass, s (sqrt(2) / (2 pi accel_bandwidth) = 3.60 ms
        at 62.5 Hz; 0 when off)."""
        return math.sqrt(2.0) / (2 * math.pi * self.accel_bandwidth) if self.accel_lowpass else 0.0

    @property
    def mean_state_delay(self) -> float:
        """Mean age of a sample's state relative to its poll time t_device: mean sample age + gyro group delay."""
        return 0.5 * self.sample_age_max + self.gyro_group_delay


# ---- the sensor --------------------------------------------------------------------------------------------
class SimImu:
    """Simulated IMU; implements twin.robot.interfaces.Imu (read() never blocks: time moves only with update()).
    Fed by a Scene, it is read through the SceneImu that Scene.attach_imu returns (twin.sim.scene_imu)."""

    def __init__(self, config: SimImuConfig | None = None):
        self.config = cfg = config or SimImuConfig()
        ss = np.random.SeedSequence(cfg.seed)
        (r_bias, r_scale, r_gnoise, r_anoise, r_age, r_jit, r_walk, r_aoff) = (
            np.random.default_rng(s) for s in ss.spawn(8))
        if cfg.gyro_bias is None:
            self.gyro_bias = r_bias.uniform(-cfg.gyro_bias_max, cfg.gyro_bias_max, 3)
        else:
            self.gyro_bias = np.array(cfg.gyro_bias, dtype=float)
        if cfg.gyro_scale_error is None:
            self.gyro_scale_error = r_scale.uniform(-cfg.gyro_scale_error_max, cfg.gyro_scale_error_max, 3)
        else:
            self.gyro_scale_error = np.array(cfg.gyro_scale_error, dtype=float)
        self._gnoise, self._anoise, self._walk, self._aoff = (_Normals(r) for r in (r_gnoise, r_anoise, r_walk, r_aoff))
        self._age_rng, self._jit_rng = r_age, r_jit
        self.accel_offset = np.array(cfg.accel_offset, dtype=float)
        self._aoff_fixed = self.accel_offset.tolist()
        self._ares = [v * cfg.accel_offset_sd for v in self._aoff.next()]  # stationary start
        self._drift = [0.0, 0.0, 0.0]
        self._b0 = self.gyro_bias.tolist()
        self._scale = (1.0 + self.gyro_scale_error).tolist()
        self.r_body_sensor = quat_to_matrix(cfg.mount_quat)
        self._rbs = None if tuple(cfg.mount_quat) == (1.0, 0.0, 0.0, 0.0) else self.r_body_sensor.tolist()
        self.period = 1.0 / cfg.rate
        self._k = 0  # index of the next poll
        self._next_read: float | None = None
        self._t0: float | None = None
        self._heading_frame: np.ndarray | None = None  # Rz(-psi0)
        self._heading_q: tuple[float, float] | None = None  # (cos, sin) of -psi0 / 2
        self._hist: deque = deque()  # (t, quat_f (w,x,y,z) sensor-to-world, gyro_f (3,), specific force (3,))
        self._keep = cfg.sample_age_max + self.period
        self._gyro_lp = _LowPass2(cfg.gyro_bandwidth, "gyro_bandwidth") if cfg.gyro_bandwidth > 0 else None
        self._accel_lp = _LowPass2(cfg.accel_bandwidth, "accel_bandwidth") if cfg.accel_lowpass else None
        self._qf = None  # fusion quaternion, tuple
        self._wf_prev = None
        self._pending: deque[ImuSample] = deque()
        self._ready: deque[ImuSample] = deque()
        self.overflowed = 0
        self.emitted = 0
        self._closed = False
        self._last_t: float | None = None

    @property
    def gyro_bias_now(self) -> np.ndarray:
        """The zero-rate offset at the last update (start offset + temperature drift), rad/s."""
        return self.gyro_bias + np.array(self._drift)

    @property
    def bias_drift(self) -> np.ndarray:
        return np.array(self._drift)

    @property
    def accel_residual(self) -> np.ndarray:
        """The accelerometer's residual offset at the last update, sensor frame, m/s^2."""
        return np.array(self._ares)

    # -- helpers
    def _fusion(self, q_true, w_f: list, f_s: list, dt: float):
        """Complementary filter step: integrate the filtered gyro minus the start offset, pull 'up' towards f."""
        cfg = self.config
        if self._qf is None:
            self._qf = q_true  # converged at rest before the run
            self._wf_prev = w_f
            return self._qf
        if dt <= 0:
            return self._qf
        w, x, y, z = self._qf
        ux, uy, uz = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)  # 'up', sensor frame
        fx, fy, fz = f_s
        n = math.sqrt(fx * fx + fy * fy + fz * fz)
        k = 1.0 / (cfg.fusion_tau * n) if n > 1e-9 else 0.0
        fx, fy, fz = fx * k, fy * k, fz * k
        cx, cy, cz = fy * uz - fz * uy, fz * ux - fx * uz, fx * uy - fy * ux  # (f/|f| x u) / tau
        b, wp = self._b0, self._wf_prev
        self._wf_prev = w_f
        vx = (0.5 * (w_f[0] + wp[0]) - b[0] + cx) * dt
        vy = (0.5 * (w_f[1] + wp[1]) - b[1] + cy) * dt
        vz = (0.5 * (w_f[2] + wp[2]) - b[2] + cz) * dt
        q = _qmul(self._qf, _qexp(vx, vy, vz))
        nq = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        self._qf = (q[0] / nq, q[1] / nq, q[2] / nq, q[3] / nq)
        return self._qf

    def _state_at(self, tau: float):
        """History state (quat, gyro, specific force) at time tau (linear interpolation; held at the ends)."""
        h = self._hist
        if tau <= h[0][0]:
            e = h[0]
            return e[1], e[2], e[3]
        for i in range(len(h) - 1, -1, -1):
            if h[i][0] <= tau:
                break
        a = h[i]
        if i == len(h) - 1 or tau == a[0]:
            return a[1], a[2], a[3]
        b = h[i + 1]
        s = (tau - a[0]) / (b[0] - a[0])
        qa, qb = a[1], b[1]
        if sum(p * r for p, r in zip(qa, qb)) < 0:
            qb = tuple(-v for v in qb)
        lerp = lambda u, v: [(1 - s) * p + s * r for p, r in zip(u, v)]  # noqa: E731
        return lerp(qa, qb), lerp(a[2], b[2]), lerp(a[3], b[3])

    def _sample(self, t_read: float, tau: float) -> ImuSample:
        cfg = self.config
        qf, gyro, f = self._state_at(tau)
        w, x, y, z = qf
        nq = math.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w / nq, x / nq, y / nq, z / nq
        if self._heading_q is None:  # IMUPLUS: the first sample's heading is zero
            h = -heading(quat_to_matrix((w, x, y, z)))
            self._heading_frame = rot_z(h)
            self._heading_q = (math.cos(0.5 * h), math.sin(0.5 * h))
        hc, hs = self._heading_q  # Rz(h) R_ws as quaternions: (hc, 0, 0, hs) * (w, x, y, z)
        q = [hc * w - hs * z, hc * x - hs * y, hc * y + hs * x, hc * z + hs * w]
        if q[0] < 0:
            q = [-v for v in q]
        gyro = list(gyro)
        if cfg.gyro_bandwidth <= 0:
            k = cfg.gyro_noise_rms
            gyro = [g + k * n for g, n in zip(gyro, self._gnoise.next())]
        k = cfg.accel_noise_rms
        accel = [a + k * n for a, n in zip(f, self._anoise.next())]
        if cfg.quantize:  # round half to even, as np.round
            for v, lsb in ((q, cfg.quat_lsb), (gyro, cfg.gyro_lsb), (accel, cfg.accel_lsb)):
                if lsb > 0:
                    v[:] = [round(e / lsb) * lsb for e in v]
        seq = self.emitted % SEQ_MODULUS
        self.emitted += 1
        return ImuSample(
            seq=seq,
            t_device=t_read + cfg.device_clock_offset,
            t_host=t_read + cfg.latency,
            quat=tuple(q),  # type: ignore[arg-type]
            gyro=tuple(gyro),  # type: ignore[arg-type]
            accel=tuple(accel),  # type: ignore[arg-type]
            calib=cfg.calib,
        )

    def _schedule(self) -> None:
        cfg = self.config
        jit = self._jit_rng.uniform(0.0, cfg.read_jitter) if cfg.read_jitter > 0 else 0.0
        self._next_read = self._t0 + self._k * self.period + jit
        self._next_age = self._age_rng.uniform(0.0, cfg.sample_age_max) if cfg.sample_age_max > 0 else 0.0

    # -- feeding
    def update(self, t: float, R_world_body, omega_world, accel_world_at_sensor) -> list[ImuSample]:
        """Advance to physics time `t` with the body's state; returns the samples delivered by time t."""
        if self._closed:
            raise ImuClosed("SimImu is closed")
        if not math.isfinite(t):
            raise ValueError(f"t must be finite, got {t!r}")
        if self._last_t is not None and t < self._last_t:
            raise ValueError(f"t must not go backwards ({t} after {self._last_t})")
        r = np.asarray(R_world_body, dtype=float)
        w = np.asarray(omega_world, dtype=float)
        a = np.asarray(accel_world_at_sensor, dtype=float)
        if r.shape != (3, 3) or w.shape != (3,) or a.shape != (3,):
            raise ValueError("R_world_body must be 3x3, omega_world and accel_world_at_sensor 3-vectors")
        if not math.isfinite(float(r.sum()) + float(w.sum()) + float(a.sum())):
            raise ValueError("non-finite state given to SimImu.update")
        return self._advance(t, r.tolist(), w.tolist(), a.tolist())

    def update_rows(self, t: float, r_rows, omega, accel) -> list[ImuSample]:
        """`update` for a caller that already holds plain floats (twin.sim.scene feeds this way every few physics
        steps): R_world_body as 3 rows of 3 floats, omega_world and accel_world_at_sensor as 3 floats each.
        Same result as `update` for the same numbers; checks the time order and finiteness, not the shapes."""
        if self._closed:
            raise ImuClosed("SimImu is closed")
        if self._last_t is not None and t < self._last_t:
            raise ValueError(f"t must not go backwards ({t} after {self._last_t})")
        (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = r_rows
        if not math.isfinite(t + a0 + a1 + a2 + b0 + b1 + b2 + c0 + c1 + c2 + omega[0] + omega[1] + omega[2]
                             + accel[0] + accel[1] + accel[2]):
            raise ValueError("non-finite time or state given to SimImu.update_rows")
        return self._advance(t, r_rows, omega, accel)

    @property
    def next_delivery_time(self) -> float:
        """t_host of the oldest sample taken but not yet delivered (inf if none). A feeder that updates less
        often than every physics step calls `deliver(t)` once t reaches it, so that samples come out at the
        same physics step as with an update every step."""
        return self._pending[0].t_host if self._pending else math.inf

    def deliver(self, t: float) -> list[ImuSample]:
        """Hand out the samples already taken whose t_host <= t, without advancing the sensor (no new state).
        A poll is taken at the first update at or after its poll time, so with updates at most `latency`
        apart every sample is taken before its t_host and delivered exactly when it is due."""
        if self._closed:
            raise ImuClosed("SimImu is closed")
        if self._last_t is not None and t < self._last_t:
            raise ValueError(f"t must not go backwards ({t} after {self._last_t})")
        return self._deliver(t)

    def _deliver(self, t: float) -> list[ImuSample]:
        eps = 1e-9 * max(1.0, abs(t))
        out: list[ImuSample] = []
        while self._pending and self._pending[0].t_host <= t + eps:
            s = self._pending.popleft()
            out.append(s)
            if len(self._ready) >= self.config.buffer:
                self._ready.popleft()
                self.overflowed += 1
            self._ready.append(s)
        return out

    def _advance(self, t: float, r, w, a) -> list[ImuSample]:
        """The sensor physics at update time t (plain floats: numpy is slow on 3-vectors). r: R_world_body rows,
        w: omega_world, a: accel_world_at_sensor."""
        cfg = self.config
        dt = 0.0 if self._last_t is None else t - self._last_t
        self._last_t = t
        if self._t0 is None:
            self._t0 = t
            self._schedule()
        m = self._rbs
        if m is None:  # identity mount: R_ws = R_wb (what r @ I gives, exactly)
            rs = r
        else:
            rs = [[r[i][0] * m[0][j] + r[i][1] * m[1][j] + r[i][2] * m[2][j] for j in range(3)] for i in range(3)]
        wx, wy, wz = w
        ax, ay, az = a
        az += cfg.gravity
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rs  # w_s = R_ws^T w (unrolled: ~2x faster)
        ws0, ws1, ws2 = r00 * wx + r10 * wy + r20 * wz, r01 * wx + r11 * wy + r21 * wz, r02 * wx + r12 * wy + r22 * wz
        fs0, fs1, fs2 = r00 * ax + r10 * ay + r20 * az, r01 * ax + r11 * ay + r21 * az, r02 * ax + r12 * ay + r22 * az
        if dt > 0:
            if cfg.gyro_bias_walk > 0:
                k = cfg.gyro_bias_walk * math.sqrt(dt)
                n0, n1, n2 = self._walk.next()
                d = self._drift
                self._drift = [d[0] + k * n0, d[1] + k * n1, d[2] + k * n2]
            if cfg.accel_offset_sd > 0:
                e = math.exp(-dt / cfg.accel_offset_tau)
                k = cfg.accel_offset_sd * math.sqrt(max(1.0 - e * e, 0.0))
                n0, n1, n2 = self._aoff.next()
                v = self._ares
                self._ares = [e * v[0] + k * n0, e * v[1] + k * n1, e * v[2] + k * n2]
        off, res = self._aoff_fixed, self._ares
        f_s = [fs0 + off[0] + res[0], fs1 + off[1] + res[1], fs2 + off[2] + res[2]]
        if self._accel_lp is not None:  # the accelerometer's own low-pass: output and fusion see the filtered f
            f_s = self._accel_lp.step(f_s, dt)
        sc, b0, dr = self._scale, self._b0, self._drift
        raw = [sc[0] * ws0 + b0[0] + dr[0], sc[1] * ws1 + b0[1] + dr[1], sc[2] * ws2 + b0[2] + dr[2]]
        if cfg.gyro_bandwidth > 0:
            if dt > 0:
                k = cfg.gyro_noise_density * math.sqrt(0.5 / dt)
                n0, n1, n2 = self._gnoise.next()
                raw = [raw[0] + k * n0, raw[1] + k * n1, raw[2] + k * n2]
            g_f = self._gyro_lp.step(raw, dt)
        else:
            g_f = raw
        if cfg.fusion_tau <= 0 or self._qf is None:
            q_f = _matrix_to_quat_rows(rs)
            if cfg.fusion_tau > 0:
                q_f = self._fusion(q_f, g_f, f_s, dt)
        else:
            q_f = self._fusion(None, g_f, f_s, dt)
        hist = self._hist
        hist.append((t, q_f, g_f, f_s))
        while len(hist) > 2 and hist[1][0] <= t - self._keep:
            hist.popleft()
        eps = 1e-9 * max(1.0, abs(t))
        while self._next_read <= t + eps:
            self._pending.append(self._sample(self._next_read, self._next_read - self._next_age))
            self._k += 1
            self._schedule()
        return self._deliver(t)

    def sample_times(self, n: int) -> list[float]:
        """The next n nominal poll times (after the first update; read_jitter not included)."""
        if self._t0 is None:
            raise ValueError("no update yet")
        return [self._t0 + (self._k + i) * self.period for i in range(n)]

    # -- twin.robot.interfaces.Imu
    def read(self, timeout: float | None = None) -> ImuSample | None:
        """The oldest delivered sample, or None (never waits: time moves only with update()); ImuClosed after
        close()."""
        if self._closed:
            raise ImuClosed("SimImu is closed")
        return self._ready.popleft() if self._ready else None

    def samples(self) -> Iterator[ImuSample]:
        while self._ready:
            yield self._ready.popleft()

    def close(self) -> None:
        self._closed = True
        self._ready.clear()
        self._pending.clear()


__all__ = [
    "SimImu", "SimImuConfig", "butterworth2", "heading", "matrix_to_quat", "quat_to_matrix", "rot_y", "rot_z",
    "sensor_point_motion", "STANDARD_GRAVITY", "DATASHEET_GYRO_NOISE_DENSITY",
]
