"""`rockwalk emulate-ur`: serve an emulated UR10 controller (RTDE, dashboard, script port) from the PyBullet arm,
or with `--scene` from the whole twin (arm + object caged at its rest pose: the object rocks when the arm moves).

With `--scene` the twin is the emulated bench (bridge.emulated_bench.EmulatedBench), set up for the gait flags
`rockwalk sim` and `rockwalk run` take (scripts.gait_args): `--hand` holds the object at the hand-start pose
(released `--release-after` s after the host starts holding the arm under servo, or by the dashboard command
`emulator release`), `--imu-tcp PORT` / `--imu-pty` streams the scene's own simulated BNO055 in the $RWIMU
protocol, so that `rockwalk run --robot HOST --imu URL` rehearses a live run against one simulated world.

The project's servo program (bridge.rtde.script.RockwalkScriptProtocol) is registered, so RtdeRobot works against
it as against a controller; ur_rtde's RTDEControlInterface script is understood too.
"""
from __future__ import annotations

import errno
import ipaddress
import math
import socket
import sys
import time

from scripts import validate as v
from scripts.cli import UsageError
from scripts.gait_args import add_gait_arguments, gait_from_args
from scripts.ready import announce, stop_on_sigterm, withdraw

NAME = "emulate-ur"
HELP = "emulate a UR10 controller (RTDE 30004, dashboard 29999, script 30003) backed by the PyBullet arm or twin"

DEFAULT_Q0_DEG = (0.0, -90.0, 90.0, -90.0, -90.0, 0.0)
DEFAULT_APEX_HEIGHT = 1.26  # m, Table I row 1 (hee)


def add_arguments(p) -> None:
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1, loopback only)")
    p.add_argument("--rate", type=int, choices=(125, 500), default=None,
                   help="controller rate, Hz (default: 500 for controller version >= 5, else 125)")
    p.add_argument("--controller-version", default="5.11", help="reported controller version X.Y[.Z.B] (default 5.11)")
    p.add_argument("--rtde-port", type=v.port(allow_zero=True), default=30004, help="RTDE port (0: any free one)")
    p.add_argument("--dashboard-port", type=v.port(allow_zero=True), default=29999,
                   help="dashboard port (0: any free one)")
    p.add_argument("--script-port", type=v.port(allow_zero=True), default=30003,
                   help="script (secondary client) port (0: any free one)")
    p.add_argument("--q0-deg", type=v.angle_deg(-360.0, 360.0, why="the UR10's joint limits are +-360 deg"), nargs=6,
                   default=None, metavar="Q",
                   help="initial joint angles of the bare arm, degrees, each within the UR10's +-360 deg "
                        "(default: 0 -90 90 -90 -90 0; not with --scene, where the joints hold the object at rest)")
    p.add_argument("--scene", action="store_true",
                   help="back the emulator with the full twin (twin.sim.scene.Scene: arm + caged object at rest)")
    p.add_argument("--scene-config", default=None, metavar="TOML", type=v.in_file("scene config"),
                   help="scene settings file (twin.sim.scene_config; default: the built-in defaults); with --scene")
    p.add_argument("--apex-height", type=float, default=None, metavar="M",
                   help=f"apex height above the floor at the rest pose, m (default {DEFAULT_APEX_HEIGHT}); with --scene")
    bench = p.add_argument_group("the emulated bench (with --scene): the gait flags of `rockwalk sim` / `run`")
    add_gait_arguments(bench)
    p.add_argument("--hand", action="store_true",
                   help="with --scene: hold the object at the gait's hand-start pose (rocked to +rock, A' at "
                        "--start-xy) until the release")
    p.add_argument("--release-after", type=v.number(0.0, 600.0, unit="s"), default=1.0, metavar="S",
                   help="with --hand: the hand lets go S s after the host starts servoing the arm and holds it "
                        "still (the controller's HOLD); 0: only on the dashboard command `emulator release`")
    imu = p.add_mutually_exclusive_group()
    imu.add_argument("--imu-tcp", type=v.port(allow_zero=True), default=None, metavar="PORT",
                     help="with --scene: stream the scene's simulated BNO055 ($RWIMU) on TCP PORT of --host "
                          "(0: any free one; read it with --imu socket://HOST:PORT)")
    imu.add_argument("--imu-pty", action="store_true",
                     help="with --scene: stream the scene's simulated BNO055 ($RWIMU) on a pseudo-terminal")
    p.add_argument("--ideal-imu", action="store_true",
                   help="an ideal BNO055 (twin.sim.imu SimImuConfig.ideal) instead of the realistic default")
    p.add_argument("--imu-seed", type=v.count(0, 2**31 - 1), default=0, help="the simulated IMU's noise seed")
    p.add_argument("--world", type=v.world_file(), default=None, metavar="FILE.toml",
                   help="with --scene: the bench's world differs from the twin the host's controller models "
                        "(twin/sim/world.py, as `rockwalk sim --world`): a 'real' run with a known reality gap")
    p.add_argument("--truth", type=v.out_file(), default=None, metavar="FILE.csv",
                   help="with --scene: write the object's true pose every 10 ms (what a live run cannot see)")
    p.add_argument("--gui", action="store_true", help="open the PyBullet window (needs --scene and a display)")
    p.add_argument("--seconds", type=float, default=None, help="stop after this long (default: until Ctrl-C)")
    p.add_argument("--status-every", type=float, default=5.0, help="print a status line every N s (0: never)")
    p.add_argument("--ready-file", default=None, metavar="PATH", type=v.out_file(),
                   help="once listening, write PATH (atomically) with the ports as JSON; removed on exit "
                        "(`rockwalk wait-ready PATH` waits for it). A 'ready:' line is printed on stdout either way")


def _check_args(args) -> None:
    try:
        addr = ipaddress.ip_address(args.host)
    except ValueError:
        raise ValueError(f"--host must be an IP address, got {args.host!r}") from None
    if not addr.is_loopback:
        _check_bindable(args.host)
        print(f"warning: binding a non-loopback address {args.host}: the emulator is reachable from the network",
              file=sys.stderr, flush=True)
    if args.seconds is not None and not (math.isfinite(args.seconds) and args.seconds > 0):
        raise ValueError(f"--seconds must be > 0, got {args.seconds}")
    if not (math.isfinite(args.status_every) and args.status_every >= 0):
        raise ValueError(f"--status-every must be >= 0 s, got {args.status_every}")
    if args.scene:
        if args.q0_deg is not None:
            raise ValueError("--q0-deg does not apply with --scene (the joints come from IK holding the object)")
        if args.apex_height is not None and not (math.isfinite(args.apex_height) and args.apex_height > 0):
            raise ValueError(f"--apex-height must be a positive height in m, got {args.apex_height}")
    else:
        for flag, value in (("--scene-config", args.scene_config), ("--apex-height", args.apex_height),
                            ("--imu-tcp", args.imu_tcp), ("--imu-pty", args.imu_pty or None),
                            ("--hand", args.hand or None), ("--truth", args.truth), ("--world", args.world)):
            if value is not None:
                raise ValueError(f"{flag} needs --scene")
        if args.gui:
            raise ValueError("--gui needs --scene (the bare arm, Ur10Arm.standalone, runs headless only)")
        if args.q0_deg is not None and not all(math.isfinite(v) for v in args.q0_deg):
            raise ValueError(f"--q0-deg must be 6 finite angles, got {args.q0_deg}")
    if args.gui:
        v.check_display("--gui")


def _check_bindable(host: str) -> None:
    """A non-loopback --host must be an address of this machine (before anything else is started)."""
    sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM)
    try:
        sock.bind((host, 0))
    except OSError as exc:
        raise UsageError("--host", f"cannot bind {host}: {exc.strerror} (give an address of this machine, "
                                   "e.g. 127.0.0.1)") from None
    finally:
        sock.close()


_PORT_FLAGS = {"rtde": "--rtde-port", "dashboard": "--dashboard-port", "script": "--script-port"}


def _bind_error(exc: OSError, args) -> UsageError:
    """The emulator's "NAME: cannot bind HOST:PORT: why" as the flag to change."""
    text = exc.strerror or str(exc)
    name = text.split(":", 1)[0]
    flag = "--host" if exc.errno == errno.EADDRNOTAVAIL else _PORT_FLAGS.get(name, "--host")
    hint = {errno.EADDRINUSE: "; another server (an emulator still running?) holds it: stop it or pick another port",
            errno.EACCES: "; ports below 1024 need privileges: pick another port"}.get(exc.errno, "")
    return UsageError(flag, f"{text}{hint}")


def _imu_sink(args):
    from bridge.imu_stream import PtySink, TcpSink

    if args.imu_tcp is not None:
        try:
            return TcpSink(port=args.imu_tcp, host=args.host)
        except ValueError as exc:
            raise UsageError("--imu-tcp", f"{exc}; another server (an emulator still running?) may hold it") from None
    if args.imu_pty:
        return PtySink()
    return None


def _build_scene(args):
    """The emulated bench for the gait flags (bridge.emulated_bench)."""
    from bridge.emulated_bench import EmulatedBench
    from twin.sim.imu import SimImuConfig
    from twin.sim.scene_config import SceneConfig, load_scene_config

    cfg = load_scene_config(args.scene_config) if args.scene_config else SceneConfig()
    gait = gait_from_args(args)
    if args.ab is None and args.gait == "default":
        gait = gait.with_(ab=cfg.ab)  # the scene file's AB, unless a gait or --ab says otherwise
    h = None if args.apex_height is None else float(args.apex_height)
    if h is not None and not h < gait.ab:
        raise ValueError(f"--apex-height must be below the grip distance AB = {gait.ab} m, got {h}")
    if args.apex_height is None and args.hee is None and args.gait == "default":
        h = DEFAULT_APEX_HEIGHT
    sink = _imu_sink(args)
    imu_cfg = SimImuConfig.ideal() if args.ideal_imu else SimImuConfig()
    try:
        bench = EmulatedBench(gait, scene_config=cfg, start_xy=args.start_xy, hand=args.hand, sink=sink,
                              imu_config=imu_cfg, seed=args.imu_seed, release_after=args.release_after,
                              truth=args.truth, gui=bool(args.gui), apex_height=h, world=args.world)
    except BaseException:
        if sink is not None:
            sink.close()
        raise
    return bench, bench, bench.description


def run(args) -> int:
    _check_args(args)
    from bridge.rtde.emulator import UrEmulator, parse_controller_version
    from bridge.rtde.script import RockwalkScriptProtocol

    version = parse_controller_version(args.controller_version)  # ValueError names the value
    scene = None
    if args.scene:
        scene, arm, desc = _build_scene(args)
        closer = scene.close  # the bench: its IMU writer and its scene
    else:
        try:
            from twin.sim.arm import Ur10Arm
        except ImportError as exc:
            print(f"rockwalk emulate-ur: twin.sim.arm.Ur10Arm is not available ({exc})")
            return 1
        q0_deg = DEFAULT_Q0_DEG if args.q0_deg is None else args.q0_deg
        arm = Ur10Arm.standalone(q0=tuple(math.radians(d) for d in q0_deg))  # headless (DIRECT)
        closer = arm.close
        desc = "bare PyBullet arm (headless)"
    try:
        emu = UrEmulator(arm, host=args.host, rtde_port=args.rtde_port, dashboard_port=args.dashboard_port,
                         script_port=args.script_port, frequency=args.rate, controller_version=version,
                         protocols=[RockwalkScriptProtocol], sender_thread=True)
    except OSError as exc:
        closer()
        if exc.errno in (errno.EADDRINUSE, errno.EADDRNOTAVAIL, errno.EACCES):
            raise _bind_error(exc, args) from None
        raise
    except BaseException:
        closer()
        raise
    if scene is not None:
        scene.attach(emu)
    v = ".".join(str(x) for x in emu.controller_version)
    print(f"emulating a UR10, controller {v}, {emu.frequency:g} Hz, kinematics: twin.model.ur10")
    print(f"  backed by {desc}")
    print(f"  programs: {', '.join(c.name for c in emu.protocol_classes)}")
    print(f"  RTDE      {args.host}:{emu.ports['rtde']}")
    print(f"  dashboard {args.host}:{emu.ports['dashboard']}")
    print(f"  script    {args.host}:{emu.ports['script']}")
    ports = {"rtde": emu.ports["rtde"], "dashboard": emu.ports["dashboard"], "script": emu.ports["script"]}
    extra = {}
    if scene is not None and scene.sink is not None:
        print(f"  IMU       {scene.sink.where} ($RWIMU, the scene's simulated BNO055"
              f"{', ideal' if args.ideal_imu else ''})")
        extra["imu_url"] = scene.sink.where
        if args.imu_tcp is not None:
            ports["imu"] = scene.sink.port
    if scene is not None and scene.hand is not None:
        print("  hand      holding the object; lets go "
              + (f"{args.release_after:g} s after the host holds the arm under servo, or on "
                 if args.release_after > 0 else "on ") + "the dashboard command `emulator release`")
    announce("emulate-ur", args.host, ports, args.ready_file, **extra)
    # this process owns the emulator: its threads (the simulation, the package sender, the connections) take
    # the interpreter from each other within SWITCH_INTERVAL (Python's default 5 ms is 2.5 periods at 500 Hz)
    from bridge.live_run import SWITCH_INTERVAL

    sys.setswitchinterval(SWITCH_INTERVAL)
    try:
        with stop_on_sigterm():
            # the ready line inside the handler's reach: a Ctrl-C right after it is a clean stop too (it came
            # before the import above, and a Ctrl-C during that import ended the process with exit 130)
            print("Ctrl-C to stop", flush=True)
            t0 = time.monotonic()
            _serve(args, emu, arm, scene, t0, t0)
    except KeyboardInterrupt:
        print("stopping", flush=True)
    finally:
        withdraw(args.ready_file)
        emu.close()
        closer()
    return 0


def _serve(args, emu, arm, scene, t0, last) -> None:
    """Until --seconds (or Ctrl-C / SIGTERM), with a status line every --status-every s."""
    while args.seconds is None or time.monotonic() - t0 < args.seconds:
        time.sleep(0.1)
        if args.status_every and time.monotonic() - last >= args.status_every:
            last = time.monotonic()
            q = " ".join(f"{math.degrees(x):7.2f}" for x in emu.actual_q)
            obj = f" phi_deg={math.degrees(arm.phi):6.2f}" if scene is not None else ""
            print(f"t={arm.time:8.2f}s clients={emu.clients} sent={emu.packages_sent} "
                  f"overruns={emu.overruns} runtime_state={emu.runtime_state} q_deg=[{q}]{obj}", flush=True)
