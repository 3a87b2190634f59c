"""`rockwalk run`: the live run -- the rock-and-walk controller on a UR10 over RTDE, with the IMU on its serial link.

    rockwalk run --robot HOST --imu URL [--arm] [gait flags as `rockwalk sim`] [--mount FILE.toml] [--out RUN_DIR]
                 [--json] [--dry-run-first] [--no-shadow] [--yes]

The library does the work (bridge.live_run.run_live): pre-motion checks (printed), the move to the start pose
(asked first; `--yes` confirms it without asking), the controller, the run folder (the dry run's, without the
truth columns). Rehearse it on one machine against `rockwalk emulate-ur --scene --hand --imu-tcp PORT`
(README: "live run, rehearsed on one machine"); the bench procedure is docs/bench.md.

Exit status: 0 when the walk ended as asked (its steps, or the goal), 1 when the controller stopped it for a fault
(the summary says why and how to recover; the run folder is complete), 2 for bad input or a robot / IMU that
cannot be reached (one line naming the flag, nothing moved).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from scripts import validate as v
from scripts.cli import UsageError
from scripts.gait_args import add_gait_arguments, gait_from_args

NAME = "run"
HELP = "live run: the controller walks the object with a UR10 over RTDE and the serial IMU; writes a run folder"


def add_arguments(p) -> None:
    p.add_argument("--robot", required=True, metavar="HOST", type=v.host_address("controller's address"),
                   help="the UR controller's address (RTDE 30004, script 30003); a non-loopback one needs --arm")
    p.add_argument("--imu", required=True, metavar="URL", type=v.serial_url(),
                   help="the IMU stream: a device (/dev/ttyACM0), socket://HOST:PORT (`emulate-ur --scene "
                        "--imu-tcp`), a pty path")
    p.add_argument("--arm", action="store_true",
                   help="allow motion on a robot that is not on loopback (check the cell is clear first)")
    add_gait_arguments(p)
    p.add_argument("--mount", type=v.in_file("mount file"), default=None, metavar="FILE.toml",
                   help="the IMU's mount, from `rockwalk calibrate-mount` (default: sensor axes = object axes)")
    p.add_argument("--workcell", type=v.in_file("workcell file"), default=None, metavar="FILE.toml",
                   help="where the robot base stands and where the hole is on tool0 (twin.control.config.Workcell "
                        "as a [workcell] table; default: the twin's cell)")
    p.add_argument("--speed-fraction", type=v.number(0.0, 1.0, lo_open=True, why="a fraction of the joint maxima"),
                   default=None, help="raise the safety filter's joint speed caps to this fraction of the UR10's "
                                      "maxima (default 0.25); a gait declaring more is refused without it")
    p.add_argument("--tcp-speed-max", type=v.number(0.0, 2.0, lo_open=True, unit="m/s"), default=None,
                   help="raise the safety filter's TCP speed cap, m/s (default 0.5)")
    p.add_argument("--release-timeout", type=v.number(1.0, 3600.0, unit="s"), default=None,
                   help="hand start: how long the controller waits for the release, s (default 120)")
    p.add_argument("--imu-timeout", type=v.number(0.0, 1.0, lo_open=True, unit="s"), default=None,
                   help="IMU silence that stops the arm, s (default 0.05, the controller's SupervisorConfig: five of "
                        "the BNO055's samples; the arm is at rest within 100 ms of the last sample). A rehearsal on a "
                        "loaded machine may need 0.1: the emulator's IMU stream then arrives in bursts")
    p.add_argument("--relaxed-watchdogs", action="store_true",
                   help="a rehearsal on a loaded machine only (a loopback robot): the servo program's stale limit "
                        "0.4 s, RTDE watchdog 0.5 s and largest step 5 periods' worth, the host watchdog 0.5 s, "
                        "instead of 40 ms / 100 ms / 1 period / 50 ms")
    p.add_argument("--max-time", type=v.number(1.0, 36000.0, unit="s"), default=None,
                   help="stop the walk after this long, s (default: from the steps)")
    p.add_argument("--out", default=None, metavar="RUN_DIR", help="run folder (default runs/live-<time>)")
    p.add_argument("--dry-run-first", action="store_true",
                   help="first run the dry run of the identical settings (in RUN_DIR/dry-run) and log its figures "
                        "beside the live run's")
    p.add_argument("--seed", type=v.count(0, 2**31 - 1), default=0, help="the dry run's simulated IMU seed")
    p.add_argument("--shadow", action=argparse.BooleanOptionalAction, default=True,
                   help="the shadow twin beside the robot, driven by its measured joints, in its own process: "
                        "shadow.csv in the run folder; it switches itself off (event shadow_off) when it falls "
                        "more than 1 s behind (default: on; --no-shadow: none)")
    p.add_argument("--yes", action="store_true", help="move to the start pose without asking")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--json", action="store_true", help="print summary.json (the checks go to stderr)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _confirm(args):
    if args.yes:
        return lambda question: True
    if not sys.stdin.isatty():
        return None  # refused: run_live says to pass --yes

    def ask(question: str) -> bool:
        print(question + " [y/N] ", end="", file=sys.stderr, flush=True)
        return sys.stdin.readline().strip().lower() in ("y", "yes")

    return ask


def run(args) -> int:
    from bridge.live_run import LiveRunConfig, LiveRunRefused, run_live
    from bridge.safety import NotArmed
    from twin.robot.interfaces import ImuError, RobotError

    gait = gait_from_args(args)
    workcell = None
    if args.workcell:
        from twin.config import load_toml, read_toml
        from twin.control.config import Workcell

        try:
            table = "workcell" if "workcell" in read_toml(args.workcell) else None
            workcell = load_toml(Workcell, args.workcell, table=table)
        except (ValueError, OSError) as exc:
            raise UsageError("--workcell", str(exc)) from None
    out = Path(args.out) if args.out else Path("runs") / time.strftime("live-%Y%m%d-%H%M%S")
    if args.out is None:
        out.parent.mkdir(exist_ok=True)
    try:
        cfg = LiveRunConfig(gait=gait, robot=args.robot, imu=args.imu, armed=args.arm, mount=args.mount, workcell=workcell,
                            start_xy=tuple(args.start_xy) if args.start_xy else None, speed_fraction=args.speed_fraction,
                            tcp_speed_max=args.tcp_speed_max, release_timeout=args.release_timeout,
                            imu_timeout=args.imu_timeout, relaxed_watchdogs=args.relaxed_watchdogs,
                            max_time=args.max_time, dry_run_first=args.dry_run_first, seed=args.seed,
                            shadow=args.shadow)
    except LiveRunRefused as exc:
        raise UsageError(exc.flag, str(exc).split(": ", 1)[-1]) from None
    report = (lambda line: print(line, file=sys.stderr, flush=True)) if args.json else \
        (lambda line: print(line, flush=True))
    try:
        res = run_live(cfg, out, report=report, confirm=_confirm(args), progress=not (args.quiet or args.json),
                       plots=not args.no_plots)
    except NotArmed:
        raise UsageError("--arm", f"{args.robot} is not a loopback address: a live run moves that robot; pass --arm "
                                  f"after checking the cell is clear (nothing was sent)") from None
    except LiveRunRefused as exc:
        raise UsageError(exc.flag, str(exc).split(": ", 1)[-1]) from None
    except RobotError as exc:
        raise UsageError("--robot", f"{args.robot}: {type(exc).__name__}: {exc}") from None
    except ImuError as exc:
        raise UsageError("--imu", f"{exc}") from None
    s = res.summary
    if args.json:
        print(json.dumps(s))
        return 1 if s.get("fault") else 0
    print(f"run folder: {res.out}")
    print(f"  {s['steps']} steps, stopped because: {s['stopped_because']}" + (f" ({s['message']})" if s.get("fault")
                                                                              else ""))
    print(f"  walked {s['displacement_m']:.3f} m (A' as the controller tracks it, zigzag-free) in "
          f"{s.get('apex_span_s', 0.0):.1f} s: {s['speed_cm_s']:.2f} cm/s (heading error "
          f"{s.get('heading_error_deg', float('nan')):+.1f} deg)")
    print(f"  amplitude {s['amplitude_deg_mean']:.2f} +- {s['amplitude_deg_sd']:.2f} deg (estimated, after step 3); "
          f"commanded {math.degrees(gait.rock):.1f} deg")
    pred = s.get("predicted_displacement_m")
    if pred is not None and math.isfinite(pred):
        print(f"  predicted (3D model, same controller) {pred:.3f} m in {s['predicted_duration_s']:.1f} s")
    dry = s.get("dry_run")
    if dry:
        print(f"  dry run (same settings): {dry['displacement_m']:.3f} m (A': {dry['apex_displacement_m']:.3f} m) in "
              f"{dry['duration_s']:.1f} s, stopped because {dry['stopped_because']} ({dry['folder']})")
    sh = s.get("shadow")
    if sh:
        lag = (sh.get("lag_ms") or {}).get("p99")
        print(f"  shadow twin: {sh.get('state')}, {sh.get('rows', 0)} rows in {res.out / 'shadow.csv'}"
              + (f", lag p99 {lag:.1f} ms" if lag is not None else ""))
    if s.get("recover"):
        print(f"  to recover: {s['recover']}")
    return 1 if s.get("fault") else 0
