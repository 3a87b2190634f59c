"""Is a walk reachable? Checked before any motion.

The walk's apex foot A' goes from the start along a line (the heading, or towards the goal) and swings sideways
by up to `swing` on either side (the zigzag: about 3 cm a side at Table I row 1, more while the regulator pumps);
every apex position on that band, at the gait's height, with the tool in its start orientation (the controller
keeps it, apart from the steering turns), must have an IK solution with tool0 within `reach` of the shoulder.
The controller checks each relocation again before it makes it (twin.control.controller).
"""
from __future__ import annotations

import math

import numpy as np

from twin.control.config import Workcell
from twin.model import ur10, ur10_fast


def _tool_for_apex(tool_start: np.ndarray, tcp: np.ndarray, apex_base: np.ndarray) -> np.ndarray:
    t = tool_start.copy()
    t[:3, 3] = apex_base - t[:3, :3] @ tcp
    return t


def expected_path(start_xy, heading: float, length: float, turn_per_pair: float = 0.0, pair_length: float = 0.03,
                  spacing: float = 0.02) -> np.ndarray:
    """The mean path of A' (no zigzag): straight along `heading`, or turning by `turn_per_pair` every
    `pair_length` of travel; points every `spacing` m, (n, 2)."""
    n = max(1, int(math.ceil(length / spacing)))
    pts = [np.asarray(start_xy, dtype=float)[:2]]
    h = heading
    for k in range(n):
        h += turn_per_pair * spacing / pair_length if pair_length > 0 else 0.0
        pts.append(pts[-1] + spacing * np.array([math.cos(h), math.sin(h)]))
    return np.array(pts)


def first_unreachable(workcell: Workcell, tool_start: np.ndarray, q_start, apex_start_world, path_xy, *,
                      swing: float = 0.08) -> tuple[float, np.ndarray, str] | None:
    """(distance along the path, the apex (world), why) of the first unreachable point, or None.

    `tool_start`: tool0 in the base frame at the start; `q_start`: the arm's joints there; `path_xy`: A' along
    the walk (world, (n, 2); a point or a goal is a path of one segment from the start)."""
    params = ur10.UR10 if workcell.arm == "ur10" else ur10.UR10E
    t_bw = np.linalg.inv(workcell.world_from_base())
    tcp = np.asarray(workcell.tcp_offset, dtype=float)
    a0 = np.asarray(apex_start_world, dtype=float)
    path = np.asarray(path_xy, dtype=float).reshape(-1, 2)
    if len(path) == 1:
        end = path[0]
        n = max(1, int(math.ceil(float(np.linalg.norm(end - a0[:2])) / 0.02)))
        path = a0[:2] + np.linspace(0.0, 1.0, n + 1)[:, None] * (end - a0[:2])
    shoulder = np.array([0.0, 0.0, params.d1])
    q = np.asarray(q_start, dtype=float)
    s = 0.0
    for k in range(len(path)):
        if k:
            s += float(np.linalg.norm(path[k] - path[k - 1]))
        d = path[min(k + 1, len(path) - 1)] - path[max(k - 1, 0)]
        u = d / np.linalg.norm(d) if np.linalg.norm(d) > 0 else np.array([1.0, 0.0])
        side = np.array([-u[1], u[0]])
        for off in (0.0, swing, -swing):
            xy = path[k] + off * side
            aw = np.array([xy[0], xy[1], a0[2]])
            ab = t_bw[:3, :3] @ aw + t_bw[:3, 3]
            tool = _tool_for_apex(tool_start, tcp, ab)
            dist = float(np.linalg.norm(tool[:3, 3] - shoulder))
            if dist > workcell.reach:
                return s, aw, f"tool0 {dist:.2f} m from the shoulder (reach {workcell.reach} m)"
            try:
                qn = ur10_fast.ik_nearest(tool, q, params)
            except ValueError:
                return s, aw, "no IK solution"
            if off == 0.0:
                q = qn
    return None


__all__ = ["expected_path", "first_unreachable"]
