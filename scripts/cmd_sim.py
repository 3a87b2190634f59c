"""`rockwalk sim`: a dry run -- the rock-and-walk controller walking the object in the PyBullet twin.

The full stack: the twin (UR10 on its pedestal, the caged object, the calibrated damper), the simulated BNO055,
the PyBullet robot backend (the same servoj law and safety filter as the real path), the estimator and the
controller. Writes a run folder (config.toml, signals.csv, events.jsonl, summary.json, plots) and prints the
summary.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

from scripts import validate as v
from scripts.gait_args import add_gait_arguments, gait_from_args  # noqa: F401 (gait_from_args: shared)

NAME = "sim"
HELP = "dry run: the controller walks the object in the twin; writes a run folder with signals, events, plots"


def add_arguments(p) -> None:
    add_gait_arguments(p)
    p.add_argument("--rate", type=int, choices=(125, 500), default=125,
                   help="control rate, Hz: 125 (UR10 CB3, the paper's) or 500 (e-Series)")
    p.add_argument("--damping", type=v.number(0.0, 1.0, unit="N m s/rad", why="a damper only removes energy"),
                   default=None, help="the twin's damper, N m s/rad (default: the calibrated 0.070)")
    p.add_argument("--seed", type=v.count(0, 2**31 - 1), default=0, help="simulated IMU seed")
    p.add_argument("--out", default=None, metavar="RUN_DIR", help="run folder (default runs/sim-<time>)")
    p.add_argument("--video", type=v.out_file(), default=None, metavar="FILE.mp4|.gif",
                   help="render a video of the run (headless, PyBullet's TinyRenderer)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--no-predict", action="store_true", help="skip the model's gait prediction")
    p.add_argument("--gui", action="store_true", help="show the PyBullet GUI (needs a display)")
    p.add_argument("--json", action="store_true", help="print summary.json")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args) -> int:
    import dataclasses

    from bridge.dry_run import DryRunConfig, run_dry
    from twin.sim.scene_config import SceneConfig

    gait = gait_from_args(args)
    if args.gui:
        v.check_display()
    scene = SceneConfig()
    if args.damping is not None:
        scene = dataclasses.replace(scene, damping=args.damping)
    out = Path(args.out) if args.out else Path("runs") / time.strftime("sim-%Y%m%d-%H%M%S")
    if args.out is None:
        out.parent.mkdir(exist_ok=True)
    cfg = DryRunConfig(gait=gait, rate=args.rate, start_xy=tuple(args.start_xy) if args.start_xy else None,
                       scene=scene, seed=args.seed, predict=not args.no_predict)
    res = run_dry(cfg, out, progress=not (args.quiet or args.json), gui=args.gui, video=args.video,
                  plots=not args.no_plots)
    s = res.summary
    if args.json:
        print(json.dumps(s))
        return 0
    print(f"run folder: {res.out}")
    print(f"  {s['steps']} steps, stopped because: {s['stopped_because']}" + (f" ({s['message']})" if s.get("fault")
                                                                              else ""))
    print(f"  walked {s['displacement_m']:.3f} m in {s['duration_s']:.1f} s: {s['speed_cm_s']:.2f} cm/s "
          f"(heading error {s.get('heading_error_deg', float('nan')):+.1f} deg)")
    print(f"  amplitude {s['amplitude_deg_mean']:.2f} +- {s['amplitude_deg_sd']:.2f} deg (true, after step 3; "
          f"estimated {s['est_amplitude_deg_mean']:.2f}); commanded {math.degrees(gait.rock):.1f} deg")
    pred = s.get("predicted_displacement_m")
    if pred is not None and math.isfinite(pred):
        print(f"  predicted (3D model, same controller) {pred:.3f} m in {s['predicted_duration_s']:.1f} s "
              f"({s['predicted_speed_cm_s']:.2f} cm/s); ideal chord-rule plan {s['ideal_displacement_m']:.3f} m")
    print(f"  {s['sim_s']:.1f} s simulated in {s['wall_s']:.1f} s ({s['real_time_factor']:.1f}x real time)")
    return 0
