"""The controller's servoj law, one model for every backend: `ServoConfig` + `ServoJ`.

A UR controller does not move the joints to a servoj target at once: it turns the stream of targets into a
joint setpoint (RTDE `target_q`) through its servo law, and the joint servos follow that setpoint. Both of the
project's robot backends run this module for it, so the same servo_j stream gives the same setpoint sequence on
either of them:

* bridge.pybullet_backend.PyBulletRobot (the twin): `servo_j` stores the target, every `sync()` calls
  `ServoJ.update` and hands the setpoint to the simulated arm's own joint servo;
* bridge.rtde.emulator.UrEmulator (the emulated controller behind RtdeRobot): its MotionGenerator runs the
  same `ServoJ` in servoj mode, one update per controller period.

An approximation of UR's law, not UR's law. UR does not publish the servo law; what it says (the servoj article
on universal-robots.com and the URScript manual): `gain` "works the same way as the P-term of a PID controller";
`lookahead_time` "is used to project the current position forward in time with the current velocity; a low
value gives fast reaction, a high value prevents overshoot"; ranges 0.03-0.2 s and 100-2000. Read literally as a
velocity command, qd = gain (q_target - q - lookahead_time qd) is a first-order lag of time constant

    L = lookahead_time + 1/gain                     (the servo lag, s; 0.1 s / 300: L = 0.1033 s)

A first-order lag steps the joint velocity, which a UR does not do, so each joint here is a critically damped
second-order filter with the same lag, discretised exactly for the period T (a double pole at z = p):

    a  = kp (q_target - q) - kd qd,     qd' = qd + T a,     q' = q + T qd'
    kp = (1 - p)^2 / T^2,   kd = (1 - p^2) / T,   p = L / (L + 2 T)

* a step is approached monotonically: e_k = e_0 p^k (1 + k (1 - p)), no overshoot;
* a ramp at speed V is followed with a steady lag of exactly V L (the setpoint at the end of a period against
  the target sent for it); L -> 0 would reach each target within its period;
* the filter's impulse response is non-negative with unit sum, so the setpoint never moves faster than the
  stream did (in the linear regime).

Then the limits, in this order: acceleration clipped to `accel_max` (40 rad/s^2 by default: the largest joint
acceleration ur_rtde lets a client ask for -- an assumption, UR does not publish the controller's); speed clipped
to `speed_caps` (the UR10 joint maxima); and the speed *towards* the target clipped to what can still brake to
rest at the target with `accel_max`, period by period, so saturation adds no overshoot either (a fixed target
is never passed, to rounding). A moving target can be passed when it reverses faster than the acceleration cap
can follow. The `t`, `a`, `v` arguments of servoj are not modelled (UR: `a`, `v` unused in this version).

Stops (stopj, a program stop, the host's stop()): `ServoJ.brake(decel)` ramps every joint's speed to zero at
`decel` rad/s^2 (qd' = qd - clip(qd, +-decel T), q' = q + T qd') and then holds. A protective stop in the
backends is not a ramp: they hold the actual joint position at once (`ServoJ.reset(actual_q)`).

Pure: numpy only, no pybullet, no bridge. SI units and radians.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from twin.config import load_toml
from twin.model.ur10 import UR10
from twin.robot.interfaces import CB3_PERIOD

#: servoj parameter ranges the controller accepts (URScript manual)
LOOKAHEAD_RANGE = (0.03, 0.2)  # s
GAIN_RANGE = (100.0, 2000.0)
#: joint acceleration cap of the modelled servoj, rad/s^2 (an assumption: see the module docstring)
SERVO_ACCEL_MAX = 40.0
#: rad: "at the target" (rounding), where the speed towards the target must come to zero from both sides
_AT_TARGET = 1e-12


def _is_number(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def check_servo_parameters(lookahead_time: float, gain: float) -> None:
    """ValueError naming the parameter unless lookahead_time is in [0.03, 0.2] s and gain in [100, 2000]."""
    lo, hi = LOOKAHEAD_RANGE
    if not (_is_number(lookahead_time) and lo <= lookahead_time <= hi):
        raise ValueError(f"lookahead_time must be in [{lo}, {hi}] s, got {lookahead_time!r}")
    lo, hi = GAIN_RANGE
    if not (_is_number(gain) and lo <= gain <= hi):
        raise ValueError(f"gain must be in [{lo}, {hi}], got {gain!r}")


def _positive(name: str, v) -> float:
    if not (_is_number(v) and math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a positive finite number, got {v!r}")
    return float(v)


def servo_lag(lookahead_time: float, gain: float) -> float:
    """L = lookahead_time + 1/gain, s: the steady lag behind a ramp is V L."""
    check_servo_parameters(lookahead_time, gain)
    return float(lookahead_time) + 1.0 / float(gain)


def servo_pole(lag: float, period: float) -> float:
    """The filter's double pole p = L / (L + 2 T)."""
    return lag / (lag + 2.0 * period)


@dataclass(frozen=True)
class ServoConfig:
    """Parameters of the modelled servoj. Times in s, speeds in rad/s, accelerations in rad/s^2.

    `lookahead_time` and `gain` are the initial servoj parameters (every servoj call may change them, as on the
    robot: `ServoJ.set_parameters`); `period` is the controller period the filter is discretised for (0.008 s
    CB3, 0.002 s e-Series); `speed_caps` has one entry per joint (and sets the number of joints).
    """

    lookahead_time: float = 0.1
    gain: float = 300.0
    period: float = CB3_PERIOD
    speed_caps: tuple[float, ...] = UR10.qd_max  # the UR10's joint speed maxima, rad/s
    accel_max: float = SERVO_ACCEL_MAX

    def __post_init__(self):
        check_servo_parameters(self.lookahead_time, self.gain)
        _positive("period", self.period)
        _positive("accel_max", self.accel_max)
        try:
            caps = tuple(self.speed_caps)
        except TypeError:
            caps = ()
        if not (len(caps) >= 1 and all(_is_number(c) and math.isfinite(c) and c > 0 for c in caps)):
            raise ValueError(f"speed_caps must be one positive finite speed (rad/s) per joint, got {self.speed_caps!r}")
        object.__setattr__(self, "speed_caps", tuple(float(c) for c in caps))

    @property
    def n_joints(self) -> int:
        return len(self.speed_caps)

    @property
    def lag(self) -> float:
        """L = lookahead_time + 1/gain, s."""
        return float(self.lookahead_time) + 1.0 / float(self.gain)

    @property
    def pole(self) -> float:
        return servo_pole(self.lag, self.period)

    @staticmethod
    def from_toml(path: str | Path, table: str | None = "servo") -> "ServoConfig":
        """Load from a TOML file's [servo] table (or the whole file with table=None)."""
        return load_toml(ServoConfig, path, table=table)


def _v_stop(d: np.ndarray, accel: float, dt: float) -> np.ndarray:
    """The fastest speed towards a target `d` >= 0 away from which braking at `accel`, period by period
    (q' = q + dt v'), still stops at or before it.

    Speeds v, v - a dt, ... (m + 1 positive ones, m = ceil(v / (a dt)) - 1) cover D(v) = dt ((m + 1) v -
    a dt m (m + 1) / 2); this is D^-1(d), piecewise linear in d. v <= v_stop(d) now implies v - a dt <=
    v_stop(d - dt v) after the period, so the acceleration cap can always keep it."""
    m = np.floor(0.5 * (np.sqrt(1.0 + 8.0 * d / (accel * dt * dt)) - 1.0))
    return d / (dt * (m + 1.0)) + 0.5 * accel * dt * m


def _v_stop_float(d: float, accel: float, dt: float) -> float:
    """_v_stop for one joint, in plain floats (the same operations in the same order)."""
    m = float(math.floor(0.5 * (math.sqrt(1.0 + 8.0 * d / (accel * dt * dt)) - 1.0)))
    return d / (dt * (m + 1.0)) + 0.5 * accel * dt * m


class ServoJ:
    """The servoj setpoint generator of every joint (state: setpoint q, speed qd, acceleration qdd).

        servo = ServoJ(ServoConfig(period=0.008), q0)
        q_set = servo.update(q_target)          # one period of servoj towards q_target (the setpoint)
        q_set = servo.brake(4.0)                # one period of a stop ramp at 4 rad/s^2
        servo.reset(q)                          # at rest at q (e.g. the actual joints after a protective stop)

    `q`, `qd`, `qdd` are the state (numpy arrays, one entry per joint): `q` is what the controller reports as
    target_q, `qd` as target_qd. They may be assigned (the emulator's other motion modes share them).
    """

    def __init__(self, config: ServoConfig | None = None, q0: Sequence[float] | None = None):
        self.config = config or ServoConfig()
        n = self.config.n_joints
        self._caps = np.asarray(self.config.speed_caps, dtype=float)
        self.q = np.zeros(n) if q0 is None else self._vector("q0", q0)
        self.qd = np.zeros(n)
        self.qdd = np.zeros(n)
        self.updates = 0
        self._coef_key: tuple[float, float] | None = None
        self.set_parameters(self.config.lookahead_time, self.config.gain)

    # ---- parameters ---------------------------------------------------------------------------------------
    def set_parameters(self, lookahead_time: float, gain: float) -> None:
        """The servoj parameters from now on (ValueError outside the controller's ranges); the state is kept."""
        check_servo_parameters(lookahead_time, gain)
        self.lookahead_time = float(lookahead_time)
        self.gain = float(gain)
        self.lag = self.lookahead_time + 1.0 / self.gain
        self._coef_key = None

    @property
    def params(self) -> tuple[float, float]:
        """(lookahead_time, gain) in use."""
        return self.lookahead_time, self.gain

    def pole(self, dt: float | None = None) -> float:
        return servo_pole(self.lag, self.config.period if dt is None else dt)

    def _coefficients(self, dt: float) -> tuple[float, float]:
        key = (self.lag, dt)
        if self._coef_key != key:
            p = servo_pole(self.lag, dt)
            self._kp = (1.0 - p) ** 2 / (dt * dt)
            self._kd = (1.0 - p * p) / dt
            self._coef_key = key
        return self._kp, self._kd

    # ---- state --------------------------------------------------------------------------------------------
    def _vector(self, name: str, v) -> np.ndarray:
        n = self.config.n_joints
        try:
            a = np.array(v, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be {n} joint values (rad), got {v!r}") from None
        if a.shape != (n,) or not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must be {n} finite joint values (rad), got {a.tolist()}")
        return a

    def _dt(self, dt) -> float:
        return self.config.period if dt is None else _positive("dt", dt)

    def reset(self, q: Sequence[float], qd: Sequence[float] | None = None) -> None:
        """Set the state: setpoint q, speed qd (default: at rest)."""
        self.q = self._vector("q", q)
        self.qd = np.zeros_like(self.q) if qd is None else self._vector("qd", qd)
        self.qdd = np.zeros_like(self.q)

    @property
    def at_rest(self) -> bool:
        return not np.any(self.qd)

    # ---- one period ---------------------------------------------------------------------------------------
    def update(self, target: Sequence[float], dt: float | None = None) -> np.ndarray:
        """One period (dt, default the config's period) of servoj towards `target`; returns the new setpoint."""
        tgt = self._vector("target", target)
        T = self._dt(dt)
        A = float(self.config.accel_max)
        kp, kd = self._coefficients(T)
        # joint by joint in plain floats (numpy is slow on 6-vectors): the same IEEE operations, in the same order,
        # as the array form (e = target - q; a = clip(kp e - kd qd, -A, A); v = clip(qd + a T, -cap, cap); the
        # braking bounds of _v_stop; v within qd -+ A T), so the same numbers
        out = []
        for e, qd, cap in zip((tgt - self.q).tolist(), np.asarray(self.qd, dtype=float).tolist(), self._caps.tolist()):
            a = min(max(kp * e - kd * qd, -A), A)
            v = min(max(qd + a * T, -cap), cap)
            # no overshoot under saturation: the speed towards the target stays within what can brake to rest at it
            if e >= -_AT_TARGET:
                v = min(v, _v_stop_float(max(e, 0.0), A, T))
            if e <= _AT_TARGET:
                v = max(v, -_v_stop_float(max(-e, 0.0), A, T))
            out.append(min(max(v, qd - A * T), qd + A * T))  # the acceleration cap holds in every case
        self._advance(np.array(out), T)
        return self.q.copy()

    def brake(self, decel: float, dt: float | None = None) -> np.ndarray:
        """One period of the stop ramp: every joint's speed towards zero by at most decel * dt; the setpoint."""
        decel = _positive("decel", decel)
        T = self._dt(dt)
        dv = np.clip(-self.qd, -decel * T, decel * T)
        self._advance(self.qd + dv, T)
        return self.q.copy()

    def _advance(self, v: np.ndarray, T: float) -> None:
        self.qdd = (v - self.qd) / T
        self.qd = v
        self.q = self.q + v * T
        self.updates += 1


__all__ = [
    "GAIN_RANGE",
    "LOOKAHEAD_RANGE",
    "SERVO_ACCEL_MAX",
    "ServoConfig",
    "ServoJ",
    "check_servo_parameters",
    "servo_lag",
    "servo_pole",
]
