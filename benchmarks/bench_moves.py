"""How the relocation's duration and timing set the gait (the 3D model with a moving apex, Table I row 1).

    python benchmarks/bench_moves.py [--rock-deg 14] [--steps 30] [--durations S ...] [--timings S ...]

For each move (minimum-jerk arc about the contact; duration; start after the predicted zero), the model's
steady gait that holds the commanded amplitude: the relocation Delta* it needs, the arrival a*, the walking speed
of a regulated 30-step walk (twin.model.prediction), and the apex's peak speed during the move (1.875 x its arc
length / duration for minimum jerk, the tool point's speed up to the cage offset) against the safety filter's
default TCP cap (0.5 m/s; 85 % of it is what the controller plans for). The lever this shows: a later, slower
move pumps less per degree, so the regulator holds the amplitude with larger relocations, i.e. longer steps
(docs/gait.md). Nothing is asserted.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rock-deg", type=float, default=14.0)
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--damping", type=float, default=0.0703)
    ap.add_argument("--durations", type=float, nargs="+", default=[0.4, 0.6, 0.8, 1.0], help="move durations, s")
    ap.add_argument("--timings", type=float, nargs="+", default=[0.0, 0.15, 0.3], help="starts after the zero, s")
    args = ap.parse_args()
    from twin.model.gait import GaitConfig, MoveConfig
    from twin.model.prediction import fit_step_map, model_for, predict

    print(f"Table I row 1 geometry (AB 1.35 m, hee 1.26 m), amplitude {args.rock_deg} deg, damper {args.damping}")
    print(f"{'duration s':>10s} {'timing s':>8s} {'Delta* deg':>10s} {'a* deg':>7s} {'cm/s':>6s} {'mm/step':>8s} "
          f"{'s/step':>7s} {'apex peak m/s':>13s} {'<= 0.425?':>9s} {'fit s':>6s}")
    for duration in args.durations:
        for timing in args.timings:
            gait = GaitConfig(rock=math.radians(args.rock_deg), steps=args.steps,
                              move=MoveConfig(duration=duration, timing=timing))
            model = model_for(gait, damping=args.damping)
            t0 = time.perf_counter()
            try:
                sm = fit_step_map(model, gait)
            except ValueError as exc:
                print(f"{duration:10.2f} {timing:8.2f}  no steady gait: {exc}")
                continue
            fit = time.perf_counter() - t0
            p = predict(gait, damping=args.damping, step_map=sm)
            rho = model.kin.rho(sm.arrival, gait.hee)
            peak = 1.875 * rho * sm.delta / duration
            steps = len(p.steps)
            print(f"{duration:10.2f} {timing:8.2f} {math.degrees(sm.delta):10.2f} {math.degrees(sm.arrival):7.2f} "
                  f"{100 * p.speed:6.3f} {1e3 * p.displacement / max(steps - 1, 1):8.2f} "
                  f"{p.duration / steps:7.3f} {peak:13.3f} {'yes' if peak <= 0.425 else 'no':>9s} {fit:6.1f}",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
