"""A re-run of the authors' coarse numerical pipeline behind the paper's dpred (docs/sources.md s4).

The published dpred came from: the velocity field of Eq. (1) sampled on a 10 x 80 grid over the annulus (10 radii
between the inner and outer circle, 80 polar angles), interpolated (natural-neighbour in MATLAB), integrated with
5 mm Euler steps, switching from the field that approaches the inner circle to the one that leaves it when G
comes within 5 mm of the inner circle; the step ends when G is back at the release radius. The relocation then
follows the same chord rule as the exact planner.

scipy has no natural-neighbour interpolation; this module uses piecewise-linear (Delaunay barycentric)
interpolation of the sampled field, normalised to unit length: a stated difference. The point of the module is
to show *why* dpred is much smaller than the exact displacement: the leaf approaches the inner circle only to
rho(phi0) - rho_inner (7.5 mm for Table I row 1), so switching 5 mm from the inner circle cuts every step's
sweep short. It is a diagnostic, not a planner: use twin.model.planner for plans.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import LinearNDInterpolator

from twin.model.kinematics import ConeKinematics


@dataclass(frozen=True)
class CoarseResult:
    displacement: float  # m, after `steps` steps
    sweep: float  # rad, |angle swept about A'| of one step
    contact: np.ndarray  # (n, 2) one step's trace relative to A', release on the -x axis
    euler_steps: int
    completed: bool = True  # False: the trace left the sampled grid (or ran out of steps) before turning back


def _field_grid(kin: ConeKinematics, h: float, n_rad: int, n_ang: int, sense: int, inward: bool):
    rho_in, rho_out = kin.annulus(h)
    radii = np.linspace(rho_in, rho_out, n_rad)
    angles = np.linspace(0, 2 * math.pi, n_ang, endpoint=False)
    pts, vals = [], []
    for r in radii:
        # the field is rotationally symmetric: one sample per radius, parallel-transported round the annulus
        v = kin.velocity_field(np.array([r, 0.0]), h, sense=sense, inward=inward)
        for a in angles:
            c, s = math.cos(a), math.sin(a)
            pts.append((r * c, r * s))
            vals.append((c * v[0] - s * v[1], s * v[0] + c * v[1]))
    # close the seam in angle so interpolation near angle 0 is covered
    return LinearNDInterpolator(np.array(pts), np.array(vals))


def coarse_step(kin: ConeKinematics, h: float, rock: float, *, n_rad: int = 10, n_ang: int = 80,
                ds: float = 0.005, switch: float = 0.005, sense: int = -1, max_steps: int = 100000) -> CoarseResult:
    rho_in, _ = kin.annulus(h)
    rho0 = kin.rho(rock, h)
    f_in = _field_grid(kin, h, n_rad, n_ang, sense, True)
    f_out = _field_grid(kin, h, n_rad, n_ang, sense, False)
    p = np.array([-rho0, 0.0])
    trace = [p.copy()]
    switched = False
    completed = False
    n = 0
    while n < max_steps:
        f = f_out if switched else f_in
        v = f(p[0], p[1])
        v = np.asarray(v, dtype=float).reshape(-1)
        if not np.all(np.isfinite(v)):
            break  # left the sampled region
        v = v / np.linalg.norm(v)
        p = p + ds * v
        n += 1
        trace.append(p.copy())
        r = float(np.hypot(*p))
        if not switched and r <= rho_in + switch:
            switched = True
        if switched and r >= rho0:
            completed = True
            break
    trace = np.array(trace)
    a0 = math.atan2(trace[0, 1], trace[0, 0])
    a1 = math.atan2(trace[-1, 1], trace[-1, 0])
    sweep = abs((a1 - a0 + math.pi) % (2 * math.pi) - math.pi)
    return CoarseResult(displacement=float("nan"), sweep=sweep, contact=trace, euler_steps=n, completed=completed)


def coarse_displacement(kin: ConeKinematics, h: float, rock: float, steps: int, **kw) -> CoarseResult:
    """Displacement of A' after `steps` steps with the coarse step trace and the chord rule.

    Each step is the mirror of the previous one (alternating sense), so a pair of chords advances A' by
    2 rho_end (1 - cos(sweep)) along the heading (the sideways parts cancel), with rho_end the trace's end radius.
    """
    one = coarse_step(kin, h, rock, **kw)
    start, end = one.contact[0], one.contact[-1]
    chord = end - start
    mirrored = np.array([chord[0], -chord[1]])
    p = np.zeros(2)
    for i in range(steps):
        p = p + (chord if i % 2 == 0 else mirrored)
    return CoarseResult(displacement=float(np.hypot(*p)), sweep=one.sweep, contact=one.contact,
                        euler_steps=one.euler_steps, completed=one.completed)
