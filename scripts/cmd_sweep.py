"""`rockwalk sweep GRID.toml`: dry runs over a grid or a random design of gait and scene parameters, each under
perturbation cases, on a Dask cluster (an embedded local one by default, `--address` to join one).

Writes OUT/results.csv (a row per run), OUT/attempts.jsonl, OUT/sweep.json and the plots speed_map.png and
fall_map.png. Stopped (Ctrl-C, SIGTERM, or killed) and run again with the same file and folder, it does only the
runs it has no row for. The sweep file's format: bridge/sweep/design.py and docs/sweep.md.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from scripts import validate as v

NAME = "sweep"
HELP = "dry runs over a grid or random design of gait/scene parameters under perturbations, on a Dask cluster"


def address(text: str) -> str:
    import argparse

    t = text.strip()
    body = t.split("://", 1)[1] if "://" in t else t
    host, _, port = body.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"{text!r}: give the scheduler as HOST:PORT or tcp://HOST:PORT")
    return t if "://" in t else f"tcp://{t}"


def add_engine_arguments(p) -> None:
    p.add_argument("--address", type=address, default=None, metavar="ADDR",
                   help="join an existing Dask scheduler (tcp://HOST:PORT) instead of making a local cluster")
    p.add_argument("--workers", type=v.count(1, 256), default=None,
                   help="workers of the embedded local cluster (default: one per core)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def add_arguments(p) -> None:
    p.add_argument("grid", type=v.in_file("sweep"), metavar="GRID.toml",
                   help="the sweep file: [sweep], [parameters], [perturbations] (docs/sweep.md)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output folder (default runs/sweep-<file name>); an existing one of the same sweep resumes")
    add_engine_arguments(p)
    p.add_argument("--plot-x", default=None, metavar="PARAM", help="parameter on the maps' x axis (default: the first)")
    p.add_argument("--plot-y", default=None, metavar="PARAM", help="parameter on the maps' y axis (default: the second)")
    p.add_argument("--no-plots", action="store_true", help="skip speed_map.png and fall_map.png")
    p.add_argument("--json", action="store_true", help="print the counts and the best run as JSON")


def _run_pending(args, store, run_specs, todo, cfg, out) -> None:
    if not todo:
        return
    from bridge.sweep.engine import Engine

    with Engine(args.address, args.workers) as engine:
        if not args.quiet and not args.json:
            print(f"sweep: {len(run_specs)} runs ({len(run_specs) - len(todo)} already in {out}), "
                  f"{engine.workers} workers", file=sys.stderr)
        engine.run_all(store, todo, timeout=cfg.timeout, retries=cfg.retries, keep_runs=cfg.keep_runs,
                       progress=not (args.quiet or args.json))


def run(args) -> int:
    from bridge.interrupts import sigterm_as_interrupt
    from bridge.sweep.design import load_sweep, specs
    from bridge.sweep.store import ResultStore, good

    cfg = load_sweep(args.grid)
    out = Path(args.out) if args.out else Path("runs") / f"sweep-{Path(args.grid).stem}"
    if args.out is None:
        out.parent.mkdir(exist_ok=True)
    for flag, name in (("--plot-x", args.plot_x), ("--plot-y", args.plot_y)):
        v.require(name is None or name in cfg.parameters, flag,
                  f"{name!r} is not a parameter of the sweep ({', '.join(cfg.parameters) or 'none'})")
    run_specs = specs(cfg)
    manifest = {"kind": "sweep", "file": str(args.grid), "tables": cfg.raw}
    store = ResultStore(out, manifest, run_specs, list(cfg.parameters))
    todo = store.pending()
    interrupted = False
    try:
        with sigterm_as_interrupt():
            _run_pending(args, store, run_specs, todo, cfg, out)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        store.close()
    rows = list(store.rows.values())
    plots = []
    if not args.no_plots and rows:
        from bridge.sweep.plots import plot_sweep

        plots = [str(p) for p in plot_sweep(out, args.plot_x, args.plot_y)]
    goods = [r for r in rows if good(r)]
    best = max(goods, key=lambda r: r["speed_cm_s"], default=None)
    counts = {"out": str(out), "runs": len(run_specs), "recorded": len(rows),
              "ok": sum(r["status"] == "ok" for r in rows), "invalid": sum(r["status"] == "invalid" for r in rows),
              "failed": sum(r["status"] in ("failed", "hung") for r in rows), "good": len(goods),
              "fell": sum(r.get("fell") is True for r in rows), "best": best, "plots": plots,
              "interrupted": interrupted}
    if args.json:
        print(json.dumps(counts, default=str))
    else:
        print(f"{out}: {len(rows)} of {len(run_specs)} runs recorded ({counts['ok']} ok, {counts['invalid']} "
              f"refused, {counts['failed']} failed or hung after retries); {counts['good']} walked all their steps "
              f"with the amplitude held and no fall, {counts['fell']} fell")
        if best is not None:
            params = ", ".join(f"{k[6:]} = {val:g}" if isinstance(val, float) else f"{k[6:]} = {val}"
                               for k, val in best.items() if k.startswith("param."))
            print(f"  best good run {best['run_id']}: {best['speed_cm_s']:.2f} cm/s ({params or 'the base gait'})")
        if interrupted:
            print(f"  stopped: run the same command again to do the remaining {len(run_specs) - len(rows)} runs")
    return 130 if interrupted else 0
