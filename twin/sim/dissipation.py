"""The twin's one-parameter dissipation model: a viscous damper about the apex-contact axis (pure numpy).

Why this model: PyBullet's rolling friction locked the object once the pivot squeezed it (docs/sources.md s10), and
contact damping is tied to the solver. While the object rocks with the apex A held and the rim rolling without
slip at G, its angular velocity is along the line A-G, so a torque

    tau = -c (omega . a_hat) a_hat,     a_hat = (A - G) / |A - G|

opposes exactly the rocking and nothing else (no torque about the other axes, hence no force on a still object).
It removes power c (omega . a_hat)^2 >= 0. c = 0 makes the twin loss-free.

Calibration of the default c (docs/sources.md s10 reported ~0.69 per rock for c = 0.075 N m s/rad): "per rock" here is
one half-period swing from one extreme of the rocking angle phi to the other, and the decay is |phi_k+1| / |phi_k|
of successive extremes. `benchmarks/bench_twin.py --calibrate` measures it in the scene for the Table I row 1
hold (AB 1.35 m, hee 1.26 m, caged, 10 deg release), and DEFAULT_DAMPING is the value whose measured decay is
0.70 (see the number it prints; the decay depends weakly on tilt and amplitude). Measured (cage, 10 deg, first
4 swings): c = 0.05 -> 0.777, 0.075 -> 0.683, 0.100 -> 0.599; bisection: c = 0.0703 -> 0.700 (ideal pivot at the
same c: 0.705; 3 deg release: 0.703). The cage's ring friction is part of what was calibrated.
Re-measured with the issue-3 cage (rod-ring friction 0.8, stiff pair contact, 50 solver iterations, base at
y = -0.9 m): the same figures to 3 digits (0.7774 / 0.6833 / 0.5985; c = 0.0703 -> 0.7001). Undamped (c = 0)
the caged object decays 1.0001 per rock (the pivot 1.0000): the cage's own loss, 0.3-0.45 % of the rocking energy
per period (benchmarks/bench_twin.py --cage-table), does not show in the amplitude ratio, so the calibrated c is
in effect the damper's alone, and the cage-vs-pivot difference at equal c (0.700 vs 0.705) is geometric (the rod
rests 25.5 mm off the hole centre, so the caged object turns about a slightly different axis).
Re-measured after the issue-3 follow-up (standard-URDF cylinders instead of capsules for the rod and the ring,
floor pair off for the arm links that cannot reach it, IMU fed at 500 Hz): the same figures to 4 digits
(0.7774 / 0.6833 / 0.5985; c = 0.0703 -> 0.7001; pivot 0.7051; 3 deg release 0.7038; undamped 1.0001).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: N m s/rad. Calibrated with `benchmarks/bench_twin.py --calibrate` (decay 0.70 per rock, see the module doc).
DEFAULT_DAMPING = 0.070


def rim_lowest_point(disk_centre, rotation, rim_radius: float) -> np.ndarray:
    """The point of the rim circle (radius R in the body x-y plane around the disk centre) lowest in the world:
    the floor contact when the rim touches the floor."""
    n = np.asarray(rotation, dtype=float)[:, 2]
    d = np.array([0.0, 0.0, -1.0]) + n[2] * n  # -e_z projected onto the base plane
    s = float(np.linalg.norm(d))
    if s < 1e-12:  # lying flat: every rim point is lowest; take the body +x direction (B at phi = 0)
        d, s = np.asarray(rotation, dtype=float)[:, 0], 1.0
    return np.asarray(disk_centre, dtype=float) + rim_radius * d / s


@dataclass(frozen=True)
class AxisDamper:
    """tau = -c (omega . a_hat) a_hat about the apex-contact axis. c in N m s/rad."""

    c: float = DEFAULT_DAMPING

    def __post_init__(self):
        if not (isinstance(self.c, (int, float)) and math.isfinite(self.c) and self.c >= 0):
            raise ValueError(f"damping c must be a finite number >= 0 N m s/rad, got {self.c!r}")

    def torque(self, omega_world, apex_world, contact_world) -> np.ndarray:
        """World-frame torque on the object."""
        if self.c == 0.0:
            return np.zeros(3)
        axis = np.asarray(apex_world, dtype=float) - np.asarray(contact_world, dtype=float)
        n = float(np.linalg.norm(axis))
        if n < 1e-9:
            return np.zeros(3)
        a = axis / n
        return -self.c * float(np.dot(omega_world, a)) * a

    def power(self, omega_world, apex_world, contact_world) -> float:
        """Mechanical power the damper takes out (>= 0), W."""
        return -float(np.dot(self.torque(omega_world, apex_world, contact_world), omega_world))
