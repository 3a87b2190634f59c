"""The walks the README reports: Table I settings in the twin, the paper's gait, a long turning walk, swing-up.

    python benchmarks/bench_gait.py [--only NAME[,NAME]] [--steps 40] [--json FILE]

Each row is a dry run (bridge.dry_run: the twin, the simulated BNO055, the estimator, the controller) with the
default dissipation and real apex moves, beside the 3D model's prediction of the same controller and the ideal
(teleported) chord-rule plan. The paper measured Table I row 1: 0.40 +- 0.02 m in 62 +- 1 s, 0.63 cm/s
(docs/sources.md s1). Nothing is asserted: the figures are for the README and docs/gait.md.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bridge.walks import WALKS as ROWS  # noqa: E402
from bridge.walks import run_walk  # noqa: E402


def run_row(name: str, steps: int) -> dict:
    return run_walk(name, steps)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default=None, help="comma-separated rows: " + ", ".join(ROWS))
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--json", default=None, help="also write the rows to this JSON file")
    args = ap.parse_args()
    names = args.only.split(",") if args.only else list(ROWS)
    rows = []
    print(f"{'row':12s} {'steps':>5s} {'stop':>9s} {'walked m':>8s} {'time s':>7s} {'cm/s':>6s} {'amp deg':>12s} "
          f"{'predicted m':>11s} {'diff':>6s} {'ideal m':>7s} {'head deg':>8s} {'RTF':>5s}")
    for name in names:
        s = run_row(name, args.steps)
        rows.append(s)
        pred = s.get("predicted_displacement_m")
        diff = (s["displacement_m"] / pred - 1) * 100 if pred and math.isfinite(pred) and pred > 0 else math.nan
        print(f"{name:12s} {s['steps']:5d} {s['stopped_because']:>9s} {s['displacement_m']:8.3f} {s['duration_s']:7.1f} "
              f"{s['speed_cm_s']:6.2f} {s['amplitude_deg_mean']:6.2f}+-{s['amplitude_deg_sd']:4.2f} "
              f"{pred if pred is not None else math.nan:11.3f} {diff:+5.1f}% {s['ideal_displacement_m']:7.3f} "
              f"{s.get('heading_error_deg', math.nan):+8.1f} {s['real_time_factor']:5.1f}", flush=True)
    print("paper, Table I row 1: 0.40 +- 0.02 m in 62 +- 1 s (0.63 cm/s), dpred 0.43 m")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
