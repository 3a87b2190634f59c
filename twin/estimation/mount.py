"""IMU-to-object mounting rotation: configuration (frozen dataclass, TOML) and calibration (TRIAD).

Convention (the same as twin.sim.imu.SimImuConfig.mount_quat): the mount is the *sensor-in-body* rotation
R_bs, whose columns are the sensor's axes written in the object's body frame (twin.model.geometry), so that a vector
measured in the sensor frame maps to the body frame as v_b = R_bs v_s. It is stored as a unit quaternion
(w, x, y, z).

Calibration needs no heading (the BNO055 in IMUPLUS mode has none) and two recordings:

1. *Rest*: the object hangs still from the caged apex at its equilibrium phi = 0. The tilt is then known from
   the apex height, cos-form  theta0 = tilt(0, hee)  (twin.model.kinematics), so gravity's direction in the body frame
   is known, (-sin theta0, 0, cos theta0). The sensor measures gravity's direction (the third row of its
   sensor-to-world rotation, or the normalised accelerometer). One vector pair: two degrees of freedom. The
   mean gyro over the rest recording is the zero-rate offset (bias).
2. *Small rocking* about phi = 0 (a few degrees): with the apex fixed and the rim rolling, the angular velocity
   is always parallel to A - G (twin.model.kinematics), i.e. near phi = 0 it is along (A - G)_body at phi = 0, which
   for the paper's object is the rod line. The principal direction of the bias-free gyro samples (largest
   eigenvector of sum w w^T; it weights the fast samples, which are those nearest phi = 0) is that axis in the
   sensor frame. Its sign is fixed by the gravity pair: the axis and gravity must make the same angle in both
   frames. Second pair: the third degree of freedom.

TRIAD builds R_bs from the two pairs with gravity as the primary (exact) vector. The angle between the axis and
gravity (21 deg for the paper's AB = 1.35 m, hee = 1.26 m) sets how well the heading about gravity is
resolved: an axis error e gives a heading error of about e / sin(angle); calibration refuses angles < 5 deg.

Pure numpy; imports no pybullet.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from twin.config import finite_tuple, load_toml, read_toml
from twin.errors import MeasurementError
from twin.robot.interfaces import ImuSample
from twin.model.kinematics import ConeKinematics


# ---- rotation helpers ------------------------------------------------------------------------------------------
def quat_matrix(q: Sequence[float]) -> np.ndarray:
    """Rotation matrix of a (w, x, y, z) quaternion (normalised first)."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def matrix_quat(r: np.ndarray) -> tuple[float, float, float, float]:
    """(w, x, y, z), w >= 0, of a proper rotation matrix."""
    r = np.asarray(r, dtype=float)
    tr = float(np.trace(r))
    i = int(np.argmax([tr, r[0, 0], r[1, 1], r[2, 2]]))
    if i == 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif i == 1:
        s = 2.0 * math.sqrt(max(1.0 + r[0, 0] - r[1, 1] - r[2, 2], 1e-300))
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif i == 2:
        s = 2.0 * math.sqrt(max(1.0 - r[0, 0] + r[1, 1] - r[2, 2], 1e-300))
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(max(1.0 - r[0, 0] - r[1, 1] + r[2, 2], 1e-300))
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    qa = np.array(q) / np.linalg.norm(q)
    if qa[0] < 0:
        qa = -qa
    return tuple(float(v) for v in qa)  # type: ignore[return-value]


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (radians)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def matrix_rpy(r: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians with rpy_matrix(roll, pitch, yaw) == r; pitch in [-pi/2, pi/2]
    (at pitch = +-pi/2 roll and yaw are not separable: roll is set to 0)."""
    r = np.asarray(r, dtype=float)
    if r.shape != (3, 3):
        raise ValueError("matrix_rpy needs a 3x3 rotation matrix")
    pitch = math.asin(max(-1.0, min(1.0, -float(r[2, 0]))))
    if math.hypot(r[2, 1], r[2, 2]) < 1e-9:  # gimbal lock: R = Rz(yaw -+ roll) Ry(+-pi/2)
        return 0.0, pitch, math.atan2(-float(r[0, 1]), float(r[1, 1]))
    return math.atan2(float(r[2, 1]), float(r[2, 2])), pitch, math.atan2(float(r[1, 0]), float(r[0, 0]))


def rotation_angle(ra: np.ndarray, rb: np.ndarray) -> float:
    """Angle (rad) of the rotation ra^T rb: how far apart two rotations are. atan2 of the sine (from the skew part)
    and the cosine (from the trace): exact near 0, where acos of the trace alone bottoms out at ~2e-8 rad."""
    r = np.asarray(ra).T @ np.asarray(rb)
    c = (np.trace(r) - 1.0) / 2.0
    s = 0.5 * math.sqrt((r[2, 1] - r[1, 2]) ** 2 + (r[0, 2] - r[2, 0]) ** 2 + (r[1, 0] - r[0, 1]) ** 2)
    return math.atan2(s, c)


def gravity_up_sensor(quats: np.ndarray) -> np.ndarray:
    """Unit 'up' direction (world +z) in the sensor frame for each (w, x, y, z) sensor-to-world quaternion:
    the third row of R_ws. Independent of the quaternion's sign and of the (relative) heading."""
    q = np.atleast_2d(np.asarray(quats, dtype=float))
    n = np.sum(q * q, axis=1)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    g = np.column_stack([2 * (x * z - w * y), 2 * (y * z + w * x), n - 2 * (x * x + y * y)]) / n[:, None]
    return g / np.linalg.norm(g, axis=1)[:, None]


def triad(v1_b, v2_b, w1_s, w2_s) -> np.ndarray:
    """R_bs with R_bs w1 = v1 exactly and R_bs w2 as close to v2 as the pair allows (TRIAD, v1 primary)."""
    def frame(a, b):
        a = np.asarray(a, dtype=float)
        a = a / np.linalg.norm(a)
        c = np.cross(a, np.asarray(b, dtype=float))
        nc = np.linalg.norm(c)
        if nc < 1e-9:
            raise ValueError("TRIAD needs two non-parallel vectors")
        c = c / nc
        return np.column_stack([a, c, np.cross(a, c)])

    return frame(v1_b, v2_b) @ frame(w1_s, w2_s).T


# ---- configuration -----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MountConfig:
    """The IMU's mounting on the object: sensor-in-body rotation (and optionally the rest-calibrated gyro bias).

    TOML (a [mount] table or top-level keys; radians and rad/s)::

        [mount]
        quat = [1.0, 0.0, 0.0, 0.0]         # (w, x, y, z), sensor-in-body
        gyro_bias = [0.001, -0.002, 0.0]   # optional, rad/s, sensor frame
    """

    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    gyro_bias: tuple[float, float, float] | None = None

    def __post_init__(self):
        q = finite_tuple(self.quat, 4, "mount quat")
        if abs(math.sqrt(sum(x * x for x in q)) - 1.0) > 1e-6:
            raise ValueError(f"mount quat must be a unit quaternion (w, x, y, z), got {self.quat!r}")
        object.__setattr__(self, "quat", q)
        if self.gyro_bias is not None:
            b = finite_tuple(self.gyro_bias, 3, "mount gyro_bias")
            if max(abs(x) for x in b) > math.radians(30):
                raise ValueError(f"mount gyro_bias {b} rad/s is implausibly large (> 30 deg/s)")
            object.__setattr__(self, "gyro_bias", b)

    @property
    def matrix(self) -> np.ndarray:
        """R_bs (columns: sensor axes in the body frame)."""
        return quat_matrix(self.quat)

    @staticmethod
    def from_matrix(r_bs, gyro_bias=None) -> "MountConfig":
        r = np.asarray(r_bs, dtype=float)
        if r.shape != (3, 3) or not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
            raise ValueError("mount rotation must be a proper 3x3 rotation matrix")
        return MountConfig(quat=matrix_quat(r), gyro_bias=None if gyro_bias is None else tuple(gyro_bias))

    @staticmethod
    def from_rpy(roll: float, pitch: float, yaw: float) -> "MountConfig":
        """From roll, pitch, yaw in radians: R_bs = Rz(yaw) Ry(pitch) Rx(roll)."""
        for name, v in (("roll", roll), ("pitch", pitch), ("yaw", yaw)):
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"mount {name} must be a finite angle, got {v!r}")
        return MountConfig.from_matrix(rpy_matrix(roll, pitch, yaw))

    @property
    def rpy(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw), radians, of R_bs = Rz(yaw) Ry(pitch) Rx(roll)."""
        return matrix_rpy(self.matrix)

    def to_toml(self) -> str:
        lines = ["[mount]", "quat = [" + ", ".join(f"{x:.12g}" for x in self.quat) + "]"]
        if self.gyro_bias is not None:
            lines.append("gyro_bias = [" + ", ".join(f"{x:.9g}" for x in self.gyro_bias) + "]")
        return "\n".join(lines) + "\n"


def load_mount(path: str | Path) -> MountConfig:
    """A MountConfig from a TOML file (a [mount] table, or the keys at top level)."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"mount file {str(p)!r} does not exist")
    data = read_toml(p)
    return load_toml(MountConfig, p, table="mount" if "mount" in data else None)


def save_mount(mount: MountConfig, path: str | Path) -> None:
    Path(path).write_text(mount.to_toml())


# ---- calibration ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MountCalibration:
    """Result of `calibrate_mount`, with the evidence it rests on."""

    mount: MountConfig
    gravity_sensor: tuple[float, float, float]  # mean up direction at rest, sensor frame
    gravity_spread: float  # rad, rms angle of rest samples about the mean
    axis_sensor: tuple[float, float, float]  # rocking axis, sensor frame
    axis_sharpness: float  # second / first eigenvalue of sum w w^T (0: a clean single axis)
    axis_gravity_angle: float  # rad, angle between axis and gravity in the body frame
    axis_residual: float  # rad, angle between R_bs axis_s and the body axis after TRIAD
    n_rest: int
    n_rock: int


def _arrays(samples: Sequence[ImuSample], name: str, minimum: int):
    if len(samples) < minimum:
        raise ValueError(f"{name}: need at least {minimum} samples, got {len(samples)}")
    q = np.array([s.quat for s in samples], dtype=float)
    g = np.array([s.gyro for s in samples], dtype=float)
    a = np.array([s.accel for s in samples], dtype=float)
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(g)) and np.all(np.isfinite(a))):
        raise ValueError(f"{name}: non-finite values in the samples")
    return q, g, a


def check_rest(rest: Sequence[ImuSample], *, gravity_source: str = "quat", max_rest_rate: float = math.radians(5.0),
               max_rest_spread: float = math.radians(1.0)) -> tuple[np.ndarray, np.ndarray, float]:
    """The rest recording's gyro offset, mean up direction (sensor frame) and gravity spread (rad rms), or a
    twin.errors.MeasurementError when the object was not still (gyro beyond `max_rest_rate` about its mean, or
    the up direction spreading beyond `max_rest_spread`). `calibrate_mount` applies it; a recorder can call it
    as soon as the rest is recorded, before asking for the rocking."""
    if gravity_source not in ("quat", "accel"):
        raise ValueError(f"gravity_source must be 'quat' or 'accel', got {gravity_source!r}")
    q_r, g_r, a_r = _arrays(rest, "rest samples", 20)
    bias = g_r.mean(axis=0)
    rest_rate = float(np.max(np.linalg.norm(g_r - bias, axis=1)))
    if rest_rate > max_rest_rate:
        raise MeasurementError(f"rest samples: the object moved (gyro up to {math.degrees(rest_rate):.2f} deg/s "
                               f"about its mean; limit {math.degrees(max_rest_rate):.2f} deg/s)")
    if gravity_source == "quat":
        ups = gravity_up_sensor(q_r)
    else:
        ups = a_r / np.linalg.norm(a_r, axis=1)[:, None]
    up_s = ups.mean(axis=0)
    up_s /= np.linalg.norm(up_s)
    spread = float(np.sqrt(np.mean(np.arccos(np.clip(ups @ up_s, -1, 1)) ** 2)))
    if spread > max_rest_spread:
        raise MeasurementError(f"rest samples: gravity direction spreads by {math.degrees(spread):.2f} deg rms "
                               f"(limit {math.degrees(max_rest_spread):.2f} deg): not at rest")
    return bias, up_s, spread


def calibrate_mount(rest: Sequence[ImuSample], rocking: Sequence[ImuSample], kin: ConeKinematics, hee: float, *,
                    gravity_source: str = "quat", max_rest_rate: float = math.radians(5.0),
                    max_rest_spread: float = math.radians(1.0), max_sharpness: float = 0.05,
                    fast_fraction: float = 0.0, refine: int = 3) -> MountCalibration:
    """Mounting rotation from a rest recording at phi = 0 and a small-rocking recording (see the module doc).

    `rest`: samples with the object still at its equilibrium; `rocking`: samples of small free rocking about
    phi = 0 (a few degrees is plenty). `kin`/`hee`: the object's kinematics and the apex height (theta0).
    Raises ValueError when the recordings cannot support a calibration (motion during rest, no rocking, an
    axis nearly parallel to gravity).

    `refine` (iterations, 0: TRIAD only): the rotation axis is A - G(phi), which turns in the body frame as the
    contact G moves along the rim, so the principal axis of a swing of a few degrees or more is not A - G(0)
    (14 deg: 0.4 deg off, x 2.8 in the heading). The refinement pairs every rocking sample's gyro direction with
    A - G(phi_k) at its own phi_k (read from the quaternion through the current mount) and solves Wahba's problem
    (SVD) with gravity at rest weighted as the primary pair, a few times."""
    kin.check_height(hee)
    if gravity_source not in ("quat", "accel"):
        raise ValueError(f"gravity_source must be 'quat' or 'accel', got {gravity_source!r}")
    _, g_k, _ = _arrays(rocking, "rocking samples", 20)
    bias, up_s, spread = check_rest(rest, gravity_source=gravity_source, max_rest_rate=max_rest_rate,
                                    max_rest_spread=max_rest_spread)
    w = g_k - bias
    # the axis moves with phi (A - G turns in the body frame); the fastest samples are those nearest phi = 0,
    # so keep the samples above `fast_fraction` of the peak rate
    speed = np.linalg.norm(w, axis=1)
    fast = w[speed >= fast_fraction * speed.max()] if speed.max() > 0 else w
    if len(fast) < 10:
        fast = w
    ev, evec = np.linalg.eigh(fast.T @ fast)
    if ev[2] <= 0:
        raise ValueError("rocking samples: no rotation seen")
    sharp = float(ev[1] / ev[2])
    rms = math.sqrt(ev[2] / len(fast))
    if rms < math.radians(1.0):
        raise ValueError(f"rocking samples: too little rotation ({math.degrees(rms):.2f} deg/s rms along the axis; "
                         "rock the object a few degrees)")
    if sharp > max_sharpness:
        raise ValueError(f"rocking samples: no single rotation axis (eigenvalue ratio {sharp:.3f} > {max_sharpness}); "
                         "rock gently about the rest pose")
    axis_s = evec[:, 2]
    theta0 = kin.tilt(0.0, hee)
    up_b = np.array([-math.sin(theta0), 0.0, math.cos(theta0)])
    axis_b = kin.apex_body - kin.contact_body(0.0)
    axis_b = axis_b / np.linalg.norm(axis_b)
    ang = math.acos(min(1.0, abs(float(axis_b @ up_b))))
    if ang < math.radians(5.0):
        raise ValueError(f"the rocking axis is within {math.degrees(ang):.2f} deg of gravity: heading unobservable")
    if (axis_s @ up_s) * (axis_b @ up_b) < 0:
        axis_s = -axis_s
    r_bs = triad(up_b, axis_b, up_s, axis_s)
    if refine:
        r_bs = _refine_along_the_swing(r_bs, up_b, up_s, np.array([s.quat for s in rocking], dtype=float), w, kin,
                                       iterations=refine)
    resid = math.acos(min(1.0, float((r_bs @ axis_s) @ axis_b)))
    mount = MountConfig.from_matrix(r_bs, gyro_bias=tuple(float(x) for x in bias))
    return MountCalibration(mount=mount, gravity_sensor=tuple(float(x) for x in up_s), gravity_spread=spread,
                            axis_sensor=tuple(float(x) for x in axis_s), axis_sharpness=sharp,
                            axis_gravity_angle=ang, axis_residual=resid, n_rest=len(rest), n_rock=len(rocking))


def _refine_along_the_swing(r_bs, up_b, up_s, quats, w, kin: ConeKinematics, iterations: int = 3) -> np.ndarray:
    """Wahba's problem: gravity at rest (weight: 100 x all the gyro weights, the primary pair) and each rocking
    sample's gyro direction paired with the instantaneous rotation axis A - G(phi_k) (weight |w|^2)."""
    ups = gravity_up_sensor(quats)
    speed2 = np.sum(w * w, axis=1)
    keep = speed2 > 0.01 * speed2.max()
    ups, w, speed2 = ups[keep], w[keep], speed2[keep]
    w_hat = w / np.sqrt(speed2)[:, None]
    for _ in range(iterations):
        g_b = ups @ r_bs.T
        phi = np.arctan2(g_b[:, 1], -g_b[:, 0])
        axes = kin.apex_body[None, :] - np.column_stack([kin.R * np.cos(phi), -kin.R * np.sin(phi), np.zeros(len(phi))])
        axes /= np.linalg.norm(axes, axis=1)[:, None]
        sign = np.sign(np.sum((w_hat @ r_bs.T) * axes, axis=1))
        B = (axes * (speed2 * sign)[:, None]).T @ w_hat + 100.0 * speed2.sum() * np.outer(up_b, up_s)
        u, _, vt = np.linalg.svd(B)
        r_bs = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    return r_bs


__all__ = ["MountCalibration", "MountConfig", "calibrate_mount", "check_rest", "gravity_up_sensor", "load_mount", "matrix_quat",
           "matrix_rpy", "quat_matrix", "rotation_angle", "rpy_matrix", "save_mount", "triad"]
