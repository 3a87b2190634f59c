"""Planner and 3D-model speed: median time to plan 40 steps (target <= 5 ms) and to integrate 10 s of 3D
rocking (target <= 50 ms). Prints figures; asserts nothing.

    python benchmarks/bench_planner.py [--repeat N]
"""
from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from twin.model.dynamics import FixedApex, RockingModel  # noqa: E402
from twin.model.geometry import load_preset  # noqa: E402
from twin.model.planner import GaitPlanner, GaitSpec  # noqa: E402


def median_time(fn, repeat):
    fn()  # warm-up
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts), min(ts), max(ts)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=30)
    a = ap.parse_args(argv)
    pre = load_preset()
    planner = GaitPlanner(pre.geometry)
    spec = GaitSpec(ab=1.35, hee=1.26, rock=math.radians(14), steps=40)
    model = RockingModel(pre, 1.35, 1.26)
    rows = [
        ("plan 40 steps (exact, tol 1e-12 rad)", lambda: planner.plan(spec), 5e-3),
        ("3D rocking 10 s, apex fixed (reduced form, DOP853 rtol 1e-9)",
         lambda: model.simulate_fixed(math.radians(14), 10.0, rtol=1e-9, atol=1e-10, outputs=False), 50e-3),
        ("3D rocking 10 s, general moving-apex form (DOP853 rtol 1e-9)",
         lambda: model.simulate(FixedApex((0, 0, 1.26)), math.radians(14), 10.0, rtol=1e-9, atol=1e-10,
                                t_eval=[0.0, 10.0]), None),
        ("one step duration (Gauss-Legendre 64)", lambda: model.step_duration(math.radians(14)), None),
    ]
    print(f"{'benchmark':64s} {'median':>10s} {'min':>10s} {'max':>10s} {'target':>9s} {'median/target':>13s}")
    for name, fn, target in rows:
        med, lo, hi = median_time(fn, a.repeat if target else max(5, a.repeat // 5))
        tgt = f"{target * 1e3:.0f} ms" if target else "-"
        ratio = f"{med / target:.2f}" if target else "-"
        print(f"{name:64s} {med * 1e3:8.2f}ms {lo * 1e3:8.2f}ms {hi * 1e3:8.2f}ms {tgt:>9s} {ratio:>13s}")


if __name__ == "__main__":
    main()
