"""The reduced fixed-apex rocking dynamics, tabulated for the filter and the zero-velocity predictor (one
table per apex height): phi_ddot(phi, phi_dot) of twin.model.dynamics.RockingModel's reduced form, with a
stiffness scale and a damping the adaptive estimator learns. Split out of twin.estimation.estimator (which
re-exports it). Imports no pybullet.
"""
from __future__ import annotations

import math

import numpy as np

from twin.model.dynamics import RockingModel


class ReducedTable:
    """phi_ddot(phi, phi_dot) of RockingModel's reduced fixed-apex form at one apex height, tabulated.

    phi_ddot = -(a(phi) phi_dot^2 + k b(phi) + c e(phi) phi_dot) with a = M'/(2M), b = V'/M, e = kd/M, linear
    interpolation on a uniform phi grid (clamped outside it); k (stiffness scale) and c (damping) default to 1 and
    the table's `damping`. Also V(phi) and M(phi) for energies.

    The stiffness scale k multiplies the potential term only: k = 1/r^2 is the model's conservative dynamics with
    time stretched by r (phi(t) -> phi(t / r) leaves a phi_dot^2 invariant), so the period scales as 1/sqrt(k)."""

    def __init__(self, model: RockingModel, h: float, step: float = 5e-4, span: float = math.radians(60.0),
                 damping: float | None = None):
        n = int(math.ceil(span / step))
        self.phi0 = -n * step
        self.step = step
        self.grid = np.arange(-n, n + 1) * step
        terms = np.array([model.reduced_terms(float(p), h) for p in self.grid])
        m, dm, v, dv, kd = terms.T
        self.a = 0.5 * dm / m
        self.b = dv / m
        self.e = kd / m
        self.m = m
        self.v = v
        self.damping = model.damping if damping is None else float(damping)
        self.h = h
        self._al, self._bl, self._el = self.a.tolist(), self.b.tolist(), self.e.tolist()
        self._n = len(self.grid)
        coef = np.vstack([self.a, self.b, self.e])
        self._c0 = coef[:, :-1].copy()  # value at the left node of each cell
        self._c1 = np.diff(coef, axis=1)  # slope per cell

    def terms(self, phi: np.ndarray):
        """(a, b, e) at the angles phi (arrays; linear interpolation, clamped at the table's ends)."""
        x = np.clip((phi - self.phi0) * (1.0 / self.step), 0.0, self._n - 1.000001)
        i = x.astype(np.intp)
        f = x - i
        return self._c0[:, i] + f * self._c1[:, i]

    def accel(self, phi: np.ndarray, w: np.ndarray, stiffness=1.0, damping=None) -> np.ndarray:
        """phi_ddot for arrays (stiffness scale and damping: scalars or arrays like phi; damping None: the table's)."""
        a, b, e = self.terms(phi)
        c = self.damping if damping is None else damping
        return -((a * w + c * e) * w + stiffness * b)

    def accel_scalar(self, phi: float, w: float, stiffness: float = 1.0, damping: float | None = None) -> float:
        x = (phi - self.phi0) / self.step
        i = int(x)
        if i < 0:
            i, f = 0, 0.0
        elif i >= self._n - 1:
            i, f = self._n - 2, 1.0
        else:
            f = x - i
        al, bl, el = self._al, self._bl, self._el
        a = al[i] + f * (al[i + 1] - al[i])
        b = bl[i] + f * (bl[i + 1] - bl[i])
        e = el[i] + f * (el[i + 1] - el[i])
        c = self.damping if damping is None else damping
        return -(a * w * w + stiffness * b + c * e * w)

    def energy(self, phi: float, w: float) -> float:
        return 0.5 * float(np.interp(phi, self.grid, self.m)) * w * w + float(np.interp(phi, self.grid, self.v))


__all__ = ["ReducedTable"]
