"""UR10 analytic kinematics: DH parameters and limits, forward kinematics, all 8 closed-form IK branches.

Pure math (NumPy only, no pybullet). Frames: `fk(q)` is the pose of tool0 (== the UR tool flange == DH frame 6,
z out of the flange) in the UR controller's `base` frame (DH frame 0, z up, the frame the teach pendant and
RTDE's actual_TCP_pose use with a zero TCP offset). urdf/ur10.urdf reproduces exactly this chain.

Standard DH (Denavit-Hartenberg), per joint i:  A_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i),  T = A_1 ... A_6,
with a = (0, a2, a3, 0, 0, 0), d = (d1, 0, 0, d4, d5, d6), alpha = (pi/2, 0, 0, pi/2, -pi/2, 0).

IK follows the closed form of Hawkins' ur_kinematics (derived here in vector form):
    wrist centre p5 = p - d6 z6; z1 = (sin q1, -cos q1, 0) is the joint-2 axis and p5 . z1 = d4
        -> q1 = psi + asin(d4 / r) or psi + pi - asin(d4 / r)          ("shoulder" branch)
    z6 . z1 = cos q5                                                    ("wrist" branch: +-acos)
    z1 in tool axes = (s5 c6, -s5 s6, c5)                               -> q6 (free when sin q5 = 0)
    planar 2R for q2, q3 in frame 1 ("elbow" branch: +-acos), q4 from the remaining rotation.
Branch index b = 4 * shoulder + 2 * wrist + elbow (each bit 0 or 1); `ik` returns NaN rows where a branch does
not exist (pose out of reach, or inside the cylinder of radius d4 about the base axis).

Rotation vectors follow UR: (rx, ry, rz) = angle * unit axis, angle in [0, pi].
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * math.pi
JOINT_NAMES = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
#: Tolerance for acos/asin arguments a hair outside [-1, 1] from rounding (a pose exactly on a boundary).
_EDGE = 1e-10
#: |sin q5| below this: wrist singularity, q6 is not determined by the pose and is set to the caller's choice.
#: acos near 1 turns a 1e-16 rounding of cos q5 into ~1.5e-8 rad, so the threshold sits above that; a genuine
#: |q5| < 1e-7 treated as singular reproduces the pose to ~1e-7 rad instead of 1e-9.
_SINGULAR_S5 = 1e-7


@dataclass(frozen=True)
class UrParams:
    """DH parameters (m) and joint limits (rad, rad/s, N m) of a UR arm. Default: UR10 (CB3).

    Sources (docs/sources.md s5): Universal_Robots_ROS2_Description config/ur10/default_kinematics.yaml (DH) and
    config/ur10/joint_limits.yaml (limits; UR10 CB3 user manual v3.13). Elbow limited to +-pi as in ROS and in
    urdf/ur10.urdf: the real elbow cannot pass about +-pi, and every IK branch has |q3| <= pi anyway.
    """

    name: str = "UR10 (CB3)"
    d1: float = 0.1273
    a2: float = -0.612
    a3: float = -0.5723
    d4: float = 0.163941
    d5: float = 0.1157
    d6: float = 0.0922
    q_min: tuple[float, ...] = (-TWO_PI, -TWO_PI, -math.pi, -TWO_PI, -TWO_PI, -TWO_PI)
    q_max: tuple[float, ...] = (TWO_PI, TWO_PI, math.pi, TWO_PI, TWO_PI, TWO_PI)
    #: 120 deg/s for the two size-4 joints, 180 deg/s for the others.
    qd_max: tuple[float, ...] = (TWO_PI / 3, TWO_PI / 3, math.pi, math.pi, math.pi, math.pi)
    effort_max: tuple[float, ...] = (330.0, 330.0, 150.0, 56.0, 56.0, 56.0)

    def __post_init__(self):
        for nm in ("d1", "a2", "a3", "d4", "d5", "d6"):
            v = getattr(self, nm)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"{nm} must be a finite length in metres, got {v!r}")
        if self.a2 == 0 or self.a3 == 0 or self.d6 == 0:
            raise ValueError("a2, a3 and d6 must be non-zero for the closed-form IK")
        for nm in ("q_min", "q_max", "qd_max", "effort_max"):
            v = getattr(self, nm)
            if len(v) != 6 or not all(math.isfinite(x) for x in v):
                raise ValueError(f"{nm} needs 6 finite numbers, got {v!r}")
        for i in range(6):
            if not self.q_min[i] < self.q_max[i]:
                raise ValueError(f"q_min[{i}] must be below q_max[{i}]")
            if self.q_max[i] - self.q_min[i] < TWO_PI - 1e-12:
                # ik_nearest wraps by 2 pi; a narrower range could leave an IK angle with no representative.
                raise ValueError(f"joint {JOINT_NAMES[i]}: the position range must span at least 2 pi")
            if self.qd_max[i] <= 0 or self.effort_max[i] <= 0:
                raise ValueError(f"qd_max[{i}] and effort_max[{i}] must be positive")

    @property
    def a(self) -> np.ndarray:
        return np.array([0.0, self.a2, self.a3, 0.0, 0.0, 0.0])

    @property
    def d(self) -> np.ndarray:
        return np.array([self.d1, 0.0, 0.0, self.d4, self.d5, self.d6])

    @property
    def alpha(self) -> np.ndarray:
        return np.array([math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0])


UR10 = UrParams()

#: UR10e (e-Series), a welcome extra, NOT the arm of the paper: Universal_Robots_ROS2_Description
#: config/ur10e/default_kinematics.yaml (DH) and joint_limits.yaml (UR10e manual v5.8: same speeds and efforts).
UR10E = UrParams(
    name="UR10e (e-Series)",
    d1=0.1807,
    a2=-0.6127,
    a3=-0.57155,
    d4=0.17415,
    d5=0.11985,
    d6=0.11655,
)


# ---- rotations and poses -----------------------------------------------------------------------------------
def _as_q(q, where: str = "q") -> np.ndarray:
    arr = np.asarray(q, dtype=float)
    if arr.shape[-1:] != (6,):
        raise ValueError(f"{where} must have 6 joint angles (rad), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{where} must be finite, got {q!r}")
    return arr


def _as_T(T, where: str = "T") -> np.ndarray:
    arr = np.asarray(T, dtype=float)
    if arr.shape != (4, 4):
        raise ValueError(f"{where} must be a 4x4 homogeneous transform, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{where} must be finite")
    R = arr[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise ValueError(f"{where}: the upper-left 3x3 block is not a rotation matrix")
    return arr


def rotvec_to_matrix(rv) -> np.ndarray:
    """Rotation matrix of a rotation vector (angle * unit axis), by Rodrigues' formula."""
    rv = np.asarray(rv, dtype=float)
    if rv.shape != (3,) or not np.all(np.isfinite(rv)):
        raise ValueError(f"rotation vector must be 3 finite numbers, got {rv!r}")
    th = float(np.linalg.norm(rv))
    K = np.array([[0.0, -rv[2], rv[1]], [rv[2], 0.0, -rv[0]], [-rv[1], rv[0], 0.0]])
    if th < 1e-8:  # series: sin(t)/t = 1 - t^2/6, (1 - cos t)/t^2 = 1/2 - t^2/24
        return np.eye(3) + (1.0 - th * th / 6.0) * K + (0.5 - th * th / 24.0) * (K @ K)
    return np.eye(3) + (math.sin(th) / th) * K + ((1.0 - math.cos(th)) / (th * th)) * (K @ K)


def matrix_to_rotvec(R) -> np.ndarray:
    """Rotation vector of a rotation matrix, angle in [0, pi] (UR convention).

    Goes through a unit quaternion (Shepperd's method, well conditioned everywhere, including angle ~ pi where
    the axis comes from the diagonal) then angle = 2 atan2(|v|, w) with w >= 0. At exactly pi, +axis and -axis
    are the same rotation; the sign returned is whichever the quaternion gives.
    """
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise ValueError("rotation must be a finite 3x3 matrix")
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    diag = (R[0, 0], R[1, 1], R[2, 2])
    k = int(np.argmax((tr,) + diag))
    if k == 0:
        s = 2.0 * math.sqrt(max(1.0 + tr, 0.0))
        w, x, y, z = 0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif k == 1:
        s = 2.0 * math.sqrt(max(1.0 + R[0, 0] - R[1, 1] - R[2, 2], 0.0))
        w, x, y, z = (R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif k == 2:
        s = 2.0 * math.sqrt(max(1.0 - R[0, 0] + R[1, 1] - R[2, 2], 0.0))
        w, x, y, z = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(max(1.0 - R[0, 0] - R[1, 1] + R[2, 2], 0.0))
        w, x, y, z = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    v = np.array([x, y, z])
    nv = float(np.linalg.norm(v))
    if nv < 1e-12:
        return np.zeros(3)
    angle = 2.0 * math.atan2(nv, w)
    return v * (angle / nv)


def pose_to_matrix(x: float, y: float, z: float, rx: float, ry: float, rz: float) -> np.ndarray:
    """4x4 transform of a UR pose (position in m, rotation vector in rad)."""
    vals = (x, y, z, rx, ry, rz)
    if not all(isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(v) for v in vals):
        raise ValueError(f"pose must be 6 finite numbers (x, y, z, rx, ry, rz), got {vals!r}")
    T = np.eye(4)
    T[:3, :3] = rotvec_to_matrix((rx, ry, rz))
    T[:3, 3] = (x, y, z)
    return T


def matrix_to_pose(T) -> tuple[float, float, float, float, float, float]:
    """UR pose (x, y, z, rx, ry, rz) of a 4x4 transform."""
    T = _as_T(T)
    rv = matrix_to_rotvec(T[:3, :3])
    return (float(T[0, 3]), float(T[1, 3]), float(T[2, 3]), float(rv[0]), float(rv[1]), float(rv[2]))


# ---- forward kinematics ------------------------------------------------------------------------------------
def dh_transform(theta, d: float, a: float, alpha: float) -> np.ndarray:
    """A = Rz(theta) Tz(d) Tx(a) Rx(alpha); theta may be an array (batch), result (..., 4, 4)."""
    theta = np.asarray(theta, dtype=float)
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    A = np.zeros(theta.shape + (4, 4))
    A[..., 0, 0] = ct
    A[..., 0, 1] = -st * ca
    A[..., 0, 2] = st * sa
    A[..., 0, 3] = a * ct
    A[..., 1, 0] = st
    A[..., 1, 1] = ct * ca
    A[..., 1, 2] = -ct * sa
    A[..., 1, 3] = a * st
    A[..., 2, 1] = sa
    A[..., 2, 2] = ca
    A[..., 2, 3] = d
    A[..., 3, 3] = 1.0
    return A


def _dh_one(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """`dh_transform` for one scalar angle, without array broadcasting (the IK inner loop)."""
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array(
        [[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0.0, sa, ca, d], [0.0, 0.0, 0.0, 1.0]]
    )


def _rigid_inv(T: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def fk_all(q, params: UrParams = UR10) -> np.ndarray:
    """Poses of DH frames 1..6 in base: shape (..., 6, 4, 4) for q of shape (..., 6)."""
    q = _as_q(q)
    a, d, al = params.a, params.d, params.alpha
    out = np.empty(q.shape[:-1] + (6, 4, 4))
    T = np.broadcast_to(np.eye(4), q.shape[:-1] + (4, 4))
    for i in range(6):
        T = T @ dh_transform(q[..., i], d[i], a[i], al[i])
        out[..., i, :, :] = T
    return out


def fk(q, params: UrParams = UR10) -> np.ndarray:
    """Pose of tool0 in the UR base frame: (4, 4) for q of shape (6,), (N, 4, 4) for (N, 6)."""
    q = _as_q(q)
    if q.shape == (6,):  # the common case, without broadcasting overhead
        a, d, al = params.a, params.d, params.alpha
        T = _dh_one(float(q[0]), d[0], a[0], al[0])
        for i in range(1, 6):
            T = T @ _dh_one(float(q[i]), d[i], a[i], al[i])
        return T
    return fk_all(q, params)[..., 5, :, :]


def tcp_pose(q, params: UrParams = UR10) -> tuple[float, float, float, float, float, float]:
    """UR pose (x, y, z, rx, ry, rz) of tool0 in base (RTDE actual_TCP_pose with a zero TCP offset)."""
    q = _as_q(q)
    if q.shape != (6,):
        raise ValueError(f"tcp_pose takes one configuration of 6 angles, got shape {q.shape}")
    return matrix_to_pose(fk(q, params))


# ---- inverse kinematics ------------------------------------------------------------------------------------
def _wrap_pi(x):
    """Wrap to (-pi, pi]."""
    y = np.mod(np.asarray(x, dtype=float) + math.pi, TWO_PI) - math.pi
    return np.where(y == -math.pi, math.pi, y)


def _clip_edge(c: float) -> float:
    """Argument of acos/asin: clipped if it is outside [-1, 1] by rounding only, else NaN (no solution)."""
    if abs(c) <= 1.0:
        return c
    if abs(c) <= 1.0 + _EDGE:
        return math.copysign(1.0, c)
    return math.nan


def ik(T, params: UrParams = UR10, q6_des: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """All 8 closed-form solutions for tool0 pose T (4x4, base frame).

    Returns (Q, valid): Q of shape (8, 6), angles wrapped to (-pi, pi], NaN rows where a branch does not exist;
    valid the (8,) boolean mask of rows that exist. Row b = 4 * shoulder + 2 * wrist + elbow. At a wrist
    singularity (sin q5 = 0) joints 4 and 6 are coupled; q6 is set to `q6_des` and q4 absorbs the rest.
    """
    T = _as_T(T)
    if not math.isfinite(q6_des):
        raise ValueError(f"q6_des must be finite, got {q6_des!r}")
    a2, a3, d4, d6 = params.a2, params.a3, params.d4, params.d6
    Q = np.full((8, 6), np.nan)
    a, d, al = params.a, params.d, params.alpha
    R, p = T[:3, :3], T[:3, 3]
    x6, y6, z6 = R[:, 0], R[:, 1], R[:, 2]
    p5 = p - d6 * z6
    r = math.hypot(p5[0], p5[1])
    if r < 1e-12:  # wrist centre on the base axis: q1 undetermined (and p5 . z1 = 0 != d4 unless d4 = 0)
        return Q, np.zeros(8, dtype=bool)
    psi = math.atan2(p5[1], p5[0])
    s = _clip_edge(d4 / r)
    if math.isnan(s):
        return Q, np.zeros(8, dtype=bool)
    asn = math.asin(s)
    for i, q1 in enumerate((psi + asn, psi + math.pi - asn)):
        s1, c1 = math.sin(q1), math.cos(q1)
        z1 = np.array([s1, -c1, 0.0])
        A1_inv = _rigid_inv(_dh_one(q1, d[0], a[0], al[0]))
        c5 = _clip_edge(float(z6 @ z1))
        if math.isnan(c5):
            continue
        acs5 = math.acos(c5)
        for j, q5 in enumerate((acs5, -acs5)):
            s5 = math.sin(q5)
            if abs(s5) < _SINGULAR_S5:
                q6 = q6_des
            else:
                q6 = math.atan2(-float(y6 @ z1) / s5, float(x6 @ z1) / s5)
            # frame 1 to frame 4: T14 = inv(A1) T inv(A5 A6)
            A56 = _dh_one(q5, d[4], a[4], al[4]) @ _dh_one(q6, d[5], a[5], al[5])
            T14 = A1_inv @ T @ _rigid_inv(A56)
            px, py = T14[0, 3], T14[1, 3]
            c3 = _clip_edge((px * px + py * py - a2 * a2 - a3 * a3) / (2.0 * a2 * a3))
            if math.isnan(c3):
                continue
            acs3 = math.acos(c3)
            for k, q3 in enumerate((acs3, -acs3)):
                q2 = math.atan2(py, px) - math.atan2(a3 * math.sin(q3), a2 + a3 * math.cos(q3))
                q234 = math.atan2(T14[1, 0], T14[0, 0])
                q4 = q234 - q2 - q3
                Q[4 * i + 2 * j + k] = (q1, q2, q3, q4, q5, q6)
    valid = ~np.isnan(Q).any(axis=1)
    Q[valid] = _wrap_pi(Q[valid])
    return Q, valid


def branch_of(q, params: UrParams = UR10) -> int:
    """The IK branch index (0..7) a configuration belongs to (the row of `ik(fk(q))` that reproduces it)."""
    q = _as_q(q)
    Q, valid = ik(fk(q, params), params, q6_des=float(q[5]))
    if not valid.any():
        raise ValueError("configuration is singular: no IK branch reproduces it")
    diff = np.abs(_wrap_pi(Q[valid] - q))
    return int(np.flatnonzero(valid)[int(np.argmin(diff.max(axis=1)))])


def wrap_to_nearest(q, q_ref, params: UrParams = UR10) -> np.ndarray:
    """Each angle of q moved by a multiple of 2 pi to the value nearest q_ref that lies within the limits."""
    q = _as_q(q)
    q_ref = _as_q(q_ref, "q_ref")
    lo, hi = np.array(params.q_min), np.array(params.q_max)
    out = q + TWO_PI * np.round((q_ref - q) / TWO_PI)
    # if the nearest representative is outside the limits, step back towards the range by 2 pi
    out = np.where(out > hi + 1e-12, out - TWO_PI, out)
    out = np.where(out < lo - 1e-12, out + TWO_PI, out)
    return np.clip(out, lo, hi)


def ik_nearest(T, q_ref, params: UrParams = UR10) -> np.ndarray:
    """The IK solution nearest q_ref (Euclidean in joint space, after 2 pi wrapping within the limits).

    At a wrist singularity q6 is kept at q_ref's value. Raises ValueError if the pose is unreachable.
    """
    q_ref = _as_q(q_ref, "q_ref")
    if q_ref.shape != (6,):
        raise ValueError(f"q_ref must be one configuration of 6 angles, got shape {q_ref.shape}")
    T = _as_T(T)
    Q, valid = ik(T, params, q6_des=float(q_ref[5]))
    if not valid.any():
        p = T[:3, 3] - params.d6 * T[:3, 2]
        r = math.hypot(p[0], p[1])
        raise ValueError(
            f"pose unreachable for {params.name}: wrist centre at {np.round(p, 4).tolist()} m "
            f"(distance from the base axis {r:.4f} m; it must exceed d4 = {params.d4} m, and the shoulder-wrist "
            f"distance must be at most |a2| + |a3| = {abs(params.a2) + abs(params.a3):.4f} m)"
        )
    cands = wrap_to_nearest(Q[valid], q_ref, params)  # (n, 6), broadcast against q_ref
    return cands[int(np.argmin(np.linalg.norm(cands - q_ref, axis=1)))]


__all__ = [
    "JOINT_NAMES",
    "UrParams",
    "UR10",
    "UR10E",
    "rotvec_to_matrix",
    "matrix_to_rotvec",
    "pose_to_matrix",
    "matrix_to_pose",
    "dh_transform",
    "fk_all",
    "fk",
    "tcp_pose",
    "ik",
    "branch_of",
    "wrap_to_nearest",
    "ik_nearest",
]
