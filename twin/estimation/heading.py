"""The object's heading psi read from the IMU's fused orientation, not integrated from a rate.

With the object's orientation R = Rz(psi) Rz(pi/2) Ry(theta) Rz(phi) (docs/ARCHITECTURE.md, conventions), the
base normal (body +z) in the world is Rz(psi + pi/2) (sin theta, 0, cos theta): its azimuth is psi + pi/2,
whatever phi, and well defined while the object is tilted (theta is about 21 deg at Table I row 1; an error e in
the fused tilt moves the azimuth by at most about e / sin(theta)). The BNO055 in its IMU (no magnetometer)
fusion mode reports the orientation against a world frame whose heading is its own power-on reference
(docs/sources.md s8), so the tracker is given the object's heading once (the start pose) and follows the
changes of the azimuth from there, unwrapped. Unlike an integral of the estimated psi_dot, it accumulates no
error from the rate's model: what drifts is only the fused heading itself (the sensor's gyro bias, which its
fusion estimates).

Pure numpy; imports nothing from sim/.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np


def base_normal_azimuth(quat: Sequence[float], r_bs: np.ndarray) -> float:
    """Azimuth (rad, in the IMU's world frame) of the object's base normal, from a sensor-to-world quaternion
    (w, x, y, z) and the mount R_bs (sensor axes in the body frame). Raises ValueError if the quaternion is
    degenerate."""
    qw, qx, qy, qz = (float(v) for v in quat)
    n = qw * qw + qx * qx + qy * qy + qz * qz
    if not (math.isfinite(n) and n > 0.25):
        raise ValueError("degenerate quaternion")
    s = 2.0 / n
    r_ws = np.array([[1 - s * (qy * qy + qz * qz), s * (qx * qy - qw * qz), s * (qx * qz + qw * qy)],
                     [s * (qx * qy + qw * qz), 1 - s * (qx * qx + qz * qz), s * (qy * qz - qw * qx)],
                     [s * (qx * qz - qw * qy), s * (qy * qz + qw * qx), 1 - s * (qx * qx + qy * qy)]])
    normal = r_ws @ np.asarray(r_bs, dtype=float).T[:, 2]  # body +z: R_wb e_z = R_ws R_bs^T e_z
    return math.atan2(float(normal[1]), float(normal[0]))


class HeadingTracker:
    """psi from the fused orientation, referenced once: `reference(psi)` says what the heading is at the next
    sample; each `update(quat)` returns the heading then (unwrapped), or None before a reference."""

    def __init__(self, r_bs: np.ndarray):
        self.r_bs = np.asarray(r_bs, dtype=float)
        self._pending: float | None = None
        self._offset: float | None = None
        self._last: float | None = None  # the last azimuth, unwrapped
        self.psi: float | None = None

    def reference(self, psi: float) -> None:
        self._pending = float(psi)

    def update(self, quat: Sequence[float]) -> float | None:
        az = base_normal_azimuth(quat, self.r_bs)
        if self._last is not None:
            az = self._last + math.remainder(az - self._last, 2.0 * math.pi)
        self._last = az
        if self._pending is not None:
            self._offset = self._pending - az
            self._pending = None
        if self._offset is None:
            return None
        self.psi = az + self._offset
        return self.psi


def heading_at_sample(tracker: HeadingTracker | None, quat: Sequence[float], fused_phi: float,
                      phi: float) -> float | None:
    """The heading at this sample as the controller (and the replay of its runs) tracks it, or None when there
    is no fused reading (no tracker, a degenerate quaternion, no reference yet): the caller then integrates the
    estimated rate.

    The fused orientation's split of the turn about the rod into psi and phi is poor at the object's tilt (an
    error e of its 'up' moves psi by about e / sin(theta) and phi by about -e / tan(theta)) while their sum is
    good (about e tan(theta / 2)); the estimator's phi is good: psi = (psi + phi)_fused - phi_estimated, with
    `fused_phi` the fused rocking angle of the same sample (the estimator's measurement) and `phi` the estimate.
    Measured at Table I row 1 (docs/gait.md): the heading at the zeros 1.2 deg off -> 0.01 deg."""
    if tracker is None:
        return None
    try:
        psi_fused = tracker.update(quat)
    except ValueError:
        return None
    if psi_fused is None:
        return None
    if math.isfinite(fused_phi) and math.isfinite(phi):
        return psi_fused + (fused_phi - phi)
    return psi_fused


__all__ = ["HeadingTracker", "base_normal_azimuth", "heading_at_sample"]
