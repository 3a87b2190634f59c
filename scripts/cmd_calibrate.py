"""`rockwalk calibrate RUN_DIR`: the twin's uncertain parameters fitted to a recorded run by replaying it
(twin.experiments.calibrate: scipy.optimize.least_squares on replays), with the prediction error before and
after; `--out FILE.toml` writes the fitted world file (`rockwalk replay --world`, `rockwalk sim --world`)."""
from __future__ import annotations

import json

from scripts import validate as v

NAME = "calibrate"
HELP = "fit the twin's damping, AB error, IMU latency, ... to a recorded run; writes a world file"


def _params(text: str) -> tuple[str, ...]:
    import argparse

    from twin.experiments.calibrate import PARAMS

    names = tuple(s.strip() for s in text.split(",") if s.strip())
    bad = [n for n in names if n not in PARAMS]
    if not names or bad:
        raise argparse.ArgumentTypeError(f"unknown parameter(s) {', '.join(bad) or '(none)'}; choose from "
                                         f"{', '.join(PARAMS)}")
    if len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"a parameter is named twice in {text!r}")
    return names


_params.__name__ = "parameter list"


def add_arguments(p) -> None:
    p.add_argument("run_dir", type=v.run_dir(), metavar="RUN_DIR", help="the recorded run folder")
    p.add_argument("--params", type=_params, default=None, metavar="NAME,...",
                   help="what to fit (default damping,ab,latency): damping, ab, latency, mass, inertia, "
                        "floor_friction, cage_friction")
    p.add_argument("--source", choices=("auto", "est", "true"), default="auto",
                   help="est: the estimator's angles (what a live run has; auto); true: the twin's truth (an "
                        "emulated run; no latency then)")
    p.add_argument("--max-replays", type=v.count(2, 500), default=40, help="replays at most (each one a full replay)")
    p.add_argument("--out", type=v.out_file(".toml"), default=None, metavar="FILE.toml",
                   help="write the fitted world file")
    p.add_argument("--json", action="store_true",
                   help='print {"params": {name: {"value", "sd"}}, "error_before", "error_after", ...}')


def run(args) -> int:
    from twin.experiments.calibrate import DEFAULT_PARAMS, CalibrateConfig, calibrate
    from twin.sim.world import write_world

    cfg = CalibrateConfig(params=args.params or DEFAULT_PARAMS, source=args.source, max_evals=args.max_replays)
    res = calibrate(args.run_dir, cfg)
    if args.out:
        lines = [f"fitted by rockwalk calibrate from {args.run_dir} (source {res.source}, {res.evals} replays)"]
        for name, p in res.params.items():
            lines.append(f"{name} ({p['key']}): {p['value']:.6g} +- {p['sd']:.2g} {p['unit']}")
        write_world(res.world, args.out, header="\n".join(lines))
    if args.json:
        print(json.dumps(res.to_json()))
        return 0
    print(f"calibrated from {args.run_dir}: source {res.source}, {res.evals} replays, {res.wall_s:.0f} s")
    for name, p in res.params.items():
        print(f"  {name:15s} {p['value']:.5g} +- {p['sd']:.2g} {p['unit']}   (twin: {p['start']:.5g})")
    import math

    print(f"  residual rms {math.degrees(res.cost_before):.3f} -> {math.degrees(res.cost_after):.3f} deg")
    for src in res.error_before:
        b, a = res.error_before[src], res.error_after[src]
        print(f"  [{src}] phi rms {_f(b['phi_rms_diff_deg'])} -> {_f(a['phi_rms_diff_deg'])} deg; final position "
              f"difference {_f(b['final_position_diff_m'])} -> {_f(a['final_position_diff_m'])} m; lag "
              f"{_f(b['lag_ms'])} -> {_f(a['lag_ms'])} ms")
    if args.out:
        print(f"  world file: {args.out}")
    return 0


def _f(x) -> str:
    return "-" if x is None else f"{x:.3g}"
