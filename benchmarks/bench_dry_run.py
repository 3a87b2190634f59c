"""Benchmark of the dry run (`rockwalk sim`): wall time, real-time factor, and where the time goes.

    python benchmarks/bench_dry_run.py [--steps 40] [--rate 125] [--repeats 1]

Prints, for a hand-start walk at Table I row 1: simulated and wall time, the real-time factor (simulated / wall)
and the process CPU time's (simulated / CPU: less sensitive to a shared machine's load), and a breakdown per
control period of the stack's parts, timed by wrapping them (physics + simulated IMU, the robot backend's
state and servo_j with its safety filter, the estimator, the controller's command and supervision, the
logging). The controller's cost per period is its share (estimator + command + supervision + logging) against
the period. Nothing is asserted: the figures are for the README.
"""
from __future__ import annotations

import argparse
import collections
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _wrap(acc, cnt, obj, name, label):
    f = getattr(obj, name)

    def g(*a, **k):
        t0 = time.perf_counter()
        try:
            return f(*a, **k)
        finally:
            acc[label] += time.perf_counter() - t0
            cnt[label] += 1

    setattr(obj, name, g)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--rate", type=int, choices=(125, 500), default=125)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--breakdown", action="store_true", help="also time the parts (adds a little overhead)")
    args = ap.parse_args()

    import tempfile

    from bridge import dry_run
    from bridge import pybullet_backend as pb
    from twin.control import controller as ctl
    from twin.model.gait import GaitConfig
    from twin.sim import scene as sc

    acc, cnt = collections.defaultdict(float), collections.Counter()
    if args.breakdown:
        for obj, name, label in ((sc.Scene, "step_for", "physics + simulated IMU (Scene.step_for)"),
                                 (pb.PyBulletRobot, "state", "backend state (FK, modes)"),
                                 (pb.PyBulletRobot, "servo_j", "backend servo_j (safety filter)"),
                                 (ctl.RockWalkController, "_drain_imu", "estimator + predictor"),
                                 (ctl.RockWalkController, "_command", "controller command"),
                                 (ctl.RockWalkController, "_supervise", "controller supervision"),
                                 (ctl.RockWalkController, "_log", "logging (signals row, truth, CSV)")):
            _wrap(acc, cnt, obj, name, label)
    print(f"dry run: Table I row 1, {args.steps} steps, {args.rate} Hz, load average {os.getloadavg()[0]:.2f}")
    for r in range(args.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            cfg = dry_run.DryRunConfig(gait=GaitConfig(steps=args.steps), rate=args.rate, predict=False)
            acc.clear()
            cnt.clear()
            t0, c0 = time.perf_counter(), time.process_time()
            res = dry_run.run_dry(cfg, Path(tmp) / "run", progress=False, plots=False)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        s = res.summary
        print(f"  run {r + 1}: {res.sim_s:.1f} s simulated, wall {wall:.1f} s, CPU {cpu:.1f} s: real-time factor "
              f"{res.sim_s / wall:.2f}x (wall), {res.sim_s / cpu:.2f}x (CPU); {s['steps']} steps, "
              f"{s['stopped_because']}")
        period = 1.0 / args.rate
        cost = s.get("controller_cost_ms_mean", float("nan")) / 1e3
        print(f"    controller (estimator, command, supervision, logging) per period: {1e3 * cost:.3f} ms = "
              f"{100 * cost / period:.1f} % of the {1e3 * period:.0f} ms period (p99 "
              f"{s.get('controller_cost_ms_p99', float('nan')):.3f} ms)")
        if args.breakdown:
            n = max(cnt["backend state (FK, modes)"], 1)
            total = sum(acc.values())
            for k, v in sorted(acc.items(), key=lambda kv: -kv[1]):
                print(f"    {k:42s} {1e6 * v / n:8.1f} us/period  {100 * v / total:5.1f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
