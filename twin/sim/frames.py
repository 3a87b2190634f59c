"""PyBullet frame conversions shared by the scene and its holders (twin.sim.scene, twin.sim.holders).

PyBullet gives orientations as (x, y, z, w) quaternions, and a body's "base" or a link's frame for dynamics
and constraints is its centre-of-mass (inertial) frame, not the URDF link frame; these helpers convert.
"""
from __future__ import annotations

import math

import numpy as np
import pybullet as p


def quat_to_matrix(q) -> np.ndarray:
    """3x3 rotation of a PyBullet (x, y, z, w) quaternion."""
    return np.array(p.getMatrixFromQuaternion(q)).reshape(3, 3)


def matrix_to_quat(r: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix (Shepperd's method)."""
    r = np.asarray(r, dtype=float)
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w, x, y, z = 0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2
        w, x, y, z = (r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s
    elif r[1, 1] > r[2, 2]:
        s = math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2
        w, x, y, z = (r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s
    else:
        s = math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2
        w, x, y, z = (r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return (x / n, y / n, z / n, w / n)


def link_frame_world(client: int, body: int, link: int) -> np.ndarray:
    """World pose (4x4) of a link's URDF frame (forward kinematics recomputed)."""
    ls = p.getLinkState(body, link, computeForwardKinematics=1, physicsClientId=client)
    t = np.eye(4)
    t[:3, :3] = quat_to_matrix(ls[5])
    t[:3, 3] = ls[4]
    return t


def link_point_in_com_frame(client: int, body: int, link: int, point_link) -> list[float]:
    """A point given in a link's URDF frame, expressed in that link's centre-of-mass frame (PyBullet's
    constraint frames are in the COM frame)."""
    info = p.getDynamicsInfo(body, link, physicsClientId=client)
    pos, r = np.array(info[3]), quat_to_matrix(info[4])
    return (r.T @ (np.asarray(point_link) - pos)).tolist()


def link_orientation_in_com_frame(client: int, body: int, link: int) -> tuple[float, float, float, float]:
    """The link's URDF frame orientation in its centre-of-mass frame, (x, y, z, w)."""
    info = p.getDynamicsInfo(body, link, physicsClientId=client)
    return matrix_to_quat(quat_to_matrix(info[4]).T)
