"""Benchmark of the shadow twin (twin.experiments.shadow): does it keep up with a live robot in real time?

    python benchmarks/bench_shadow.py [--steps 4] [--rates 125 500]

For each control rate: a dry run (the "live" robot, in the twin) records its rows and events; they are then handed
to the shadow's own process (ShadowFeed, as `rockwalk run` hands over its log) at the pace they were recorded,
row k at t[k] on the wall clock, events before the row of their time. Prints:

  lag        the shadow's lag (a row handed over -> the shadow's state for it, measured in its process on the
             rows that arrive live), p50 / p99 / max, against its limit (LAG_LIMIT, 1 s: beyond it `rockwalk run`
             switches the shadow off)
  update     its update's wall time (mean, p99, max) against the control period, and its process's CPU time
  hand-over  what the controller's side pays per row (ShadowFeed.signal: a queue put), mean / max, microseconds
  follows    the shadow's rocking angle against the run's truth (rms), rows logged / rows of the run

and the machine's load average. Nothing is asserted: the figures are for the README.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def bench(rate: int, steps: int, work: Path) -> dict:
    from bridge.dry_run import DryRunConfig, run_dry
    from twin.experiments.replay import run_gait, run_imu, run_scene
    from twin.experiments.shadow import ShadowFeed
    from twin.model.gait import GaitConfig
    from twin.runs.folder import RunFolder

    out = work / f"live{rate}"
    run_dry(DryRunConfig(gait=GaitConfig(steps=steps), rate=rate, predict=False), out, progress=False, plots=False)
    run = RunFolder(out)
    s = run.signals
    t = np.asarray(s["t"], dtype=float)
    period = 1.0 / rate
    gait = run_gait(run)
    events = sorted(run.events, key=lambda e: e["t"])
    path = work / f"shadow{rate}.csv"
    feed = ShadowFeed(path, gait=gait, start_xy=tuple(run.config["start_xy"]), period=period,
                      scene=run_scene(run, gait), imu=run_imu(run), lag_limit=1e9)
    if not feed.wait_ready(120.0):
        raise RuntimeError("the shadow process did not start")
    load0 = os.getloadavg()[0]
    hand = []
    j = 0
    w0 = time.monotonic()
    cols = [f"q{i}" for i in range(6)]
    for k in range(len(t)):
        delay = w0 + (t[k] - t[0]) - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        while j < len(events) and events[j]["t"] <= t[k] + 1e-12:
            e = events[j]
            feed.event(e["event"], e["t"], **{x: v for x, v in e.items() if x not in ("event", "t")})
            j += 1
        row = {"t": t[k], "phase": s["phase"][k], "est_phi": s["est_phi"][k], **{c: s[c][k] for c in cols}}
        c0 = time.perf_counter()
        feed.signal(row)
        hand.append(time.perf_counter() - c0)
    wall = time.monotonic() - w0
    summ = feed.close()
    import csv

    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    ts = np.array([float(r["t"]) for r in rows])
    phi = np.array([float(r["shadow_phi"]) for r in rows])
    idx = np.searchsorted(t, ts - 1e-9)
    dphi = phi - s["true_phi"][idx]
    hand = np.array(hand)
    return {"rate": rate, "rows": len(t), "shadow_rows": len(rows), "period_ms": 1e3 * period, "wall_s": wall,
            "summary": summ, "hand_us_mean": 1e6 * hand.mean(), "hand_us_max": 1e6 * hand.max(),
            "phi_rms_deg": math.degrees(float(np.sqrt(np.mean(dphi ** 2)))) if len(rows) else math.nan,
            "load": (load0, os.getloadavg()[0])}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--rates", type=int, nargs="+", default=[125, 500])
    a = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores", flush=True)
    with tempfile.TemporaryDirectory() as d:
        for rate in a.rates:
            r = bench(rate, a.steps, Path(d))
            sm = r["summary"]
            lag, cost = sm.get("lag_ms") or {}, sm.get("cost_ms") or {}
            print(f"{r['rate']} Hz ({r['rows']} rows in {r['wall_s']:.1f} s, period {r['period_ms']:.1f} ms, load "
                  f"{r['load'][0]:.1f} -> {r['load'][1]:.1f}): lag p50 {lag.get('p50', math.nan):.1f} ms, p99 "
                  f"{lag.get('p99', math.nan):.1f}, max {lag.get('max', math.nan):.1f} (limit 1000 ms: "
                  f"{'kept up' if lag.get('max', math.inf) <= 1000 else 'would switch off'}); update "
                  f"{cost.get('mean', math.nan):.2f} ms mean, p99 {cost.get('p99', math.nan):.2f}, max "
                  f"{cost.get('max', math.nan):.1f} ({100 * cost.get('mean', math.nan) / r['period_ms']:.0f}% of "
                  f"the period), process CPU {sm.get('cpu_s', math.nan):.1f} s for {r['wall_s']:.1f} s; hand-over "
                  f"{r['hand_us_mean']:.0f} us mean, {r['hand_us_max']:.0f} max; shadow phi vs the run's truth "
                  f"{r['phi_rms_deg']:.3f} deg rms over {r['shadow_rows']} of {r['rows']} rows", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
