"""The force the holder applies at the apex, and where the cage's ring must be for it (pure).

The cage is a plate with a hole around the rod (6 cm hole, 0.9 cm rod: a clearance c of about 25 mm;
docs/sources.md s2); it does not hold the rod at a point. The rod rests against the ring where the holding force
presses it, so the point A of the rod that the ring touches lies c from the hole's centre, against that force:

    hole centre = A + c f_hat,    f_hat = the force on the rod at A, perpendicular to the rod, normalised.

At rest the force balances gravity's moment about the contact G (the floor's force passes through G): with r =
A - G and e1, e2 two directions perpendicular to the rod, f = a e1 + b e2 solves r x f = -(c_m - G) x m g in the
least-squares sense (the component of gravity's moment along r -- the rocking axis -- is what rocks the object;
no force at A acts on it). While the arm accelerates the apex, the rod presses the ring harder on one side: to
first order f = f_static + m_eff a_A, with m_eff the part of the object's mass the apex carries (about 0.3 kg for
the paper's object, measured in the twin). Placing the ring so that it leads the rod by c in the direction of f
keeps the rod on the ring, at the point the model pins, instead of letting it cross the hole and slide along its
axis (the twin measured AB drifting 2-6 mm a step with late moves otherwise).
"""
from __future__ import annotations

import math

import numpy as np

from twin.model.kinematics import Configuration


def holding_force(conf: Configuration, rod_direction_body, com_body, mass: float, g: float = 9.81) -> np.ndarray:
    """The static force (N, world) the holder applies at the apex, perpendicular to the rod (see the module)."""
    u = conf.rotation @ np.asarray(rod_direction_body, dtype=float)
    com = conf.disk_centre + conf.rotation @ np.asarray(com_body, dtype=float)
    m_g = np.cross(com - conf.contact, np.array([0.0, 0.0, -mass * g]))
    e1 = np.cross(u, [0.0, 0.0, 1.0])
    n1 = float(np.linalg.norm(e1))
    if n1 < 1e-12:  # a vertical rod: any horizontal pair
        e1 = np.array([1.0, 0.0, 0.0])
    else:
        e1 = e1 / n1
    e2 = np.cross(u, e1)
    r = conf.apex - conf.contact
    basis = np.column_stack([np.cross(r, e1), np.cross(r, e2)])
    coef, *_ = np.linalg.lstsq(basis, -m_g, rcond=None)
    return coef[0] * e1 + coef[1] * e2


def ring_offset(force, rod_direction_world, clearance: float) -> np.ndarray:
    """hole centre - A: `clearance` along the force's part perpendicular to the rod (zero for no force)."""
    u = np.asarray(rod_direction_world, dtype=float)
    f = np.asarray(force, dtype=float)
    f = f - (f @ u) * u
    n = float(np.linalg.norm(f))
    if n < 1e-12 or not math.isfinite(n):
        return np.zeros(3)
    return clearance * f / n


__all__ = ["holding_force", "ring_offset"]
