"""`rockwalk imu-emulate`: stream a simulated IMU (rocking object) in the $RWIMU line protocol, in real time."""
from __future__ import annotations

import argparse
import math
import sys
import time

from scripts import validate as v
from scripts.cli import UsageError
from scripts.ready import announce, stop_on_sigterm, withdraw

NAME = "imu-emulate"
HELP = "stream a simulated BNO055 on the rocking object over a pty or loopback TCP, in the $RWIMU protocol"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--pty", action="store_true", help="stream to a pseudo-terminal (the default); prints its path")
    where.add_argument("--tcp", type=v.port(allow_zero=True), metavar="PORT",
                       help="serve one client at a time on TCP PORT (0: any free)")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on with --tcp (default 127.0.0.1)")
    parser.add_argument("--duration", type=v.number(0.0, lo_open=True, unit="s"), default=None, metavar="S",
                        help="seconds to run, from launch (default: until Ctrl-C)")
    parser.add_argument("--rock-deg", type=v.angle_deg(0.0, 90.0, hi_open=True,
                                                       why="a rocking amplitude; 90 deg would lay the rim flat"),
                        default=14.0, help="rocking amplitude phi0, deg, in [0, 90) (default 14; > 0 with "
                                           "--source model or --rest-s)")
    parser.add_argument("--tilt-deg", type=v.angle_deg(0.0, 90.0, lo_open=True,
                                                       why="tilt of the base normal: 0 is lying flat"),
                        default=math.degrees(math.acos(1.26 / 1.35)),
                        help="tilt theta of the base normal from vertical, deg, in (0, 90] "
                             "(default 21.0 = acos(1.26/1.35))")
    parser.add_argument("--source", choices=("model", "analytic"), default="model",
                        help="motion: 'model' = the exact 3D rocking model with the apex held (twin.model.dynamics, "
                             "default), 'analytic' = phi0 cos(2 pi t / period) rolling on a line")
    parser.add_argument("--ab", type=v.number(0.0, lo_open=True, unit="m"), default=1.35,
                        help="with --source model: apex distance from B, m")
    parser.add_argument("--preset", default="cad_1p04kg", help="with --source model: object preset")
    parser.add_argument("--damping", type=v.number(0.0, unit="N m s/rad", why="a damper only removes energy"),
                        default=0.0,
                        help="with --source model: damper about the apex-contact axis, N m s/rad, >= 0 (default 0)")
    parser.add_argument("--period", type=v.number(0.0, lo_open=True, unit="s"), default=3.1, metavar="S",
                        help="with --source analytic: rocking period, s (default 3.1)")
    parser.add_argument("--latency-ms", type=v.number(0.0, 1000.0, unit="ms"), default=10.0,
                        help="simulated sample latency, ms, in [0, 1000] (default 10)")
    parser.add_argument("--mount-rpy-deg", nargs=3, type=v.angle_deg(-360.0, 360.0, why="an orientation"),
                        default=None, metavar=("R", "P", "Y"),
                        help="IMU mounting, sensor-in-body, as roll, pitch, yaw in degrees: R_bs = Rz(Y) Ry(P) Rx(R) "
                             "(twin.estimation.mount convention; default: sensor axes = body axes)")
    parser.add_argument("--rest-s", type=v.number(0.0, 3600.0, unit="s"), default=0.0, metavar="S",
                        help="hold the object still at phi = 0 for S s, then push it so it rocks with amplitude "
                             "--rock-deg (what `rockwalk calibrate-mount` records; default 0: released at +rock). "
                             "With --tcp each client that connects gets the rest from its connection on (like the "
                             "Mega, which restarts when its port opens); with --pty the rest starts at launch")
    parser.add_argument("--drift-ppm", type=v.number(-50000.0, 50000.0, unit="ppm"), default=0.0,
                        help="the device clock (t_us) runs this many ppm fast (negative: slow); default 0")
    parser.add_argument("--seed", type=v.count(0), default=0, help="noise and bias seed, >= 0 (default 0)")
    parser.add_argument("--feed-hz", type=v.number(100.0, 10000.0, unit="Hz"), default=200.0,
                        help="rate at which the motion is evaluated and fed to the simulated BNO055 (its filters run "
                             "at it; a multiple of 100 keeps the polls on the grid), Hz, in [100, 10000] (default 200)")
    parser.add_argument("--ideal-imu", action="store_true",
                        help="an ideal BNO055 (twin.sim.imu SimImuConfig.ideal: exact orientation, no gyro filter, "
                             "sample age, scale error or drift; noise, zero-rate offset and quantisation stay)")
    parser.add_argument("--ready-file", default=None, metavar="PATH", type=v.out_file(),
                        help="once listening, write PATH (atomically) with the port as JSON; removed on exit "
                             "(`rockwalk wait-ready PATH` waits for it). A 'ready:' line is printed on stdout "
                             "either way")


def _check(args) -> None:
    if args.source == "model":
        v.require(args.rock_deg > 0, "--rock-deg", "must be positive with --source model")
    if args.rest_s > 0:
        v.require(args.rock_deg > 0, "--rock-deg", "must be positive with --rest-s")


def _motion(args):
    from bridge.imu_stream import RestThenRelease, RockingMotion

    if args.source == "model":
        from twin.model.motion import default_row1_motion

        motion = default_row1_motion(rock=math.radians(args.rock_deg), tilt=math.radians(args.tilt_deg),
                                     preset=args.preset, ab=args.ab, damping=args.damping)
    else:
        motion = RockingMotion(rock_amplitude=math.radians(args.rock_deg), tilt=math.radians(args.tilt_deg),
                               period=args.period)
    if args.rest_s > 0:
        motion = RestThenRelease(motion, args.rest_s)
    return motion


def run(args) -> int:
    _check(args)
    from bridge.imu_stream import ImuStreamer, PtySink, TcpSink
    from twin.estimation.mount import MountConfig
    from twin.sim.imu import SimImuConfig

    mount = (MountConfig() if args.mount_rpy_deg is None
             else MountConfig.from_rpy(*(math.radians(x) for x in args.mount_rpy_deg)))
    imu_kw = dict(seed=args.seed, latency=args.latency_ms * 1e-3, mount_quat=mount.quat)
    cfg = SimImuConfig.ideal(**imu_kw) if args.ideal_imu else SimImuConfig(**imu_kw)
    motion = _motion(args)  # refuses bad values before anything listens

    def streamer(sink, motion_):
        return ImuStreamer(motion_, sink, cfg, feed_rate=args.feed_hz, device_rate_error=args.drift_ppm * 1e-6)

    if args.tcp is not None:
        try:
            sink = TcpSink(port=args.tcp, host=args.host)
        except ValueError as exc:
            raise UsageError("--tcp/--host", str(exc)) from None
    else:
        sink = PtySink()
    t_end = None if args.duration is None else time.monotonic() + args.duration
    per_client = args.tcp is not None and args.rest_s > 0
    print(f"streaming $RWIMU at 100 Hz on {sink.where}", flush=True)
    if per_client:
        print(f"  each client gets {args.rest_s:g} s at rest from its connection, then the push", flush=True)
    elif args.rest_s > 0:
        print(f"  the rest ({args.rest_s:g} s) starts now: a pty cannot tell when a client opens it", flush=True)
    announce("imu-emulate", sink.host if args.tcp is not None else "pty",
             {"tcp": sink.port} if args.tcp is not None else {}, args.ready_file, url=sink.where)
    interrupted = False
    totals = _Totals()
    try:
        with stop_on_sigterm():
            if per_client:
                _serve_per_client(sink, lambda: streamer(sink, _motion(args)), t_end, totals)  # noqa: B023
            else:
                s = streamer(sink, motion)
                try:
                    s.run(None if t_end is None else max(1e-3, t_end - time.monotonic()))
                finally:
                    totals.add(s.stats())
    except KeyboardInterrupt:
        interrupted = True
    finally:
        withdraw(args.ready_file)
        sink.close()
    print(f"{'interrupted' if interrupted else 'done'}: {totals.written} lines written, {totals.unsent} unsent, "
          f"{totals.sim_time:.2f} s simulated in {totals.wall_time:.2f} s ({totals.sessions} stream"
          f"{'s' if totals.sessions != 1 else ''}); {totals.late} lines > 5 ms behind their deadline, worst "
          f"{totals.late_max * 1e3:.1f} ms", file=sys.stderr, flush=True)
    return 0


class _Totals:
    def __init__(self):
        self.written = self.unsent = self.late = self.sessions = 0
        self.sim_time = self.wall_time = self.late_max = 0.0

    def add(self, st) -> None:
        self.sessions += 1
        self.written += st.lines_written
        self.unsent += st.lines_unsent
        self.late += st.late_over_5ms
        self.sim_time += st.sim_time
        self.wall_time += st.wall_time
        self.late_max = max(self.late_max, st.late_max)


def _serve_per_client(sink, make_streamer, t_end, totals) -> None:
    """One stream per client, from its connection until it disconnects (or the time is up): the rest phase
    starts when the client connects, however late it comes."""
    import threading

    s = make_streamer()  # made before the client comes (the model motion is wound to its first zero crossing)
    while t_end is None or time.monotonic() < t_end:
        if sink.client is None:
            sink.wait(0.1 if t_end is None else max(0.0, min(0.1, t_end - time.monotonic())))
            continue
        done = threading.Event()

        def watch(st=s):  # the client hung up (or stalled and was dropped): end this stream
            while not done.wait(0.05):
                if sink.client is None:
                    st.stop()
                    return

        threading.Thread(target=watch, daemon=True).start()
        try:
            s.run(None if t_end is None else max(1e-3, t_end - time.monotonic()))
        finally:
            done.set()
            totals.add(s.stats())
        s = make_streamer()
