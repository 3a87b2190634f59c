"""`rockwalk optimise`: the fastest gait that walks without falling and holds its amplitude under perturbations.

Optuna's TPE over gait parameters (amplitude, apex height, the move, the regulator), each trial dry-run in the
twin under `--cases` perturbation cases on a Dask cluster; the value is the worst case (or `--quantile`) of the
speeds, a fall or a lost amplitude counting 0. The model's prediction screens gaits first (`--screen`); the best
gait is confirmed on fresh cases over `--confirm-steps` and written as a gait TOML (`rockwalk sim --gait FILE`).
bridge/sweep/optimise.py has the details; docs/sweep.md the figures.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from scripts import validate as v
from scripts.cmd_sweep import add_engine_arguments

NAME = "optimise"
HELP = "find the fastest gait that walks without falling under perturbations (Optuna on the twin, Dask cluster)"


def add_arguments(p) -> None:
    p.add_argument("--gait", default="default", metavar="NAME|FILE.toml",
                   help="the base gait (its geometry and every field the search space leaves alone)")
    p.add_argument("--space", type=v.in_file("search space"), default=None, metavar="FILE.toml",
                   help="search space: a [space] table of {lo, hi} ranges / lists by dotted name (default: amplitude "
                        "14-32 deg, hee 1.15-1.30 m, the move's duration and timing, the regulator's gains)")
    p.add_argument("--budget", type=v.count(1, 100000), default=60,
                   help="dry runs of the twin study in all (trials x cases)")
    p.add_argument("--cases", type=v.count(1, 100), default=3,
                   help="perturbation cases per trial (the first the nominal world)")
    p.add_argument("--quantile", type=v.number(0.0, 1.0, why="a quantile"), default=0.0,
                   help="of the cases' speeds (0: the worst case)")
    p.add_argument("--steps", type=v.count(2, 2000), default=16, help="steps of each optimisation run")
    p.add_argument("--screen", type=v.count(0, 100000), default=0,
                   help="model predictions of the first stage (0: no screen)")
    p.add_argument("--screen-seeds", type=v.count(0, 1000), default=4,
                   help="the best screened gaits queued first in the twin study")
    p.add_argument("--confirm-cases", type=v.count(0, 100), default=3,
                   help="fresh cases (IMU seeds and draws unused by the study) the best gait is confirmed on")
    p.add_argument("--confirm-steps", type=v.count(2, 2000), default=40, help="steps of each confirmation run")
    p.add_argument("--speed-fraction", type=v.number(0.0, 1.0, lo_open=True,
                                                     why="a fraction of the UR10's joint speed maxima"),
                   default=None, help="joint speed caps the gaits are planned for (default: the base gait's)")
    p.add_argument("--tcp-speed-max", type=v.number(0.0, 1.0, lo_open=True,
                                                    why="the UR10's typical tool speed is 1 m/s"),
                   default=None, help="tool speed cap, m/s (default: the base gait's)")
    p.add_argument("--seed", type=v.count(0, 2**31 - 1), default=0, help="seed of the samplers and case draws")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output folder (default runs/optimise); an existing one of the same settings resumes")
    p.add_argument("--best", type=v.out_file(".toml"), default=None, metavar="FILE.toml",
                   help="where to write the best gait (default OUT/best.toml)")
    p.add_argument("--name", default="optimised", help="the written gait's name")
    add_engine_arguments(p)
    p.add_argument("--json", action="store_true", help="print the report as JSON")


def run(args) -> int:
    from bridge.sweep.optimise import DEFAULT_SPACE, OptimiseConfig, Optimiser, check_space, draw_cases
    from twin.config import read_toml
    from twin.model.gait import dump_gait, load_gait

    gait = load_gait(args.gait)
    changes = {}
    if args.speed_fraction is not None:
        changes["speed_fraction"] = args.speed_fraction
    if args.tcp_speed_max is not None:
        changes["tcp_speed_max"] = args.tcp_speed_max
    gait = gait.with_(name=args.name, **changes)
    space = dict(DEFAULT_SPACE)
    if args.space:
        raw = read_toml(args.space)
        if set(raw) != {"space"}:
            raise v.UsageError("--space", f"{args.space}: needs exactly one table, [space]")
        space = raw["space"]
    try:
        check_space(gait, space)
    except ValueError as e:
        raise v.UsageError("--space", str(e)) from None
    v.require(args.budget >= args.cases, "--budget", f"{args.budget} runs do not make one trial of {args.cases} cases")
    cases = tuple(draw_cases(args.cases, args.seed, first_imu_seed=100 + args.seed))
    confirm = tuple(draw_cases(args.confirm_cases, args.seed + 7919, first_imu_seed=1000 + args.seed))
    cfg = OptimiseConfig(gait=gait, space=space, cases=cases, confirm_cases=confirm, steps=args.steps,
                         confirm_steps=args.confirm_steps, budget=args.budget, screen=args.screen,
                         screen_seeds=args.screen_seeds, quantile=args.quantile, seed=args.seed)
    out = Path(args.out) if args.out else Path("runs") / "optimise"
    if args.out is None:
        out.parent.mkdir(exist_ok=True)
    elif not out.parent.exists():
        raise v.UsageError("--out", f"the parent folder {out.parent} does not exist")
    best_path = Path(args.best) if args.best else out / "best.toml"
    quiet = args.quiet or args.json
    log = (lambda *a: None) if quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    from bridge.interrupts import sigterm_as_interrupt
    from bridge.sweep.engine import Engine

    report: dict = {"out": str(out)}
    opt = None
    try:
        with sigterm_as_interrupt(), Engine(args.address, args.workers) as engine:
            opt = Optimiser(cfg, out, engine, progress=not quiet, log=log)
            seeds = opt.screen() if cfg.screen else []
            report["screen_seeds"] = seeds
            trials = opt.study(seeds)
            best = opt.best(trials)
            report["trials"] = len(trials)
            report["feasible"] = sum(t["bad"] == 0 for t in trials.values())
            if best is None:
                report["best"] = None
            else:
                report["best"] = {"params": best["params"], "robust_speed_cm_s": best["value"],
                                  "speeds_cm_s": [r["speed_cm_s"] for r in best["rows"]]}
                rows = opt.confirm(best["params"]) if cfg.confirm_cases else []
                report["confirm"] = [{k: r.get(k) for k in ("run_id", "status", "speed_cm_s", "fell",
                                                              "amplitude_held", "amplitude_deg_mean",
                                                              "amplitude_deg_sd", "steps", "stopped_because")}
                                     | {"case": {k[5:]: val for k, val in r.items() if k.startswith("case.")}}
                                     for r in rows]
                from bridge.sweep.optimise import robust_value, trial_gait

                cval, cbad = robust_value(rows, cfg.quantile) if rows else (math.nan, 0)
                report["confirm_robust_speed_cm_s"] = cval
                report["confirm_bad"] = cbad
                g, _, _ = trial_gait(gait, best["params"], 40)
                header = (f"Gait {args.name!r} found by `rockwalk optimise` ({report['trials']} trials, {len(cases)} "
                          f"perturbation cases each, {cfg.steps} steps;\nworst-case speed {best['value']:.2f} cm/s"
                          + (f"; confirmed over {cfg.confirm_steps} steps on {len(rows)} fresh cases: "
                             f"worst {cval:.2f} cm/s, {cbad} bad" if rows else "") + ").\n"
                          f"Speed caps it is planned for: speed_fraction {g.speed_fraction:g} of the UR10's joint "
                          f"speed maxima, tool {g.tcp_speed_max:g} m/s:\na live run needs the robot's caps raised "
                          f"to match (docs/sweep.md). Angles in radians.")
                best_path.write_text(dump_gait(g, header))
                report["best_toml"] = str(best_path)
    except KeyboardInterrupt:
        report["interrupted"] = True
    finally:
        if opt is not None:
            opt.close()
    (out / "report.json").write_text(json.dumps(report, indent=1, default=str)) if out.exists() else None
    if args.json:
        print(json.dumps(report, default=str))
    else:
        b = report.get("best")
        if report.get("interrupted"):
            print(f"{out}: stopped; run the same command again to carry on")
        elif b is None:
            print(f"{out}: {report.get('trials', 0)} trials, none walked every case without a fall with its "
                  f"amplitude held")
        else:
            print(f"{out}: {report['trials']} trials ({report['feasible']} feasible); best worst-case speed "
                  f"{b['robust_speed_cm_s']:.2f} cm/s over {cfg.steps} steps")
            if "confirm" in report:
                print(f"  confirmed over {cfg.confirm_steps} steps on {len(report['confirm'])} fresh cases: "
                      f"worst {report['confirm_robust_speed_cm_s']:.2f} cm/s, {report['confirm_bad']} bad")
            print(f"  gait written to {report['best_toml']} (rockwalk sim --gait {report['best_toml']})")
    return 130 if report.get("interrupted") else 0
