"""Motion sources for the simulated IMU: the exact 3D rocking model as a callable.

`ModelMotion(model, rock, sensor_body)` is a callable `motion(t) -> (R_world_body, omega_world,
accel_world_at_sensor)` for monotonically increasing t: the object rocks with its apex fixed (twin.model.dynamics,
loss-free unless the model has damping), integrated incrementally with scipy's DOP853; the sensor point's
acceleration comes from the model's exact angular acceleration (Kane form), not from finite differences.
Pure math: no pybullet.
"""
from __future__ import annotations

import math

import numpy as np
from scipy import integrate

from twin.model.dynamics import FixedApex, RockingModel


class ModelMotion:
    def __init__(self, model: RockingModel, rock: float, sensor_body=(0.0, 0.0, 0.0), *, psi0: float = 0.0,
                 apex_xy=(0.0, 0.0), rtol: float = 1e-10):
        if model.hee is None:
            raise ValueError("the model needs hee (apex height)")
        model.kin.check_rocking_angle(rock, model.hee)
        self.model = model
        self.apex = FixedApex((float(apex_xy[0]), float(apex_xy[1]), model.hee))
        self.sensor_body = np.asarray(sensor_body, dtype=float)
        self._rhs = model._reduced_rhs(model.hee)
        self._t = 0.0
        self._y = np.array([rock, 0.0, psi0])  # phi, phi_dot, psi
        self.rtol = rtol

    def state(self) -> tuple[float, float, float, float]:
        """(t, phi, phi_dot, psi) of the last evaluation."""
        return self._t, float(self._y[0]), float(self._y[1]), float(self._y[2])

    def __call__(self, t: float):
        if t < self._t - 1e-12:
            raise ValueError(f"ModelMotion needs increasing times (got {t} after {self._t})")
        if t > self._t:
            sol = integrate.solve_ivp(self._rhs, (self._t, t), self._y, method="DOP853", rtol=self.rtol,
                                      atol=self.rtol * 0.1)
            if not sol.success:
                raise ArithmeticError(sol.message)
            self._y = sol.y[:, -1]
            self._t = t
        phi, dphi, psi = self._y
        rot, w, _, acc = self.model.point_kinematics(self.apex, t, (psi, phi, dphi), self.sensor_body)
        return rot, w, acc


def default_row1_motion(rock: float = math.radians(14), tilt: float | None = None, sensor_body=None,
                        preset: str = "cad_1p04kg", ab: float = 1.35, damping: float = 0.0) -> ModelMotion:
    """The paper's Table I row 1 object (AB 1.35 m, hee 1.26 m) rocking at `rock`, or at a given tilt."""
    from twin.model.geometry import load_preset

    pre = load_preset(preset)
    hee = 1.26 if tilt is None else ab * math.cos(tilt)
    model = RockingModel(pre, ab, hee, damping=damping)
    if sensor_body is None:
        sensor_body = (pre.geometry.rim_radius, 0.0, 0.5)  # on the rod, 0.5 m above B (an assumption)
    return ModelMotion(model, rock, sensor_body)
