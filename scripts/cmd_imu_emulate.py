"""`rockwalk imu-emulate`: stream a simulated IMU (rocking object) in the $RWIMU line protocol, in real time."""
from __future__ import annotations

import argparse
import math
import sys

NAME = "imu-emulate"
HELP = "stream a simulated BNO055 on the rocking object over a pty or loopback TCP, in the $RWIMU protocol"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--pty", action="store_true", help="stream to a pseudo-terminal (the default); prints its path")
    where.add_argument("--tcp", type=int, metavar="PORT", help="serve one client at a time on TCP PORT (0: any free)")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on with --tcp (default 127.0.0.1)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="seconds to stream (default: until Ctrl-C)")
    parser.add_argument("--rock-deg", type=float, default=14.0, help="rocking amplitude phi0, deg (default 14)")
    parser.add_argument("--tilt-deg", type=float, default=math.degrees(math.acos(1.26 / 1.35)),
                        help="tilt theta of the base normal from vertical, deg (default 21.0 = acos(1.26/1.35))")
    parser.add_argument("--source", choices=("model", "analytic"), default="model",
                        help="motion: 'model' = the exact 3D rocking model with the apex held (twin.model.dynamics, "
                             "default), 'analytic' = phi0 cos(2 pi t / period) rolling on a line")
    parser.add_argument("--ab", type=float, default=1.35, help="with --source model: apex distance from B, m")
    parser.add_argument("--preset", default="cad_1p04kg", help="with --source model: object preset")
    parser.add_argument("--damping", type=float, default=0.0,
                        help="with --source model: damper about the apex-contact axis, N m s/rad (default 0)")
    parser.add_argument("--period", type=float, default=3.1, metavar="S",
                        help="with --source analytic: rocking period, s (default 3.1)")
    parser.add_argument("--latency-ms", type=float, default=10.0, help="simulated sample latency, ms (default 10)")
    parser.add_argument("--mount-rpy-deg", nargs=3, type=float, default=None, metavar=("R", "P", "Y"),
                        help="IMU mounting, sensor-in-body, as roll, pitch, yaw in degrees: R_bs = Rz(Y) Ry(P) Rx(R) "
                             "(twin.estimation.mount convention; default: sensor axes = body axes)")
    parser.add_argument("--rest-s", type=float, default=0.0, metavar="S",
                        help="hold the object still at phi = 0 for S s, then push it so it rocks with amplitude "
                             "--rock-deg (what `rockwalk calibrate-mount` records; default 0: released at +rock)")
    parser.add_argument("--drift-ppm", type=float, default=0.0,
                        help="the device clock (t_us) runs this many ppm fast (negative: slow); default 0")
    parser.add_argument("--seed", type=int, default=0, help="noise and bias seed (default 0)")
    parser.add_argument("--feed-hz", type=float, default=200.0,
                        help="rate at which the motion is evaluated and fed to the simulated BNO055 (its filters run "
                             "at it; a multiple of 100 keeps the polls on the grid), Hz (default 200)")
    parser.add_argument("--ideal-imu", action="store_true",
                        help="an ideal BNO055 (twin.sim.imu SimImuConfig.ideal: exact orientation, no gyro filter, "
                             "sample age, scale error or drift; noise, zero-rate offset and quantisation stay)")


def _check(args) -> None:
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ValueError(f"--duration must be a positive number of seconds, got {args.duration}")
    if not (math.isfinite(args.rock_deg) and 0 <= args.rock_deg < 90):
        raise ValueError(f"--rock-deg must be in [0, 90), got {args.rock_deg}")
    if not (math.isfinite(args.tilt_deg) and 0 < args.tilt_deg <= 90):
        raise ValueError(f"--tilt-deg must be in (0, 90], got {args.tilt_deg}")
    if not (math.isfinite(args.period) and args.period > 0):
        raise ValueError(f"--period must be a positive number of seconds, got {args.period}")
    if not (math.isfinite(args.latency_ms) and 0 <= args.latency_ms <= 1000):
        raise ValueError(f"--latency-ms must be in [0, 1000], got {args.latency_ms}")
    if args.seed < 0:
        raise ValueError(f"--seed must be a non-negative integer, got {args.seed}")
    if args.tcp is not None and not 0 <= args.tcp <= 65535:
        raise ValueError(f"--tcp PORT must be in 0..65535, got {args.tcp}")
    if not (math.isfinite(args.feed_hz) and 100 <= args.feed_hz <= 10000):
        raise ValueError(f"--feed-hz must be in [100, 10000], got {args.feed_hz}")
    if args.mount_rpy_deg is not None and not all(math.isfinite(v) for v in args.mount_rpy_deg):
        raise ValueError(f"--mount-rpy-deg must be three finite angles, got {args.mount_rpy_deg}")
    if not (math.isfinite(args.rest_s) and 0 <= args.rest_s <= 3600):
        raise ValueError(f"--rest-s must be in [0, 3600] s, got {args.rest_s}")
    if not (math.isfinite(args.drift_ppm) and abs(args.drift_ppm) <= 50000):
        raise ValueError(f"--drift-ppm must be within +-50000, got {args.drift_ppm}")


def run(args) -> int:
    _check(args)
    from bridge.imu_stream import ImuStreamer, PtySink, RestThenRelease, RockingMotion, TcpSink
    from twin.estimation.mount import MountConfig
    from twin.sim.imu import SimImuConfig

    mount = (MountConfig() if args.mount_rpy_deg is None
             else MountConfig.from_rpy(*(math.radians(v) for v in args.mount_rpy_deg)))

    if args.source == "model":
        from twin.model.motion import default_row1_motion

        if not (math.isfinite(args.damping) and args.damping >= 0):
            raise ValueError(f"--damping must be >= 0, got {args.damping}")
        if args.rock_deg <= 0:
            raise ValueError("--rock-deg must be positive with --source model")
        motion = default_row1_motion(rock=math.radians(args.rock_deg), tilt=math.radians(args.tilt_deg),
                                     preset=args.preset, ab=args.ab, damping=args.damping)
    else:
        motion = RockingMotion(rock_amplitude=math.radians(args.rock_deg), tilt=math.radians(args.tilt_deg),
                               period=args.period)
    if args.rest_s > 0:
        if args.rock_deg <= 0:
            raise ValueError("--rock-deg must be positive with --rest-s")
        motion = RestThenRelease(motion, args.rest_s)
    imu_kw = dict(seed=args.seed, latency=args.latency_ms * 1e-3, mount_quat=mount.quat)
    cfg = SimImuConfig.ideal(**imu_kw) if args.ideal_imu else SimImuConfig(**imu_kw)
    sink = TcpSink(port=args.tcp, host=args.host) if args.tcp is not None else PtySink()
    streamer = ImuStreamer(motion, sink, cfg, feed_rate=args.feed_hz, device_rate_error=args.drift_ppm * 1e-6)
    print(f"streaming $RWIMU at 100 Hz on {sink.where}", flush=True)
    interrupted = False
    try:
        streamer.run(args.duration)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        sink.close()
    st = streamer.stats()
    print(f"{'interrupted' if interrupted else 'done'}: {st.lines_written} lines written, {st.lines_unsent} unsent, "
          f"{st.sim_time:.2f} s simulated in {st.wall_time:.2f} s; {st.late_over_5ms} lines > 5 ms behind their "
          f"deadline, worst {st.late_max * 1e3:.1f} ms", file=sys.stderr, flush=True)
    return 0
