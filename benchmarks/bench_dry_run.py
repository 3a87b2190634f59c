"""Benchmark of the dry run (`rockwalk sim`): wall time, real-time factor, and where the time goes.

    python benchmarks/bench_dry_run.py [--steps 40] [--rate 125] [--repeats 1]

Prints, for a hand-start walk at Table I row 1: simulated and wall time, the real-time factor (simulated / wall)
and the process CPU time's (simulated / CPU: less sensitive to a shared machine's load), and a breakdown per
control period of the stack's parts, timed by wrapping them (physics + simulated IMU, the robot backend's
state and servo_j with its safety filter, the estimator, the controller's command and supervision, the
logging). The controller's cost per period is its share (estimator + command + supervision + safety filter +
logging: its step less the robot's sync) against the period, in CPU time (this thread's, time.thread_time: what a
shared machine's load does not inflate) and in wall time (the controller's own measure, summary.json's
controller_cost_ms_mean). The controller's set-up (the step map's fit, the estimator's tables), once a run, is
printed apart, with the real-time factor of the periods alone. Nothing is asserted: the figures are for the docs.
"""
from __future__ import annotations

import argparse
import collections
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _wrap(acc, cpu, cnt, obj, name, label):
    """Time obj.name (wall into acc, this thread's CPU into cpu, calls into cnt) under `label`. Nested wrapped
    calls count in both (the parts below are not nested, except the controller's step around the robot's sync)."""
    f = getattr(obj, name)

    def g(*a, **k):
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            return f(*a, **k)
        finally:
            acc[label] += time.perf_counter() - t0
            cpu[label] += time.thread_time() - c0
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

    acc, cpu, cnt = collections.defaultdict(float), collections.defaultdict(float), collections.Counter()
    # always: the controller's construction (the step map's fit, the estimator's tables: once per run), and its
    # step around the robot's sync (the controller's CPU per period is the difference)
    _wrap(acc, cpu, cnt, ctl.RockWalkController, "__init__", SETUP)
    _wrap(acc, cpu, cnt, ctl.RockWalkController, "step", STEP)
    _wrap(acc, cpu, cnt, pb.PyBulletRobot, "sync", SYNC)
    if args.breakdown:
        for obj, name, label in ((sc.Scene, "step_for", "physics + simulated IMU (Scene.step_for)"),
                                 (pb.PyBulletRobot, "state", "backend state (FK, modes)"),
                                 (pb.PyBulletRobot, "_advance_setpoint", "backend servo model + arm motors"),
                                 (pb.PyBulletRobot, "servo_j", "backend servo_j (safety filter)"),
                                 (ctl.RockWalkController, "_drain_imu", "estimator + predictor"),
                                 (ctl.RockWalkController, "_command", "controller command"),
                                 (ctl.RockWalkController, "_supervise", "controller supervision"),
                                 (ctl.RockWalkController, "_log", "logging (signals row, truth, CSV)")):
            _wrap(acc, cpu, cnt, obj, name, label)
    print(f"dry run: Table I row 1, {args.steps} steps, {args.rate} Hz, load average "
          f"{' '.join(f'{v:.2f}' for v in os.getloadavg())} (1, 5, 15 min; {os.cpu_count()} CPUs)")
    for r in range(args.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            cfg = dry_run.DryRunConfig(gait=GaitConfig(steps=args.steps), rate=args.rate, predict=False)
            acc.clear()
            cpu.clear()
            cnt.clear()
            t0, c0 = time.perf_counter(), time.process_time()
            res = dry_run.run_dry(cfg, Path(tmp) / "run", progress=False, plots=False)
            wall, cpu_s = time.perf_counter() - t0, time.process_time() - c0
        s = res.summary
        print(f"  run {r + 1}: {res.sim_s:.1f} s simulated, wall {wall:.1f} s, CPU {cpu_s:.1f} s: real-time factor "
              f"{res.sim_s / wall:.2f}x (wall), {res.sim_s / cpu_s:.2f}x (CPU); {s['steps']} steps, "
              f"{s['stopped_because']}; load average now {os.getloadavg()[0]:.2f}")
        print(f"    of which the controller's set-up (step-map fit, estimator tables; once a run): wall "
              f"{acc[SETUP]:.2f} s, CPU {cpu[SETUP]:.2f} s; the periods alone: {res.sim_s / acc[STEP]:.2f}x (wall), "
              f"{res.sim_s / cpu[STEP]:.2f}x (CPU)")
        period = 1.0 / args.rate
        n = max(cnt[STEP], 1)
        cost = s.get("controller_cost_ms_mean", float("nan")) / 1e3
        own = (cpu[STEP] - cpu[SYNC]) / n
        print(f"    controller (estimator, command, supervision, safety filter, logging) per period: CPU "
              f"{1e3 * own:.3f} ms = {100 * own / period:.1f} % of the {1e3 * period:.0f} ms period; wall "
              f"{1e3 * cost:.3f} ms = {100 * cost / period:.1f} % (p99 {s.get('controller_cost_ms_p99', float('nan')):.3f} ms; "
              "the wall figure counts the time the process waited for a core)")
        if args.breakdown:
            parts = {k: v for k, v in cpu.items() if k not in (SETUP, STEP, SYNC)}
            total = sum(parts.values())
            print(f"    per period ({n} periods), CPU time of each part and its share of the parts' total:")
            for k, v in sorted(parts.items(), key=lambda kv: -kv[1]):
                print(f"    {k:42s} {1e6 * v / n:8.1f} us/period  {100 * v / total:5.1f} %")
    return 0


SETUP, STEP, SYNC = "controller set-up", "controller step", "robot sync"


if __name__ == "__main__":
    sys.exit(main())
