"""The walks the README and docs/gait.md report, by name: the Table I settings of the paper (docs/sources.md s1)
with the default regulated gait, the paper's own gait at row 1, a long turning walk and a swing-up, each a dry run
(bridge.dry_run: the twin, the simulated BNO055, the estimator, the controller) with the default dissipation and
real apex moves. benchmarks/bench_gait.py prints them; scripts/make_figures.py records them for the docs.
"""
from __future__ import annotations

import math
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True)
class Walk:
    preset: str  # a shipped gait (twin/presets/gaits)
    changes: dict = field(default_factory=dict)  # GaitConfig fields changed from the preset (SI, radians)
    start_xy: tuple[float, float] | None = None  # world A' at the start (None: centred on the walk)
    what: str = ""


WALKS: dict[str, Walk] = {
    "row1": Walk("default", {}, what="Table I row 1: AB 1.35 m, hee 1.26 m, 14 deg"),
    "row1-brisk": Walk("brisk", {}, what="row 1, the brisk preset (later moves, twice the caps)"),
    "row1-paper": Walk("paper", {}, what="row 1, the paper's gait (coarse waypoints, gyro threshold)"),
    "ab1.25-11": Walk("default", {"ab": 1.25, "hee": 1.15, "rock": math.radians(11.0)},
                      what="AB 1.25 m, hee 1.15 m, 11 deg"),
    "ab1.25-16": Walk("default", {"ab": 1.25, "hee": 1.15, "rock": math.radians(16.0)},
                      what="AB 1.25 m, hee 1.15 m, 16 deg"),
    "ab1.30-12": Walk("default", {"ab": 1.30, "hee": 1.20, "rock": math.radians(12.0)},
                      what="AB 1.30 m, hee 1.20 m, 12 deg"),
    # 100 steps straight along the front of the robot (about 1.4 m at 14 mm a step), where the reach band is
    # widest: a turning walk cannot stay in reach for 100 steps (each turn also jogs A' sideways by about |GA'|
    # times the turn, so its circle is about 1 m across whatever the turn rate: docs/gait.md). At y = -0.15 m:
    # the disk trails the apex by up to about 1.2 m and reaches 0.35 m to its side, and from y = -0.45 m (the
    # walk's start before) its rim ran into the pedestal's corner at x = -0.15 m once the apex passed x = 0.5 m
    # (Workcell.pedestal_half_size: the controller now stops before that)
    "straight100": Walk("default", {"steps": 100}, start_xy=(-0.72, -0.15),
                        what="row 1, 100 steps straight across the robot's front (y = -0.15 m)"),
    # the same with brisk's caps (0.5 of the joint maxima, 0.7 m/s; the default move): in front of the robot's
    # base the default caps stretch the moves, which then pump less (docs/gait.md: the default walk collapses)
    "straight100-caps": Walk("default", {"steps": 100, "speed_fraction": 0.5, "tcp_speed_max": 0.7},
                             start_xy=(-0.72, -0.15),
                             what="row 1, 100 steps straight across the robot's front, brisk's caps"),
    "swing-up": Walk("default", {"start": "swing-up"}, what="row 1 from rest, swung up by the arm"),
}


def run_walk(name: str, steps: int = 40, out: str | Path | None = None, *, plots: bool = False) -> dict:
    """Dry-run the named walk (`steps` unless the walk sets its own); its summary, with `name` and the wall time
    `wall_total_s`. `out`: keep the run folder there (default: a temporary one)."""
    from bridge.dry_run import DryRunConfig, run_dry
    from twin.model.gait import load_gait

    walk = WALKS[name]
    changes = dict(walk.changes)
    changes.setdefault("steps", steps)
    gait = load_gait(walk.preset).with_(**changes)
    cfg = DryRunConfig(gait=gait, start_xy=walk.start_xy)
    t0 = time.perf_counter()
    if out is None:
        with tempfile.TemporaryDirectory() as tmp:
            res = run_dry(cfg, Path(tmp) / "run", progress=False, plots=plots)
    else:
        res = run_dry(cfg, out, progress=False, plots=plots)
    s = dict(res.summary)
    s["name"], s["wall_total_s"] = name, time.perf_counter() - t0
    return s


__all__ = ["WALKS", "Walk", "run_walk"]
