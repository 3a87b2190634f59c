"""How the sweep scales: runs per minute on an embedded Dask LocalCluster of 1 and of 2 workers.

    python benchmarks/bench_sweep.py [--runs 6] [--steps 4] [--workers 1 2]

The same small grid (the default gait, `--steps` steps, one point per IMU seed) is swept into a fresh folder
with each worker count, through the real engine (bridge.sweep.engine: a LocalCluster, each run its own process
with its own PyBullet client). Prints the wall time, runs per minute and the ratio to the first worker count,
the mean wall and CPU time of a run (the run process's user + system time: on a shared machine a run's wall
time grows with the neighbours' load, its CPU time much less), with the load average before and after (the
machine is shared). Nothing is asserted.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=6)
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args()
    from bridge.sweep.design import specs, sweep_from_dict
    from bridge.sweep.engine import Engine
    from bridge.sweep.store import ATTEMPTS, ResultStore

    cfg = sweep_from_dict({"sweep": {"gait": "default", "steps": args.steps, "timeout": 900.0},
                           "perturbations": {"seed": list(range(args.runs))}})
    runs = specs(cfg)
    print(f"{len(runs)} runs of {args.steps} steps (default gait), cores {os.cpu_count()}")
    print(f"{'workers':>7s} {'wall s':>7s} {'runs/min':>8s} {'ratio':>6s} {'run wall s':>10s} {'run cpu s':>9s} "
          f"{'load before':>14s} {'load after':>14s}")
    first = None
    for n in args.workers:
        load0 = " ".join(f"{v:.1f}" for v in os.getloadavg())
        with tempfile.TemporaryDirectory() as tmp, Engine(workers=n) as engine:
            with ResultStore(Path(tmp) / "sw", {"kind": "bench"}, runs, []) as store:
                t0 = time.perf_counter()
                engine.run_all(store, runs, timeout=cfg.timeout, retries=0, progress=False)
                wall = time.perf_counter() - t0
                rows = list(store.rows.values())
            attempts = [json.loads(ln) for ln in (Path(tmp) / "sw" / ATTEMPTS).read_text().splitlines()]
        cpu = [a["cpu_s"] for a in attempts if a.get("cpu_s") is not None]
        rate = 60.0 * len(rows) / wall
        first = first or rate
        mean = sum(r["wall_s"] for r in rows) / len(rows)
        mean_cpu = sum(cpu) / len(cpu) if cpu else float("nan")
        load = " ".join(f"{v:.1f}" for v in os.getloadavg())
        print(f"{n:7d} {wall:7.1f} {rate:8.2f} {rate / first:6.2f} {mean:10.1f} {mean_cpu:9.1f} {load0:>14s} "
              f"{load:>14s}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
