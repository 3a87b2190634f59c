"""UR forward and inverse kinematics in plain floats, for the control loop.

twin.model.ur10 is the reference (vectorised numpy, checked against PyBullet to 1e-15); on a single 6-vector its
array overhead dominates the cost. These are the same closed forms written with scalars: the same 8 branches in
the same order, the same singularity and edge rules, the same nearest-branch choice
(tests/model/test_ur10_fast.py checks both agree to 1e-12); `python benchmarks/bench_kinematics.py` prints
the two costs and their ratio. Parameters come from twin.model.ur10 (UR10, UR10E): one source. The module has the kinematics
interface twin.robot.streaming.StreamingRobot expects (fk, ik_nearest, pose_to_matrix) and is the backends'
default.
"""
from __future__ import annotations

import math

import numpy as np

from twin.model.ur10 import UR10, UrParams, pose_to_matrix  # noqa: F401 (re-exported: the kinematics interface)

TWO_PI = 2.0 * math.pi
_EDGE = 1e-10
_SINGULAR_S5 = 1e-7
_ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)
_CA = tuple(0.0 if abs(math.cos(a)) < 1e-15 else math.cos(a) for a in _ALPHA)
_SA = tuple(math.sin(a) for a in _ALPHA)


def _dh(params: UrParams):
    return ((params.d1, 0.0), (0.0, params.a2), (0.0, params.a3), (params.d4, 0.0), (params.d5, 0.0),
            (params.d6, 0.0))


def fk_rows(q, params: UrParams = UR10):
    """tool0 in base as (R rows, p): ((r00, r01, r02), (r10, ...), (r20, ...)), (x, y, z); plain floats."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    px = py = pz = 0.0
    for i, (d, a) in enumerate(_dh(params)):
        th = float(q[i])
        ct, st = math.cos(th), math.sin(th)
        ca, sa = _CA[i], _SA[i]
        # local A = Rz(th) Tz(d) Tx(a) Rx(alpha): rotation columns and translation
        m00, m01, m02 = ct, -st * ca, st * sa
        m10, m11, m12 = st, ct * ca, -ct * sa
        m20, m21, m22 = 0.0, sa, ca
        tx, ty, tz = a * ct, a * st, d
        px, py, pz = (px + r00 * tx + r01 * ty + r02 * tz, py + r10 * tx + r11 * ty + r12 * tz,
                      pz + r20 * tx + r21 * ty + r22 * tz)
        r00, r01, r02 = r00 * m00 + r01 * m10 + r02 * m20, r00 * m01 + r01 * m11 + r02 * m21, r00 * m02 + r01 * m12 + r02 * m22
        r10, r11, r12 = r10 * m00 + r11 * m10 + r12 * m20, r10 * m01 + r11 * m11 + r12 * m21, r10 * m02 + r11 * m12 + r12 * m22
        r20, r21, r22 = r20 * m00 + r21 * m10 + r22 * m20, r20 * m01 + r21 * m11 + r22 * m21, r20 * m02 + r21 * m12 + r22 * m22
    return ((r00, r01, r02), (r10, r11, r12), (r20, r21, r22)), (px, py, pz)


def fk(q, params: UrParams = UR10) -> np.ndarray:
    """tool0 in base, 4x4 (as twin.model.ur10.fk for one configuration)."""
    (a, b, c), p = fk_rows(q, params)
    return np.array([[a[0], a[1], a[2], p[0]], [b[0], b[1], b[2], p[1]], [c[0], c[1], c[2], p[2]],
                     [0.0, 0.0, 0.0, 1.0]])


def rotvec_of_rows(r0, r1, r2) -> tuple[float, float, float]:
    """Rotation vector of the rotation with rows r0, r1, r2 (as twin.model.ur10.matrix_to_rotvec: Shepperd's
    quaternion, w >= 0, angle in [0, pi])."""
    m00, m01, m02 = r0
    m10, m11, m12 = r1
    m20, m21, m22 = r2
    tr = m00 + m11 + m22
    k = max(range(4), key=(tr, m00, m11, m22).__getitem__)
    if k == 0:
        s = 2.0 * math.sqrt(max(1.0 + tr, 0.0))
        w, x, y, z = 0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s
    elif k == 1:
        s = 2.0 * math.sqrt(max(1.0 + m00 - m11 - m22, 0.0))
        w, x, y, z = (m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s
    elif k == 2:
        s = 2.0 * math.sqrt(max(1.0 - m00 + m11 - m22, 0.0))
        w, x, y, z = (m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s
    else:
        s = 2.0 * math.sqrt(max(1.0 - m00 - m11 + m22, 0.0))
        w, x, y, z = (m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    nv = math.sqrt(x * x + y * y + z * z)
    if nv < 1e-12:
        return 0.0, 0.0, 0.0
    f = 2.0 * math.atan2(nv, w) / nv
    return x * f, y * f, z * f


def matrix_to_pose(T) -> tuple[float, float, float, float, float, float]:
    """UR pose (x, y, z, rx, ry, rz) of a 4x4 transform (as twin.model.ur10.matrix_to_pose)."""
    T = np.asarray(T, dtype=float)
    rows = [tuple(float(v) for v in T[i, :3]) for i in range(3)]
    rx, ry, rz = rotvec_of_rows(*rows)
    return float(T[0, 3]), float(T[1, 3]), float(T[2, 3]), rx, ry, rz


def tcp_pose(q, params: UrParams = UR10) -> tuple[float, float, float, float, float, float]:
    """UR pose of tool0 in base for joints q (RTDE actual_TCP_pose with a zero TCP offset), plain floats."""
    (r0, r1, r2), (px, py, pz) = fk_rows(q, params)
    rx, ry, rz = rotvec_of_rows(r0, r1, r2)
    return px, py, pz, rx, ry, rz


def _clip_edge(c: float) -> float:
    if abs(c) <= 1.0:
        return c
    if abs(c) <= 1.0 + _EDGE:
        return math.copysign(1.0, c)
    return math.nan


def _wrap_pi(x: float) -> float:
    y = (x + math.pi) % TWO_PI - math.pi
    return math.pi if y == -math.pi else y


def ik_all(T, params: UrParams = UR10, q6_des: float = 0.0) -> list[tuple[float, ...] | None]:
    """The 8 closed-form branches (None where one does not exist), ordered as twin.model.ur10.ik (row
    4 * shoulder + 2 * wrist + elbow), angles wrapped to (-pi, pi]."""
    T = np.asarray(T, dtype=float)
    r00, r01, r02, px = (float(v) for v in T[0])
    r10, r11, r12, py = (float(v) for v in T[1])
    r20, r21, r22, pz = (float(v) for v in T[2])
    a2, a3, d4, d6, d1, d5 = params.a2, params.a3, params.d4, params.d6, params.d1, params.d5
    out: list[tuple[float, ...] | None] = [None] * 8
    p5x, p5y = px - d6 * r02, py - d6 * r12
    r = math.hypot(p5x, p5y)
    if r < 1e-12:
        return out
    psi = math.atan2(p5y, p5x)
    s = _clip_edge(d4 / r)
    if math.isnan(s):
        return out
    asn = math.asin(s)
    for i, q1 in enumerate((psi + asn, psi + math.pi - asn)):
        s1, c1 = math.sin(q1), math.cos(q1)
        # z1 = (s1, -c1, 0)
        c5 = _clip_edge(r02 * s1 - r12 * c1)
        if math.isnan(c5):
            continue
        acs5 = math.acos(c5)
        # inv(A1): A1 = Rz(q1) Tz(d1) Rx(pi/2): rows of its rotation are columns of (c1, s1, 0), (0, 0, 1), (s1, -c1, 0)
        for j, q5 in enumerate((acs5, -acs5)):
            s5 = math.sin(q5)
            if abs(s5) < _SINGULAR_S5:
                q6 = q6_des
            else:
                q6 = math.atan2(-(r01 * s1 - r11 * c1) / s5, (r00 * s1 - r10 * c1) / s5)
            # T14 = inv(A1) T inv(A5 A6); only its translation (x, y) and its rotation's (0,0), (1,0) are needed
            c6, s6 = math.cos(q6), math.sin(q6)
            c5_, s5_ = math.cos(q5), math.sin(q5)
            # A5 = Rz(q5) Tz(d5) Rx(-pi/2); A6 = Rz(q6) Tz(d6)
            # A56 rotation M = Rz5 Rx(-pi/2) Rz6, translation t = Rz5 Rx(-pi/2) (0, 0, d6) + (0, 0, d5)
            m00, m01, m02 = c5_ * c6, -c5_ * s6, -s5_
            m10, m11, m12 = s5_ * c6, -s5_ * s6, c5_
            m20, m21, m22 = -s6, -c6, 0.0
            tx, ty, tz = -s5_ * d6, c5_ * d6, d5
            # inv(A56): rotation M^T, translation -M^T t
            ix = -(m00 * tx + m10 * ty + m20 * tz)
            iy = -(m01 * tx + m11 * ty + m21 * tz)
            iz = -(m02 * tx + m12 * ty + m22 * tz)
            # T * inv(A56): rotation R M^T, translation R i + p
            b00 = r00 * m00 + r01 * m01 + r02 * m02
            b10 = r10 * m00 + r11 * m01 + r12 * m02
            b20 = r20 * m00 + r21 * m01 + r22 * m02
            bx = r00 * ix + r01 * iy + r02 * iz + px
            by = r10 * ix + r11 * iy + r12 * iz + py
            bz = r20 * ix + r21 * iy + r22 * iz + pz
            # inv(A1) applied: rotation rows (c1, s1, 0), (0, 0, 1), (s1, -c1, 0); translation -(0, d1, 0) after
            t00 = c1 * b00 + s1 * b10
            t10 = b20
            tx14 = c1 * bx + s1 * by
            ty14 = bz - d1
            c3 = _clip_edge((tx14 * tx14 + ty14 * ty14 - a2 * a2 - a3 * a3) / (2.0 * a2 * a3))
            if math.isnan(c3):
                continue
            acs3 = math.acos(c3)
            q234 = math.atan2(t10, t00)
            for k, q3 in enumerate((acs3, -acs3)):
                q2 = math.atan2(ty14, tx14) - math.atan2(a3 * math.sin(q3), a2 + a3 * math.cos(q3))
                q4 = q234 - q2 - q3
                out[4 * i + 2 * j + k] = tuple(_wrap_pi(v) for v in (q1, q2, q3, q4, q5, q6))
    return out


def ik_nearest(T, q_ref, params: UrParams = UR10) -> np.ndarray:
    """The IK solution nearest q_ref after 2 pi wrapping within the limits (as twin.model.ur10.ik_nearest).
    Raises ValueError if the pose is unreachable."""
    qr = [float(v) for v in q_ref]
    sols = ik_all(T, params, q6_des=qr[5])
    lo, hi = params.q_min, params.q_max
    best, best_d = None, math.inf
    for sol in sols:
        if sol is None:
            continue
        cand = []
        for i in range(6):
            v = sol[i] + TWO_PI * round((qr[i] - sol[i]) / TWO_PI)
            if v > hi[i] + 1e-12:
                v -= TWO_PI
            if v < lo[i] - 1e-12:
                v += TWO_PI
            cand.append(min(max(v, lo[i]), hi[i]))
        d = sum((c - r) ** 2 for c, r in zip(cand, qr))
        if d < best_d:
            best, best_d = cand, d
    if best is None:
        raise ValueError(f"pose unreachable for {params.name}")
    return np.array(best)


__all__ = ["fk", "fk_rows", "ik_all", "ik_nearest", "matrix_to_pose", "pose_to_matrix", "tcp_pose"]
