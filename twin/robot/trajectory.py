"""Point-to-point trajectories for the arm: synchronised joint moves and Cartesian straight lines.

Pure numpy/scipy (no pybullet). Both kinds of move are a path with a scalar time scaling s(t), s: 0 -> 1:

* `JointTrajectory`: the straight line q0 -> q1 in joint space. Every joint follows the same s(t), so all
  joints start and stop together (synchronised) and the joint-space path is a straight line. s(t) is the
  fastest profile of its kind that keeps every joint within its speed and acceleration limit:
  ds/dt <= min_i v_i / |dq_i|, d2s/dt2 <= min_i a_i / |dq_i|. That is time-optimal for this path with a
  trapezoidal velocity profile (bang-coast-bang; triangular when the cruise speed is never reached).
* A quintic profile (minimum-jerk, s = 10 u^3 - 15 u^4 + 6 u^5, u = t/T) is available for smooth starts:
  zero velocity and acceleration at both ends, peak velocity 1.875/T, peak acceleration 5.7735/T^2 (10/sqrt 3).
* `LineTrajectory`: the TCP moves on the straight segment p0 -> p1 while the orientation is slerped
  R(s) = R0 exp(s log(R0^T R1)); s(t) respects the linear speed/acceleration along the segment and an angular
  speed/acceleration for the rotation.

Units: SI, radians. Poses here are 4x4 homogeneous matrices in the robot base frame.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

PROFILES = ("trapezoid", "quintic")

_QUINTIC_PEAK_SD = 1.875  # max of ds/du for 10u^3-15u^4+6u^5
_QUINTIC_PEAK_SDD = 10.0 / math.sqrt(3.0)  # max of |d2s/du2|


def positive_number(name: str, v) -> float:
    """`v` as a float, or a ValueError naming `name` unless it is a positive finite number."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number, got {v!r}") from None
    if not (math.isfinite(f) and f > 0):
        raise ValueError(f"{name} must be a positive finite number, got {v!r}")
    return f


def _vector(name: str, v, n: int) -> np.ndarray:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (n,):
        raise ValueError(f"{name} must have {n} elements, got {a.shape[0]}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    return a


def _limits(name: str, v, n: int) -> np.ndarray:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.size == 1:
        a = np.full(n, float(a[0]))
    if a.shape != (n,) or not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise ValueError(f"{name} must be a positive number or {n} positive numbers, got {np.asarray(v).tolist()}")
    return a


@dataclass(frozen=True)
class TimeScaling:
    """s(t) from 0 to 1 over [0, duration] for a path of unit length.

    For "trapezoid": acceleration `sdd` for `t_acc`, cruise at `sd_peak`, deceleration for `t_acc`.
    For "quintic": the minimum-jerk polynomial of duration `duration`.
    """

    profile: str
    duration: float
    t_acc: float = 0.0
    sd_peak: float = 0.0
    sdd: float = 0.0

    @staticmethod
    def fastest(sd_max: float, sdd_max: float, profile: str = "trapezoid") -> "TimeScaling":
        """The fastest scaling of `profile` with |ds/dt| <= sd_max and |d2s/dt2| <= sdd_max."""
        if profile not in PROFILES:
            raise ValueError(f"profile must be one of {PROFILES}, got {profile!r}")
        sd_max = positive_number("sd_max", sd_max)
        sdd_max = positive_number("sdd_max", sdd_max)
        if profile == "quintic":
            t = max(_QUINTIC_PEAK_SD / sd_max, math.sqrt(_QUINTIC_PEAK_SDD / sdd_max))
            return TimeScaling("quintic", t)
        if sd_max * sd_max / sdd_max >= 1.0:  # triangular: never reaches cruise speed
            t_acc = math.sqrt(1.0 / sdd_max)
            return TimeScaling("trapezoid", 2.0 * t_acc, t_acc, sdd_max * t_acc, sdd_max)
        t_acc = sd_max / sdd_max
        return TimeScaling("trapezoid", t_acc + 1.0 / sd_max, t_acc, sd_max, sdd_max)

    @staticmethod
    def zero() -> "TimeScaling":
        return TimeScaling("trapezoid", 0.0)

    def __call__(self, t: float) -> tuple[float, float, float]:
        """(s, ds/dt, d2s/dt2) at time t (clamped to [0, duration])."""
        T = self.duration
        if T <= 0.0 or t >= T:
            return 1.0, 0.0, 0.0
        if t <= 0.0:
            return 0.0, 0.0, (self.sdd if self.profile == "trapezoid" else 0.0)
        if self.profile == "quintic":
            u = t / T
            s = u**3 * (10.0 + u * (-15.0 + 6.0 * u))
            sd = 30.0 * u**2 * (1.0 - u) ** 2 / T
            sdd = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / (T * T)
            return s, sd, sdd
        ta, a, v = self.t_acc, self.sdd, self.sd_peak
        if t < ta:
            return 0.5 * a * t * t, a * t, a
        if t <= T - ta:
            return 0.5 * a * ta * ta + v * (t - ta), v, 0.0
        r = T - t
        return 1.0 - 0.5 * a * r * r, a * r, -a


def sample_times(duration: float, period: float) -> np.ndarray:
    """Times k*period, k = 1..n, with n = ceil(duration/period); the last one is >= duration.

    These are the instants at which a streaming robot receives its targets (the first one a period after start).
    """
    period = positive_number("period", period)
    n = max(1, math.ceil(duration / period - 1e-9))
    return period * np.arange(1, n + 1)


class JointTrajectory:
    """Synchronised straight-line joint move q0 -> q1 within per-joint speed and acceleration limits."""

    def __init__(self, q0: Sequence[float], q1: Sequence[float], speed, accel, profile: str = "trapezoid"):
        self.q0 = _vector("q0", q0, len(q0))
        self.q1 = _vector("target q", q1, self.q0.size)
        n = self.q0.size
        self.speed = _limits("speed", speed, n)
        self.accel = _limits("accel", accel, n)
        self.dq = self.q1 - self.q0
        moving = np.abs(self.dq) > 0.0
        if not np.any(moving):
            self.scaling = TimeScaling.zero()
        else:
            d = np.abs(self.dq[moving])
            sd_max = float(np.min(self.speed[moving] / d))
            sdd_max = float(np.min(self.accel[moving] / d))
            self.scaling = TimeScaling.fastest(sd_max, sdd_max, profile)

    @property
    def duration(self) -> float:
        return self.scaling.duration

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, qd, qdd) at time t."""
        s, sd, sdd = self.scaling(t)
        if s >= 1.0:
            return self.q1.copy(), np.zeros_like(self.q0), np.zeros_like(self.q0)
        return self.q0 + s * self.dq, sd * self.dq, sdd * self.dq

    def samples(self, period: float) -> np.ndarray:
        """Positions at k*period, k = 1..n; the last row is exactly q1."""
        rows = [self.at(t)[0] for t in sample_times(self.duration, period)]
        rows[-1] = self.q1.copy()
        return np.array(rows)


def rotation_angle(r0: np.ndarray, r1: np.ndarray) -> float:
    """Angle of the rotation taking r0 to r1 (both 3x3)."""
    return float(np.linalg.norm(Rotation.from_matrix(r0.T @ r1).as_rotvec()))


def _check_transform(name: str, m) -> np.ndarray:
    a = np.asarray(m, dtype=float)
    if a.shape != (4, 4) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite 4x4 homogeneous transform")
    r = a[:3, :3]
    if not np.allclose(r.T @ r, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
        raise ValueError(f"{name}: the rotation part is not a proper rotation matrix")
    return a


class LineTrajectory:
    """TCP straight line p0 -> p1 with orientation slerp, one time scaling for both.

    speed/accel bound the TCP's linear speed/acceleration along the segment (m/s, m/s^2); angular_speed/
    angular_accel bound the rotation rate of the slerp (rad/s, rad/s^2). The slower of the two sets the pace.
    """

    def __init__(
        self,
        t0,
        t1,
        speed: float,
        accel: float,
        angular_speed: float = 1.05,
        angular_accel: float = 1.4,
        profile: str = "trapezoid",
    ):
        self.t0 = _check_transform("start pose", t0)
        self.t1 = _check_transform("target pose", t1)
        speed = positive_number("speed", speed)
        accel = positive_number("accel", accel)
        angular_speed = positive_number("angular_speed", angular_speed)
        angular_accel = positive_number("angular_accel", angular_accel)
        self.dp = self.t1[:3, 3] - self.t0[:3, 3]
        self.distance = float(np.linalg.norm(self.dp))
        self._rotvec = Rotation.from_matrix(self.t0[:3, :3].T @ self.t1[:3, :3]).as_rotvec()
        self.angle = float(np.linalg.norm(self._rotvec))
        sd, sdd = [], []
        if self.distance > 0.0:
            sd.append(speed / self.distance)
            sdd.append(accel / self.distance)
        if self.angle > 0.0:
            sd.append(angular_speed / self.angle)
            sdd.append(angular_accel / self.angle)
        self.scaling = TimeScaling.fastest(min(sd), min(sdd), profile) if sd else TimeScaling.zero()

    @property
    def duration(self) -> float:
        return self.scaling.duration

    def pose_at_s(self, s: float) -> np.ndarray:
        m = np.eye(4)
        m[:3, 3] = self.t0[:3, 3] + s * self.dp
        m[:3, :3] = self.t0[:3, :3] @ Rotation.from_rotvec(s * self._rotvec).as_matrix()
        return m

    def at(self, t: float) -> np.ndarray:
        s, _, _ = self.scaling(t)
        return self.t1.copy() if s >= 1.0 else self.pose_at_s(s)

    def samples(self, period: float) -> list[np.ndarray]:
        """Poses at k*period, k = 1..n; the last one is exactly the target."""
        out = [self.at(t) for t in sample_times(self.duration, period)]
        out[-1] = self.t1.copy()
        return out


def joint_path_for_line(line: LineTrajectory, period: float, q_start: Sequence[float], ik_nearest, max_step=None):
    """Joint targets for each period of `line`, each the IK solution nearest the previous one.

    `ik_nearest(T, q_ref)` returns the joint vector (or None when unreachable). `max_step` (per joint, rad) bounds
    the change between consecutive targets: a larger change (a singularity, a branch flip, a too-fast line)
    raises ValueError naming the time and the joint, before anything moves.
    """
    q_prev = np.asarray(q_start, dtype=float)
    lim = None if max_step is None else _limits("max_step", max_step, q_prev.size)
    rows = []
    for k, pose in enumerate(line.samples(period), start=1):
        try:
            q = ik_nearest(pose, q_prev)
        except ValueError as exc:
            raise ValueError(f"move_l: target at t = {k * period:.3f} s is unreachable ({exc})") from None
        if q is None:
            raise ValueError(f"move_l: target at t = {k * period:.3f} s is unreachable (no IK solution)")
        q = np.asarray(q, dtype=float)
        if lim is not None:
            step = np.abs(q - q_prev)
            j = int(np.argmax(step / lim))
            if step[j] > lim[j]:
                raise ValueError(
                    f"move_l: joint {j} would move {step[j]:.4f} rad in one period at t = {k * period:.3f} s "
                    f"(limit {lim[j]:.4f} rad = speed cap x period): singularity or line too fast; lower speed"
                )
        rows.append(q)
        q_prev = q
    return np.array(rows)


__all__ = [
    "PROFILES",
    "TimeScaling",
    "JointTrajectory",
    "LineTrajectory",
    "joint_path_for_line",
    "rotation_angle",
    "sample_times",
]
