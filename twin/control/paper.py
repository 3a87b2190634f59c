"""The paper's gait (`--gait paper`): what the authors' robot did, for checking the twin against their walks.

The authors planned the apex waypoints offline with their coarse pipeline (twin.model.coarse_pipeline: a
sampled velocity field, 5 mm Euler steps, the field switched 5 mm from the inner circle; docs/sources.md s4),
and the robot moved the apex to the next waypoint whenever a gyro threshold said the object had come to rest
(ThresholdTrigger), with no regulation. Here: the waypoints are the coarse pipeline's chord relocations,
mirrored step by step, along the heading; each move is a straight line to the next waypoint (the tool yawed by
the coarse sweep, as the chord rule's pivot about G_end turns it), 0.6 s long (docs/sources.md s4), started
when the threshold trigger fires.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin.model.coarse_pipeline import coarse_step
from twin.model.gait import GaitConfig, MoveConfig
from twin.model.kinematics import ConeKinematics

#: the authors' relocation moves (docs/sources.md s4)
PAPER_MOVE = MoveConfig(path="chord", duration=0.6, timing=0.0)


@dataclass(frozen=True)
class PaperPlan:
    waypoints: np.ndarray  # (steps + 1, 3) world apex: before step 1, then after each relocation
    sweep: float  # rad, the coarse step's sweep (the tool's yaw per relocation)


def paper_gait(gait: GaitConfig) -> GaitConfig:
    """The gait settings of the paper's robot for the given geometry."""
    return gait.with_(kind="paper", trigger="threshold", move=PAPER_MOVE, start="hand")


def paper_waypoints(gait: GaitConfig, kin: ConeKinematics, start_xy) -> PaperPlan:
    """The apex waypoints of the coarse pipeline, started at A' = start_xy, walking along gait.heading.

    The coarse step trace is expressed relative to A' with the release on the -x axis (the lean direction +x):
    each relocation moves A' by the trace's chord, mirrored every other step (the senses alternate)."""
    one = coarse_step(kin, gait.hee, gait.rock)
    chord = one.contact[-1] - one.contact[0]
    c, s = math.cos(gait.heading), math.sin(gait.heading)
    rot = np.array([[c, -s], [s, c]])
    p = np.array(start_xy, dtype=float)
    pts = [p.copy()]
    for i in range(gait.steps):
        ch = chord if i % 2 == 0 else np.array([chord[0], -chord[1]])
        p = p + rot @ ch
        pts.append(p.copy())
    way = np.column_stack([np.array(pts), np.full(len(pts), gait.hee)])
    return PaperPlan(waypoints=way, sweep=float(one.sweep))


__all__ = ["PAPER_MOVE", "PaperPlan", "paper_gait", "paper_waypoints"]
