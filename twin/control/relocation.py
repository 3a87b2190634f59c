"""A relocation (the apex move of the gait rule, twin.model.gait) as the arm makes it: the apex's path in the
world (an arc about the vertical through the contact, or the chord to the same end), minimum-jerk in time, the
ring's centre leading the rod by the cage's clearance along the holding force (twin.model.statics), and the
JointPathPlanner that turns it into a joint path within the speed caps. Split out of twin.control.controller.
Imports model/ only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from twin.model import ur10, ur10_fast
from twin.model.dynamics import minimum_jerk
from twin.model.gait import rotate_about
from twin.model.kinematics import wrap_angle
from twin.model.statics import ring_offset


def rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass
class Relocation:
    """One apex move, in the world frame: the apex A (the rod point the ring touches) turned about the vertical
    through `pivot` by `angle` (path "arc"), or along the straight chord to the same end ("chord"), with a
    minimum-jerk profile over [t_start, t_start + duration]. The ring leads the rod by the cage's clearance in
    the direction of the holding force (twin.model.statics: the static force turned with the object, plus
    push_mass times the apex's acceleration), or keeps its start offset turned with the object (no push
    offset); the tool's orientation turns by `tool_yaw` only."""

    index: int  # the step it ends (count of steps done)
    t_zero: float  # host time of the zero it is aimed at
    t_start: float
    duration: float
    angle: float  # rad about +z
    delta: float  # rad, the regulated magnitude (without the turn)
    turn: float  # rad, the steering turn in it
    amplitude: float  # |phi| at the zero, rad
    path: str
    pivot: np.ndarray  # (2,) world
    apex0: np.ndarray  # (3,) world, the apex at the start
    rod0: np.ndarray  # (3,) world, the rod's direction at the start
    force0: np.ndarray  # (3,) world, the holding force at the start (N)
    hole0: np.ndarray  # (3,) world, the ring's centre at the start
    push_mass: float  # kg (0: no push offset)
    clearance: float  # m
    tool_rot0: np.ndarray  # (3, 3) base frame
    tool_yaw: float  # rad
    q_path: Any = None  # joint path over the move's time fraction (a cubic spline through IK samples)
    pedestal_clearance: float = math.inf  # m, the object's nearest planned approach to the pedestal after it
    tool_roll: float = 0.0  # rad, the cage's turn about the rod's axis over the move (MoveConfig.bar_radial)

    @property
    def t_end(self) -> float:
        return self.t_start + self.duration

    def apex_at(self, u: float) -> np.ndarray:
        """The apex at time fraction u in [0, 1]."""
        s = minimum_jerk(u)[0]
        if self.path == "arc":
            return rotate_about(self.apex0, self.pivot, self.angle * s)
        end = rotate_about(self.apex0, self.pivot, self.angle)
        return self.apex0 + s * (end - self.apex0)

    def apex_end(self) -> np.ndarray:
        return self.apex_at(1.0)

    def hole_at(self, u: float) -> np.ndarray:
        """The ring's centre (the tool point) at time fraction u, world."""
        s = minimum_jerk(u)[0]
        turn = rz(self.angle * s)
        a = self.apex_at(u)
        if self.push_mass <= 0.0:
            return a + turn @ (self.hole0 - self.apex0)
        h = 1e-3
        lo, hi = max(u - h, 0.0), min(u + h, 1.0)
        acc = np.zeros(3)
        if hi - lo > 1.5 * h:  # central second difference in time (zero at the move's ends: minimum jerk)
            acc = (self.apex_at(hi) - 2.0 * a + self.apex_at(lo)) / ((0.5 * (hi - lo)) * self.duration) ** 2
        return a + ring_offset(turn @ self.force0 + self.push_mass * acc, turn @ self.rod0, self.clearance)

    def q_at(self, t: float) -> np.ndarray:
        """Joint target at time t (the IK was solved along the move when it was planned; a cubic through 33
        samples of this smooth path is within microns of the IK everywhere)."""
        u = min(max((t - self.t_start) / self.duration, 0.0), 1.0)
        return self.q_path(u)


def bar_roll(move: Relocation, world_from_base: np.ndarray, limit: float = math.radians(10.0)) -> float:
    """The turn about the rod that brings the cage's bar (tool0's z) at the move's end to point away from the base
    in the horizontal (MoveConfig.bar_radial), within +-limit a move; for a rod near the vertical a turn about it
    turns the bar's horizontal direction by about as much, and the next move corrects the rest. Away from the base
    as seen at the move's midpoint, on the walk's mean line: its ends alternate across the zigzag (0.24 m wide at
    20 deg), and aiming at them turned the cage back and forth by 4-10 deg a step."""
    bar_b = (rz(move.tool_yaw) @ move.tool_rot0)[:, 2]
    bar = world_from_base[:3, :3] @ bar_b
    hole = 0.5 * (move.hole_at(0.0) + move.hole_at(1.0))
    radial = math.atan2(hole[1] - world_from_base[1, 3], hole[0] - world_from_base[0, 3])
    d = wrap_angle(radial - math.atan2(bar[1], bar[0]))
    return max(-limit, min(limit, d))


class Unreachable(Exception):
    """The relocation cannot be made: out of the arm's reach, no IK, or an IK branch flip along the path."""


#: the joint-path cubic's speeds are checked at this many points per sample interval (8: 4 ms apart for a 1 s move
#: of 32 samples; where the ring's lead turns fast the cubic's peak speed is narrow: 8 see it to about 3 %, 4 to
#: about 6 %, inside the 15 % the speed margin keeps)
DENSE = 8


class JointPathPlanner:
    """Plans a Relocation for the arm: the tool pose along it (tool0 in the base frame: the ring's centre is the
    tool point `tcp`, the orientation turned by the move's tool yaw), the IK along the whole path (nearest
    solution, seeded from the held joints), its joint-path spline, and its duration -- the shortest one from the
    asked duration up (never shorter) at which no joint exceeds `speed_margin` of its speed cap, nor tool0 the
    TCP cap (peak speeds of the sampled path and of the cubic sent between the samples; with the push offset the
    ring's lead grows with the acceleration, so the speeds are not simply proportional to 1/duration: bisection on
    the duration)."""

    def __init__(self, params: ur10.UrParams, base_from_world: np.ndarray, tcp, *, reach: float,
                 joint_speed_caps, tcp_speed_cap: float, speed_margin: float = 0.85, samples: int = 32):
        self.params = params
        self.t_bw = np.asarray(base_from_world, dtype=float)
        self.tcp = np.asarray(tcp, dtype=float)
        self.reach = float(reach)
        self.joint_speed_caps = tuple(float(v) for v in joint_speed_caps)
        self.tcp_speed_cap = float(tcp_speed_cap)
        self.speed_margin = float(speed_margin)
        self.samples = int(samples)
        self._shoulder = np.array([0.0, 0.0, params.d1])

    def base(self, p_world) -> np.ndarray:
        return self.t_bw[:3, :3] @ np.asarray(p_world, dtype=float) + self.t_bw[:3, 3]

    def tool(self, move: Relocation, u: float) -> np.ndarray:
        """tool0 in the base frame at time fraction u of a move."""
        s = minimum_jerk(u)[0]
        rot = rz(move.tool_yaw * s) @ move.tool_rot0
        if move.tool_roll:  # about the rod's axis (turned with the object by the move's angle), in the base frame
            axis = self.t_bw[:3, :3] @ (rz(move.angle * s) @ move.rod0)
            rot = ur10.rotvec_to_matrix(axis * (move.tool_roll * s / np.linalg.norm(axis))) @ rot
        out = np.eye(4)
        out[:3, :3] = rot
        out[:3, 3] = self.base(move.hole_at(u)) - rot @ self.tcp
        return out

    def plan(self, move: Relocation, q_seed: np.ndarray) -> bool:
        """Sets move.q_path, and move.duration when the asked one is too short; True if it was stretched.
        Raises Unreachable."""
        from scipy.interpolate import CubicSpline

        n = self.samples
        asked = move.duration
        qs, ratio = self.sample(move, q_seed)
        stretched = ratio > 1.0
        if stretched:
            lo, hi = asked, asked * ratio * 1.05
            move.duration = hi
            best = self.sample(move, q_seed)
            while best[1] > 1.0 and hi < 20.0:
                lo, hi = hi, hi * max(best[1], 1.05)
                move.duration = hi
                best = self.sample(move, q_seed)
            for _ in range(6):  # bisection: the shortest duration that keeps within the caps, to 1-2 %
                if hi - lo < 0.02 * hi:
                    break
                move.duration = 0.5 * (lo + hi)
                r = self.sample(move, q_seed)
                if r[1] <= 1.0:
                    hi, best = move.duration, r
                else:
                    lo = move.duration
            move.duration = hi
            qs = best[0]
        move.q_path = CubicSpline(np.linspace(0.0, 1.0, n + 1), qs, axis=0)
        return stretched

    def sample(self, move: Relocation, q_seed: np.ndarray) -> tuple[np.ndarray, float]:
        """(joint samples along the move, peak speed / cap ratio) at its current duration. Raises Unreachable."""
        n = self.samples
        q = q_seed
        qs, ps = [], []
        for u in np.linspace(0.0, 1.0, n + 1):
            tool = self.tool(move, float(u))
            if np.linalg.norm(tool[:3, 3] - self._shoulder) > self.reach:
                raise Unreachable(f"the next relocation leaves the reach ({self.reach} m) of the arm at "
                                  f"{np.round(move.hole_at(float(u)), 3).tolist()} m")
            try:
                q = ur10_fast.ik_nearest(tool, q, self.params)
            except ValueError as exc:
                raise Unreachable(f"the next relocation is unreachable: {exc}") from None
            qs.append(q)
            ps.append(tool[:3, 3].copy())
        qs, ps = np.array(qs), np.array(ps)
        if np.max(np.abs(np.diff(qs, axis=0))) > math.pi / 4:
            raise Unreachable("the next relocation needs an IK branch flip")
        dq = np.max(np.abs(np.diff(qs, axis=0)), axis=0) * n / move.duration
        dp = float(np.max(np.linalg.norm(np.diff(ps, axis=0), axis=1))) * n / move.duration
        # and the speeds of what is sent: the cubic through the samples, between them (where the ring's lead turns
        # fast -- a large push offset against a small holding force -- the cubic's speed overshot the samples'
        # chords by 27 %, 1.04 m/s at tool0 against 0.81, and the safety filter stopped the walk)
        from scipy.interpolate import CubicSpline

        spline = CubicSpline(np.linspace(0.0, 1.0, n + 1), qs, axis=0)
        ud = np.linspace(0.0, 1.0, DENSE * n + 1)
        dq = np.maximum(dq, np.max(np.abs(spline(ud, 1)), axis=0) / move.duration)
        pd = np.array([ur10_fast.fk_rows(q_, self.params)[1] for q_ in spline(ud).tolist()])
        dp = max(dp, float(np.max(np.linalg.norm(np.diff(pd, axis=0), axis=1))) * DENSE * n / move.duration)
        caps = np.asarray(self.joint_speed_caps, dtype=float) * self.speed_margin
        return qs, max(float(np.max(dq / caps)), dp / (self.tcp_speed_cap * self.speed_margin))


__all__ = ["JointPathPlanner", "Relocation", "Unreachable", "rz"]
