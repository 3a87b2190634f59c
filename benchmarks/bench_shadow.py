"""Benchmark of the shadow twin (twin.experiments.shadow): does it keep up with a live robot in real time?

    python benchmarks/bench_shadow.py [--steps 8] [--rates 125 500]

For each control rate: a dry run (the "live" robot, in the twin) records its measured joints; the shadow twin is
then fed them row by row, as a live run would at each RTDE packet, and each update is timed. Prints the update's
wall and CPU cost (mean, p99, max) against the control period, and the lag a real-time schedule would build up:
the backlog lag[k] = max(0, lag[k-1] + cost[k] - period) (0 when every update fits in its period; a queue that
grows when it does not). Also the shadow's rocking angle against the run's truth (rms), to show it follows.
Nothing is asserted: the figures are for the README.
"""
from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def bench(rate: int, steps: int, work: Path) -> dict:
    from bridge.dry_run import DryRunConfig, run_dry
    from twin.experiments.replay import run_gait, run_imu, run_scene
    from twin.experiments.shadow import ShadowTwin
    from twin.model.gait import GaitConfig
    from twin.runs.folder import RunFolder

    out = work / f"live{rate}"
    run_dry(DryRunConfig(gait=GaitConfig(steps=steps), rate=rate, predict=False), out, progress=False, plots=False)
    run = RunFolder(out)
    s = run.signals
    t = s["t"]
    period = 1.0 / rate
    qs = np.column_stack([s[f"q{i}"] for i in range(6)])
    gait = run_gait(run)
    release = float(run.config["release_after_s"])
    seen = float(run.events_of("release")[0]["t"])
    moving_from = min(float(e["t_start"]) for e in run.events_of("relocation")) - 0.041
    costs, cpu, phi = [], [], []
    with ShadowTwin(gait, q0=qs[0], start_apex_xy=tuple(run.config["start_xy"]), period=period,
                    t0=float(t[0]) - period, scene=run_scene(run, gait), imu=run_imu(run)) as sh:
        released = False
        for k in range(len(t)):
            c0 = time.process_time()
            w0 = time.perf_counter()
            if not released and t[k] >= release:
                sh.follower.advance(release - sh.t0, lambda _x, q=sh._q: q)
                sh.release()
                released = True
            row = sh.update(float(t[k]), qs[k])
            if t[k] >= seen:
                sh.released()
            sh.apex_moving(bool(t[k] >= moving_from))
            costs.append(time.perf_counter() - w0)
            cpu.append(time.process_time() - c0)
            phi.append(row["shadow_phi"])
    costs, cpu = np.array(costs), np.array(cpu)
    lag = np.zeros(len(costs))
    for k in range(1, len(costs)):
        lag[k] = max(0.0, lag[k - 1] + costs[k] - period)
    dphi = np.array(phi) - s["true_phi"]
    return {"rate": rate, "rows": len(t), "period_ms": 1e3 * period, "cost_ms_mean": 1e3 * costs.mean(),
            "cost_ms_p99": 1e3 * np.percentile(costs, 99), "cost_ms_max": 1e3 * costs.max(),
            "cpu_ms_mean": 1e3 * cpu.mean(), "load": costs.mean() / period, "lag_ms_max": 1e3 * lag.max(),
            "lag_ms_final": 1e3 * lag[-1], "phi_rms_deg": math.degrees(float(np.sqrt(np.mean(dphi ** 2))))}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=8)
    ap.add_argument("--rates", type=int, nargs="+", default=[125, 500])
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        for rate in a.rates:
            r = bench(rate, a.steps, Path(d))
            print(f"{r['rate']} Hz: {r['rows']} updates, period {r['period_ms']:.1f} ms; update wall "
                  f"{r['cost_ms_mean']:.2f} ms mean, {r['cost_ms_p99']:.2f} p99, {r['cost_ms_max']:.1f} max "
                  f"(CPU {r['cpu_ms_mean']:.2f} ms mean): {100 * r['load']:.0f}% of the period; backlog lag max "
                  f"{r['lag_ms_max']:.1f} ms, at the end {r['lag_ms_final']:.1f} ms; shadow phi vs the run's truth "
                  f"{r['phi_rms_deg']:.3f} deg rms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
