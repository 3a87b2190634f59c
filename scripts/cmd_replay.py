"""`rockwalk replay RUN_DIR`: the twin re-simulates a recorded run from its measured joint trajectory
(twin.experiments.replay) and writes a run folder of its prediction, for `rockwalk compare RUN_DIR OUT`."""
from __future__ import annotations

import json
import time
from pathlib import Path

from scripts import validate as v

NAME = "replay"
HELP = "re-simulate a recorded run in the twin from its measured joints; writes a run folder of the prediction"


def add_arguments(p) -> None:
    p.add_argument("run_dir", type=v.run_dir(), metavar="RUN_DIR", help="the recorded run folder (dry or live)")
    p.add_argument("--out", type=v.out_dir(), default=None, metavar="DIR",
                   help="the replay's run folder (default runs/replay-<time>)")
    p.add_argument("--world", type=v.world_file(), default=None, metavar="FILE.toml",
                   help="a world file on top of the run's twin (e.g. from `rockwalk calibrate --out`)")
    p.add_argument("--drive", choices=("q", "target"), default="q",
                   help="q: the measured joints (any run); target: the recorded setpoints (a twin run's own input)")
    p.add_argument("--seed", type=v.count(0, 2**31 - 1), default=None, help="simulated IMU seed (default: the run's)")
    p.add_argument("--no-imu", action="store_true", help="no simulated IMU and estimator (no est_* columns)")
    p.add_argument("--json", action="store_true", help="print the replay's summary.json")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args) -> int:
    from twin.experiments.replay import ReplayConfig, replay

    out = Path(args.out) if args.out else Path("runs") / time.strftime("replay-%Y%m%d-%H%M%S")
    if args.out is None:
        out.parent.mkdir(exist_ok=True)
    v.require(Path(out).resolve() != Path(args.run_dir).resolve(), "--out", "the replay must not overwrite its run")
    cfg = ReplayConfig(world=args.world, seed=args.seed, imu=not args.no_imu, drive=args.drive)
    res = replay(args.run_dir, out, cfg, progress=not (args.quiet or args.json))
    s = res.summary
    if args.json:
        print(json.dumps(s))
        return 0
    print(f"replay folder: {res.out}")
    print(f"  {res.rows} rows, {s['steps']} steps: displacement {s['displacement_m']:.3f} m, amplitude "
          f"{s['amplitude_deg_mean']:.2f} deg, step duration {s['step_duration_s_mean']:.3f} s")
    print(f"  {res.sim_s:.1f} s simulated in {res.wall_s:.1f} s ({s['real_time_factor']:.1f}x real time)")
    print(f"  compare: rockwalk compare {args.run_dir} {res.out}")
    return 0
