"""Gait planner (paper Sec. V-A): rocking steps concatenated with the ICRA relocation rule.

One step: the object is released at rest with its contact at rim angle +-phi0 (arc BX = phi0 R), rocks passively
through phi = 0 to -+phi0 while the apex A is held still, and the contact G sweeps the angle Delta-alpha about A'
(the apex's foot). Steps alternate counter-clockwise / clockwise.

Relocation (ICRA rule): at the end of step i, A is moved at constant height hee so that its foot moves by the
chord of that step's contact trace,

    A'_{i+1} = A'_i + (G_end,i - G_start,i),

equivalently the object pivots about the vertical through G_end,i by minus the swept angle. The horizontal
direction from the contact to A' (the *lean*, the gait's heading) is then restored after every relocation, the
sideways parts of two consecutive chords cancel, and A'_i A'_{i+2} points along the heading. A turn rotates
the heading by a given angle at the relocation that ends each step pair (the paper's "align A'_i A'_{i+2} with
the desired direction").

The leaf is exact (closed-form tilt, heading by adaptive quadrature with an absolute tolerance `tol`, default
1e-12 rad); every step of a plan with constant hee and phi0 has the same leaf up to a rigid motion, so the
quadrature is done once per plan.

This module imports no pybullet.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from twin.model.geometry import ConeGeometry
from twin.model.kinematics import QUAD_TOL, ConeKinematics


@dataclass(frozen=True)
class GaitSpec:
    """What to plan. Lengths in metres, angles in radians."""

    ab: float
    hee: float
    rock: float  # phi0 = arc BX / R
    steps: int
    heading: float = math.pi / 2  # direction of travel, from +x (default: +y, like the paper's Fig. 6)
    turn_per_pair: float = 0.0  # heading change at the relocation ending each step pair
    start: tuple[float, float] = (0.0, 0.0)  # A'_1, the apex foot before the first step
    first_sense: int = -1  # -1: first step clockwise about A' (contact from +phi0 to -phi0), +1 counter-clockwise

    def __post_init__(self):
        if not (isinstance(self.steps, int) and self.steps >= 1):
            raise ValueError(f"steps must be a positive whole number, got {self.steps!r}")
        if self.first_sense not in (-1, 1):
            raise ValueError("first_sense must be +1 or -1")
        for name in ("heading", "turn_per_pair"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite")


@dataclass(frozen=True)
class StepPlan:
    index: int
    sense: int  # +1 counter-clockwise about A', -1 clockwise
    phi_start: float
    phi_end: float
    apex: np.ndarray  # (3,) apex position held during the step
    heading: float  # lean direction during the step (contact -> A'), rad
    psi_start: float  # object heading angle psi at release
    contact: np.ndarray  # (n, 2) contact trace G on the floor
    sweep: float  # signed angle swept by G about A', rad

    @property
    def contact_start(self) -> np.ndarray:
        return self.contact[0]

    @property
    def contact_end(self) -> np.ndarray:
        return self.contact[-1]


@dataclass(frozen=True)
class GaitPlan:
    spec: GaitSpec
    steps: tuple[StepPlan, ...]
    waypoints: np.ndarray  # (steps + 1, 3) apex positions: before step 1, then after each relocation
    rho_inner: float
    rho_outer: float
    rho_start: float  # |G - A'| at release
    sweep: float  # |Delta-alpha| of one step, rad
    heading_change_per_step: float  # psi(end) - psi(start) of one step's leaf (sign for the first step)
    tol: float = QUAD_TOL
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def displacement(self) -> float:
        """Distance between A' before the first step and after the last relocation."""
        return float(np.linalg.norm(self.waypoints[-1, :2] - self.waypoints[0, :2]))

    @property
    def step_forward(self) -> float:
        """Mean forward progress per step."""
        return self.displacement / len(self.steps)

    @property
    def sideways_swing(self) -> float:
        """Largest sideways distance of an apex waypoint from its step pair's line: the line through the pair's
        first A' along the pair's heading (the lean). Walking straight every pair starts on the line through A'_1
        along the heading, so this is the zig-zag of the apex across the line of travel; with a turn it is the
        same zig-zag, measured in each pair's own frame (not the curve of the path: `offset_from_start_line`)."""
        w = self.waypoints[:, :2]
        worst = 0.0
        for i, st in enumerate(self.steps):
            first = (i // 2) * 2
            h = self.steps[first].heading
            side = np.array([-math.sin(h), math.cos(h)])
            worst = max(worst, abs(float((w[i + 1] - w[first]) @ side)))
        return worst

    @property
    def offset_from_start_line(self) -> float:
        """Largest sideways distance of an apex waypoint from the line through A'_1 along the initial heading
        (equal to `sideways_swing` walking straight; with a turn it includes the curve of the path)."""
        h = self.spec.heading
        side = np.array([-math.sin(h), math.cos(h)])
        return float(np.max(np.abs((self.waypoints[:, :2] - self.waypoints[0, :2]) @ side)))

    @property
    def turn_jog(self) -> float:
        """How far A' jumps sideways at each turn: the relocation ending a pair pivots the object about the
        vertical through its contact G_end, so A' (rho_release from G) moves on a circle about G by the turn,
        2 rho_release sin(|turn| / 2); 0 walking straight."""
        return 2.0 * self.rho_start * abs(math.sin(self.spec.turn_per_pair / 2.0))

    @property
    def first_pair_direction(self) -> float:
        """Direction of A'_1 -> A'_3 (the first step pair's advance, the jog of its turn included), rad from +x;
        the heading (lean) walking straight. NaN for a one-step plan."""
        if len(self.steps) < 2:
            return float("nan")
        d = self.waypoints[2, :2] - self.waypoints[0, :2]
        return math.atan2(d[1], d[0])

    @property
    def final_heading(self) -> float:
        """The lean (contact -> A' direction) after the last relocation, rad from +x: the initial heading plus
        one turn per completed step pair."""
        return self.spec.heading + (len(self.steps) // 2) * self.spec.turn_per_pair

    def contact_trace(self) -> np.ndarray:
        return np.vstack([s.contact for s in self.steps])


class GaitPlanner:
    """Plans gaits for an object geometry (exact kinematics)."""

    def __init__(self, geometry: ConeGeometry):
        self.geometry = geometry

    def kinematics(self, ab: float) -> ConeKinematics:
        return ConeKinematics(self.geometry, ab)

    def plan(self, spec: GaitSpec, *, samples_per_step: int = 41, tol: float = QUAD_TOL) -> GaitPlan:
        kin = self.kinematics(spec.ab)
        h = spec.hee
        kin.check_height(h)
        kin.check_rocking_angle(spec.rock, h)
        rho_in, rho_out = kin.annulus(h)
        phi0 = spec.rock
        # one leaf, shared by every step up to a rigid motion (and a mirror for the other sense)
        phis = np.linspace(phi0, -phi0, samples_per_step)
        # heading change from phi0 to each sample (odd integrand around 0: exact quadrature per sample)
        dpsi = np.array([kin.heading_change(phi0, p, h, tol=tol) for p in phis])
        lean_off = np.array([kin.lean_offset_angle(p, h) for p in phis])
        thetas = np.array([kin.tilt(p, h) for p in phis])
        uv = np.array([kin.uv(p, t) for p, t in zip(phis, thetas)])
        # G relative to A' in the frame where the lean direction at release is +x:
        # G - A' = -Rz(psi + pi/2)(u, v) with psi + pi/2 = lean - lean_off(phi0) + dpsi(phi)
        ang = -lean_off[0] + dpsi
        rel = -np.column_stack([np.cos(ang) * uv[:, 0] - np.sin(ang) * uv[:, 1],
                                np.sin(ang) * uv[:, 0] + np.cos(ang) * uv[:, 1]])
        polar0 = math.atan2(rel[0, 1], rel[0, 0])
        polar_end = math.atan2(rel[-1, 1], rel[-1, 0])
        sweep_cw = (polar_end - polar0 + math.pi) % (2 * math.pi) - math.pi  # from +phi0 to -phi0
        # which direction (phi0 -> -phi0) is clockwise is a property of the geometry; find it:
        sense_of_pos_start = 1 if sweep_cw > 0 else -1

        steps = []
        p = np.array(spec.start, dtype=float)
        heading = spec.heading
        waypoints = [np.array([p[0], p[1], h])]
        for i in range(spec.steps):
            sense = spec.first_sense if i % 2 == 0 else -spec.first_sense
            mirror = sense != sense_of_pos_start  # start at -phi0 instead of +phi0
            c, s = math.cos(heading), math.sin(heading)
            local = rel.copy()
            if mirror:
                local[:, 1] = -local[:, 1]
            world = p + np.column_stack([c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1]])
            phi_s = -phi0 if mirror else phi0
            psi_s = kin.psi_for_lean(phi_s, h, heading)
            sweep = math.atan2(world[-1, 1] - p[1], world[-1, 0] - p[0]) - math.atan2(world[0, 1] - p[1], world[0, 0] - p[0])
            sweep = (sweep + math.pi) % (2 * math.pi) - math.pi
            steps.append(StepPlan(index=i, sense=sense, phi_start=phi_s, phi_end=-phi_s,
                                  apex=np.array([p[0], p[1], h]), heading=heading, psi_start=psi_s,
                                  contact=world, sweep=sweep))
            # relocation: A' moves by the chord; at the end of a pair, turn about G_end
            chord = world[-1] - world[0]
            if i % 2 == 1 and spec.turn_per_pair != 0.0:
                ct, st = math.cos(spec.turn_per_pair), math.sin(spec.turn_per_pair)
                back = p - world[0]  # A' relative to G at release, rotated about G_end by the turn
                p = world[-1] + np.array([ct * back[0] - st * back[1], st * back[0] + ct * back[1]])
                heading += spec.turn_per_pair
            else:
                p = p + chord
            waypoints.append(np.array([p[0], p[1], h]))
        return GaitPlan(spec=spec, steps=tuple(steps), waypoints=np.array(waypoints), rho_inner=rho_in,
                        rho_outer=rho_out, rho_start=float(np.hypot(*rel[0])), sweep=abs(sweep_cw),
                        heading_change_per_step=float(dpsi[-1]), tol=tol)

    # ---- goals and workspace ------------------------------------------------------------------------------
    def plan_to_goal(self, *, ab: float, hee: float, rock: float, start, goal, base_xy, reach: float,
                     turn_per_pair: float = 0.0, tol: float = QUAD_TOL) -> "GoalPlan":
        """Plan a straight gait from A' = `start` towards `goal`, keeping every apex waypoint within `reach`
        (horizontal radius at the apex height) of the robot base at `base_xy`.

        Raises ValueError if the start or the goal lies outside the workspace. The number of steps is the even
        count that brings A' closest to the goal; `steps_fit` says how many steps stay inside the workspace.
        """
        start = np.asarray(start, dtype=float)[:2]
        goal = np.asarray(goal, dtype=float)[:2]
        base = np.asarray(base_xy, dtype=float)[:2]
        if not (math.isfinite(reach) and reach > 0):
            raise ValueError(f"reach must be a positive radius, got {reach!r}")
        for name, pt in (("start", start), ("goal", goal)):
            dist = float(np.linalg.norm(pt - base))
            if dist > reach:
                raise ValueError(f"{name} {pt.tolist()} is outside the workspace: {dist:.3f} m from the robot base, "
                                 f"reach {reach:.3f} m")
        delta = goal - start
        dist = float(np.linalg.norm(delta))
        heading = math.atan2(delta[1], delta[0]) if dist > 0 else math.pi / 2
        probe = self.plan(GaitSpec(ab=ab, hee=hee, rock=rock, steps=2, heading=heading, start=tuple(start)), tol=tol)
        pair = float(np.linalg.norm(probe.waypoints[2, :2] - probe.waypoints[0, :2]))
        pairs = int(round(dist / pair)) if pair > 0 else 0
        n = max(2 * pairs, 2)
        plan = self.plan(GaitSpec(ab=ab, hee=hee, rock=rock, steps=n, heading=heading, start=tuple(start),
                                  turn_per_pair=turn_per_pair), tol=tol)
        d = np.linalg.norm(plan.waypoints[:, :2] - base, axis=1)
        outside = np.nonzero(d > reach)[0]
        steps_fit = int(outside[0] - 1) if outside.size else n
        return GoalPlan(plan=plan, goal=goal, steps_fit=steps_fit,
                        miss=float(np.linalg.norm(plan.waypoints[-1, :2] - goal)))


@dataclass(frozen=True)
class GoalPlan:
    plan: GaitPlan
    goal: np.ndarray
    steps_fit: int  # steps whose relocated apex stays inside the workspace
    miss: float  # distance from the last A' to the goal, m

    @property
    def fits(self) -> bool:
        return self.steps_fit >= len(self.plan.steps)
