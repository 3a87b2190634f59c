"""`rockwalk emulate-ur`: serve an emulated UR10 controller (RTDE, dashboard, script port) from the PyBullet arm,
or with `--scene` from the whole twin (arm + object caged at its rest pose: the object rocks when the arm moves).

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
    p.add_argument("--gui", action="store_true", help="open the PyBullet window (needs --scene and a display)")
    p.add_argument("--seconds", type=float, default=None, help="stop after this long (default: until Ctrl-C)")
    p.add_argument("--status-every", type=float, default=5.0, help="print a status line every N s (0: never)")
    p.add_argument("--ready-file", default=None, metavar="PATH", type=v.out_file(),
                   help="once listening, write PATH (atomically) with the ports as JSON; removed on exit "
                        "(`rockwalk wait-ready PATH` waits for it). A 'ready:' line is printed on stdout either way")


class _SceneStatusArm:
    """scene.arm (stepping it steps the whole scene) plus the object's rocking angle, read in the stepping
    thread right after each step (PyBullet is not read from two threads at once)."""

    def __init__(self, scene):
        self._scene = scene
        self._arm = scene.arm
        self.time_step = self._arm.time_step
        self.phi = scene.object_state().phi

    @property
    def time(self) -> float:
        return self._arm.time

    def set_joint_targets(self, q, qd_max=None) -> None:
        self._arm.set_joint_targets(q, qd_max)

    def reset_joints(self, q) -> None:
        self._arm.reset_joints(q)

    def joint_positions(self):
        return self._arm.joint_positions()

    def joint_velocities(self):
        return self._arm.joint_velocities()

    def step(self, duration: float) -> None:
        self._arm.step(duration)
        self.phi = self._scene.object_state().phi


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
        for flag, value in (("--scene-config", args.scene_config), ("--apex-height", args.apex_height)):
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


def _build_scene(args):
    from twin.sim.scene import Scene
    from twin.sim.scene_config import SceneConfig, load_scene_config

    cfg = load_scene_config(args.scene_config) if args.scene_config else SceneConfig()
    cfg = cfg.with_(gui=bool(args.gui))
    h = DEFAULT_APEX_HEIGHT if args.apex_height is None else float(args.apex_height)
    if not h < cfg.ab:
        raise ValueError(f"--apex-height must be below the grip distance AB = {cfg.ab} m, got {h}")
    scene = Scene(cfg)
    try:
        scene.reset_rest([0.0, 0.0, h + scene.rim_floor_offset], 0.0, 0.0)
    except BaseException:
        scene.close()
        raise
    desc = (f"twin scene: arm + object ({cfg.preset}, AB {cfg.ab} m, {cfg.holder}) at rest, apex {h} m high"
            f"{', GUI' if cfg.gui else ''}")
    return scene, _SceneStatusArm(scene), desc


def run(args) -> int:
    _check_args(args)
    from bridge.rtde.emulator import UrEmulator, parse_controller_version
    from bridge.rtde.script import RockwalkScriptProtocol

    version = parse_controller_version(args.controller_version)  # ValueError names the value
    scene = None
    if args.scene:
        scene, arm, desc = _build_scene(args)
        closer = scene.close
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
                         protocols=[RockwalkScriptProtocol])
    except OSError as exc:
        closer()
        if exc.errno in (errno.EADDRINUSE, errno.EADDRNOTAVAIL, errno.EACCES):
            raise _bind_error(exc, args) from None
        raise
    except BaseException:
        closer()
        raise
    v = ".".join(str(x) for x in emu.controller_version)
    print(f"emulating a UR10, controller {v}, {emu.frequency:g} Hz, kinematics: twin.model.ur10")
    print(f"  backed by {desc}")
    print(f"  programs: {', '.join(c.name for c in emu.protocol_classes)}")
    print(f"  RTDE      {args.host}:{emu.ports['rtde']}")
    print(f"  dashboard {args.host}:{emu.ports['dashboard']}")
    print(f"  script    {args.host}:{emu.ports['script']}")
    announce("emulate-ur", args.host, {"rtde": emu.ports["rtde"], "dashboard": emu.ports["dashboard"],
                                       "script": emu.ports["script"]}, args.ready_file)
    print("Ctrl-C to stop", flush=True)
    t0 = time.monotonic()
    last = t0
    try:
        with stop_on_sigterm():
            _serve(args, emu, arm, scene, t0, last)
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
