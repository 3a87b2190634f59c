"""`rockwalk estimate`: live rocking-state estimates and zero-velocity events from an IMU stream.

    rockwalk estimate --imu URL [--mount FILE.toml | --mount-rpy-deg R P Y] [--ab M --hee M]
                      [--jsonl FILE] [--duration S] [--lead S] [--latency S] [--damping C] [--fixed-model]

URL is anything pyserial opens: a device (/dev/ttyACM0), socket://127.0.0.1:PORT (as served by
`rockwalk imu-emulate --tcp PORT`), loop://. One JSON line per sample ({"type": "estimate", ...}: phi, phi_dot,
theta, theta_dot, psi_dot in rad and rad/s, the gyro bias, sds, time stamps; the rocking stiffness scale, damping
and period the filter has learnt online, unless --fixed-model) and one per zero-velocity event
({"type": "event", ...}) on stdout and, with --jsonl, in FILE (flushed after every line, so the log survives
Ctrl-C). A summary of the counters goes to stderr at the end.
"""
from __future__ import annotations

import json
import math
import sys
import time

from scripts import validate as v
from scripts.cli import UsageError

NAME = "estimate"
HELP = "live UKF rocking-state estimates and predicted zero-velocity events from an IMU stream"


def add_arguments(p) -> None:
    p.add_argument("--imu", required=True, metavar="URL",
                   help="IMU stream: device path, socket://127.0.0.1:PORT, loop://")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--mount", metavar="FILE.toml", type=v.in_file("mount"),
                   help="mount rotation (and gyro bias) from a TOML file ([mount], as calibrate-mount writes)")
    g.add_argument("--mount-rpy-deg", nargs=3, type=v.angle_deg(-360.0, 360.0, why="an orientation"),
                   metavar=("R", "P", "Y"),
                   help="mount rotation sensor-in-body as roll, pitch, yaw in degrees (R = Rz(Y) Ry(P) Rx(R))")
    p.add_argument("--ab", type=float, default=1.35, metavar="M", help="distance B to apex along the rod, m")
    p.add_argument("--hee", type=float, default=1.26, metavar="M", help="apex height, m")
    p.add_argument("--preset", default="cad_1p04kg", help="object preset name or TOML path")
    p.add_argument("--damping", type=float, default=None, metavar="C",
                   help="viscous damping about A-G, N m s/rad (default: the estimator's)")
    p.add_argument("--fixed-model", action="store_true",
                   help="keep the model's stiffness and the damping fixed (no online adaptation; for comparison)")
    p.add_argument("--estimator-config", metavar="FILE.toml", type=v.in_file("estimator config"),
                   help="estimator settings ([estimator] table)")
    p.add_argument("--lead", type=float, default=0.05, metavar="S", help="fire events this long before the zero, s")
    p.add_argument("--latency", type=float, default=None, metavar="S",
                   help="transport latency from the device's time stamp to host arrival on the fastest path, s "
                        "(default: the predictor's, 5 ms; sample age and gyro filter delay are the estimator's "
                        "sample_delay, not this)")
    p.add_argument("--jsonl", metavar="FILE", type=v.out_file(),
                   help="also write the JSON lines to FILE (flushed per line; overwritten unless --append; the "
                        "folder must exist)")
    p.add_argument("--append", action="store_true", help="append to the --jsonl file instead of overwriting it")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds (default: Ctrl-C)")
    p.add_argument("--quiet", action="store_true", help="no JSON lines on stdout (only the --jsonl file)")


def _positive(name: str, v, allow_zero: bool = False) -> None:
    if v is None:
        return
    if not (math.isfinite(v) and (v >= 0 if allow_zero else v > 0)):
        raise ValueError(f"--{name} must be a {'non-negative' if allow_zero else 'positive'} finite number, got {v!r}")


def build(args):
    """(estimator, predictor) from the parsed arguments; raises ValueError on bad input."""
    import dataclasses

    from twin.estimation.estimator import EstimatorConfig, RockingEstimator, load_estimator_config
    from twin.estimation.mount import MountConfig, load_mount
    from twin.estimation.zero_velocity import ZeroVelocityConfig, ZeroVelocityPredictor

    _positive("ab", args.ab)
    _positive("hee", args.hee)
    _positive("duration", args.duration)
    _positive("lead", args.lead, allow_zero=True)
    if args.latency is not None:
        _positive("latency", args.latency, allow_zero=True)
    _positive("damping", args.damping, allow_zero=True)
    if args.hee >= args.ab:
        raise ValueError(f"--hee ({args.hee} m) must be below --ab ({args.ab} m)")
    if args.mount:
        try:
            mount = load_mount(args.mount)
        except (ValueError, OSError) as exc:
            raise UsageError("--mount", str(exc)) from None
    elif args.mount_rpy_deg:
        mount = MountConfig.from_rpy(*(math.radians(x) for x in args.mount_rpy_deg))
    else:
        mount = MountConfig()
    try:
        cfg = load_estimator_config(args.estimator_config) if args.estimator_config else EstimatorConfig()
    except (ValueError, OSError) as exc:
        raise UsageError("--estimator-config", str(exc)) from None
    changes = dict(ab=args.ab, hee=args.hee, preset=args.preset)
    if args.damping is not None:
        changes["damping"] = args.damping
    if args.fixed_model:
        changes["adapt"] = False
    cfg = dataclasses.replace(cfg, **changes)
    est = RockingEstimator(cfg, mount)
    try:
        zv = ZeroVelocityConfig(lead=args.lead, **({} if args.latency is None else {"latency": args.latency}))
    except ValueError as exc:
        raise ValueError(f"--lead/--latency: {exc}") from None
    return est, ZeroVelocityPredictor.for_estimator(est, zv)


def run(args) -> int:
    est, pred = build(args)
    from bridge.serial_imu import ImuLinkLost, SerialImu

    if args.append and not args.jsonl:
        raise UsageError("--append", "needs --jsonl FILE")
    try:
        imu = SerialImu(args.imu)
    except ImuLinkLost as exc:
        raise UsageError("--imu", str(exc)) from None
    try:
        log = v.open_output(args.jsonl, args.append, flag="--jsonl", buffering=1) if args.jsonl else None
    except BaseException:
        imu.close()
        raise
    out = None if args.quiet else sys.stdout
    n_est = n_ev = 0

    def emit(obj) -> None:
        line = json.dumps(obj, separators=(",", ":"))
        if out is not None:
            out.write(line + "\n")
            out.flush()
        if log is not None:
            log.write(line + "\n")
            log.flush()

    deadline = None if args.duration is None else time.monotonic() + args.duration
    rc = 0
    try:
        while deadline is None or time.monotonic() < deadline:
            wait = 0.5 if deadline is None else max(0.0, min(0.5, deadline - time.monotonic()))
            try:
                s = imu.read(timeout=wait)
            except ImuLinkLost as exc:
                print(f"rockwalk estimate: IMU link lost: {exc}", file=sys.stderr)
                rc = 1
                break
            if s is None:
                continue
            e = est.update(s)
            if e is None:
                continue
            d = e.to_dict()
            d["type"] = "estimate"
            d["seq"] = s.seq
            emit(d)
            n_est += 1
            ev = pred.update(e)
            if ev is not None:
                d = ev.to_dict()
                d["type"] = "event"
                emit(d)
                n_ev += 1
    finally:
        link = imu.stats()
        imu.close()
        if log is not None:
            log.close()
        if not isinstance(sys.exc_info()[1], BrokenPipeError):  # a closed stdout: the dispatcher's one line only
            print(_summary(args, est.stats, link, n_est, n_ev), file=sys.stderr)
    return rc


def _summary(args, st, link, n_est: int, n_ev: int) -> str:
    why = ""
    if n_est == 0:
        if link.bytes == 0:
            why = (f"; nothing arrived from {args.imu} (is a device or `rockwalk imu-emulate` streaming there? "
                   "loop:// only returns what is written to it)")
        elif link.samples == 0:
            why = (f"; {link.bytes} bytes but no valid $RWIMU line ({link.bad} bad lines: wrong baud rate or "
                   "not an RWIMU stream?)")
        else:
            why = f"; {link.samples} samples but no estimate yet (the filter needs a few samples to start)"
    return (f"rockwalk estimate: {n_est} estimates, {n_ev} events; samples {st.samples}, missing {st.missing}, "
            f"invalid {st.invalid}, rejected angles {st.rejected_angles}, rejected gyro {st.rejected_gyro}, "
            f"non-monotonic {st.non_monotonic}, resets {st.resets}{why}")
