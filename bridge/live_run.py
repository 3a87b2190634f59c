"""The live run: the rock-and-walk controller on a UR10 over RTDE, reading the IMU on its serial link, in real
time -- the same controller (twin.control.controller) as the dry run (bridge.dry_run), writing the same run
folder (twin.runs.folder: config.toml, signals.csv, events.jsonl, summary.json, plots), without the truth
columns the twin adds.

    robot   bridge.rtde.backend.RtdeRobot: the project's servo program on the controller, its watchdogs, the
            safety filter (bridge.safety) configured with the gait's speed caps, which the operator must have
            allowed; robot.clock is the wall clock (time.monotonic)
    imu     bridge.serial_imu.SerialImu on any pyserial URL (a device, socket://, a pty): its samples' t_host are
            time.monotonic() arrival times, the robot's clock -- the controller compares the two
    log     twin.runs.folder.RunWriter

Before any motion (`premotion_checks`, bridge.preflight, each printed): the robot's mode, safety mode and runtime state, its
controller version and rate; the IMU's rate, calibration byte and mount; the apex reachable along the whole
planned walk (twin.control.workspace, as the dry run checks it); the arming flag for a robot not on loopback;
the gait's declared speed caps against the safety filter's (a gait that needs more is refused unless the
operator raised the filter's caps explicitly).

Hand start (the paper's): the arm first moves to the apex pose of the hand-start configuration (A' at the start
point, rocked to +rock, the tool's hole around the rod where the holding force presses it: `start_pose`), at
low speed and only once confirmed; the controller then holds it (HOLD), the person sets the object with X on
the floor and A in the cage and lets go, and the controller takes over when the IMU shows the release. If the
arm is already there (the emulated bench puts it there), nothing moves before the controller starts.

The shadow twin (`shadow`, on by default; twin.experiments.shadow) runs beside the robot in its own process,
fed the controller's rows (the measured joints) and events without waiting for it: shadow.csv in the run
folder, `shadow_off` in events.jsonl if it could not keep up, its figures in summary.json's "shadow".

With `dry_run_first` the dry run of the identical settings runs first (bridge.dry_run.run_dry, into RUN_DIR/dry-run)
and its figures are logged beside the live run's: summary.json's "dry_run", and its own folder.

Figures without truth: the live summary's displacement is the apex foot A' (from the arm's hole position, as the
controller tracks it) from the first step zero to the last one on the same side of the zigzag (so the zigzag
does not bias it), `displacement_source` says so, and the speed is over that span; amplitudes are the
estimator's. The same apex figure is computed for the dry run (`apex_displacement_m`) so the two compare like
for like.
"""
from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from bridge.preflight import LiveRunRefused, calib_fields, check_caps, premotion_checks, recovery_advice
from bridge.safety import SafetyConfig, check_address_armed, is_loopback
from twin.control.config import ControllerConfig, Workcell
from twin.model.gait import GaitConfig
from twin.robot.interfaces import RobotError

#: the arm counts as at the start pose within this (largest joint difference, rad): nothing to approach
START_TOLERANCE = 0.01
#: LiveRunConfig.relaxed_watchdogs (a rehearsal on a loaded machine): s, Hz, s
RELAXED_HOST_WATCHDOG = 0.5
RELAXED_RTDE_WATCHDOG_HZ = 2.0
RELAXED_STALE = 0.4
#: ... and the program's largest target step between two of its periods, in periods at the top joint speed (1
#: normally): an emulator that falls behind ticks in bursts and so skips commands, each skip a double step
RELAXED_STEP_PERIODS = 5
#: s, the interpreter's thread switch interval during the walk (sys.setswitchinterval; Python's default 5 ms)
SWITCH_INTERVAL = 0.0005


@dataclass(frozen=True)
class LiveRunConfig:
    gait: GaitConfig = field(default_factory=GaitConfig)
    robot: str = "127.0.0.1"  # the controller's address
    imu: str = "socket://127.0.0.1:5760"  # pyserial URL of the IMU
    armed: bool = False  # needed for a robot not on loopback
    mount: str | None = None  # mount TOML from `rockwalk calibrate-mount`
    workcell: Workcell | None = None  # default: the twin's (bridge.dry_run.twin_workcell)
    start_xy: tuple[float, float] | None = None  # A' at the start; default bridge.dry_run.default_start
    speed_fraction: float | None = None  # the safety filter's joint caps, fraction of the maxima (default 0.25)
    tcp_speed_max: float | None = None  # the safety filter's TCP cap, m/s (default 0.5)
    approach_speed: float = 0.1  # rad/s, the leading joint's speed moving to the start pose
    approach_accel: float = 0.3  # rad/s^2
    imu_check: float = 1.0  # s of IMU samples read before motion (rate, calibration)
    release_timeout: float | None = None  # s waiting for the hand to let go (default the supervisor's 120)
    imu_timeout: float | None = None  # s of IMU silence that stops the arm (default the supervisor's, SupervisorConfig.imu_timeout)
    #: a rehearsal on a loaded machine only (loopback robots only): the servo program's stale limit 0.4 s, its
    #: RTDE watchdog 2 Hz and its largest target step 5 periods' worth, the host watchdog 0.5 s -- instead of 40
    #: ms, 100 ms, one period and 50 ms, which a host (or emulator) descheduled for longer trips (the arm stops,
    #: correctly). The walk is then about the controller, not the machine's timing
    relaxed_watchdogs: bool = False
    max_time: float | None = None  # s after the start before the walk is stopped (default from the steps)
    dry_run_first: bool = False
    seed: int = 0  # the dry run's simulated IMU
    hold_grace: float = 0.5  # s: RtdeRobot keeps a held target alive while the controller plans
    rtde_port: int = 30004
    script_port: int = 30003
    rtde_timeout: float = 2.0
    #: the shadow twin beside the robot (twin.experiments.shadow: its own process, shadow.csv), switched off by
    #: itself when it falls more than shadow_lag_limit s behind the rows
    shadow: bool = True
    shadow_lag_limit: float = 1.0

    def __post_init__(self):
        for name in ("approach_speed", "approach_accel", "imu_check"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0, got {v!r}")
        if self.relaxed_watchdogs and not is_loopback(self.robot):
            raise LiveRunRefused("--relaxed-watchdogs", f"only for a rehearsal against an emulator on loopback; "
                                                        f"{self.robot} is not loopback")
        if self.approach_speed > 0.5:
            raise ValueError(f"approach_speed must be at most 0.5 rad/s (a low speed), got {self.approach_speed!r}")


@dataclass
class LiveRunResult:
    out: Path
    controller: Any  # twin.control.controller.ControllerResult
    summary: dict
    checks: dict
    link_timing: Any = None  # bridge.rtde.backend.LinkTiming of the run (host -> controller time map)


# ---- settings -----------------------------------------------------------------------------------------------
def controller_config(cfg: LiveRunConfig) -> ControllerConfig:
    from bridge.dry_run import twin_workcell
    from twin.control.config import SupervisorConfig
    from twin.sim.scene_config import SceneConfig

    scene = SceneConfig()
    workcell = cfg.workcell or twin_workcell(scene)
    sup = SupervisorConfig()
    if cfg.release_timeout is not None:
        sup = dataclasses.replace(sup, release_timeout=cfg.release_timeout)
    if cfg.imu_timeout is not None:
        sup = dataclasses.replace(sup, imu_timeout=cfg.imu_timeout)
    # a live robot's periods go on while a relocation is planned (twin.control.config.ControllerConfig.planning)
    return ControllerConfig(gait=cfg.gait, workcell=workcell, supervisor=sup, preset=scene.preset,
                            damping=scene.damping, planning="background")


def safety_config(cfg: LiveRunConfig, ccfg: ControllerConfig) -> SafetyConfig:
    """The safety filter of the live run: the floor plane of the workcell, the controller's stop deceleration,
    and the caps the operator allowed (default 0.25 of the joint maxima, 0.5 m/s); a gait declaring more is
    refused (LiveRunRefused naming the flag that raises the cap)."""
    gait, w = cfg.gait, ccfg.workcell
    base = SafetyConfig()
    frac = base.speed_fraction if cfg.speed_fraction is None else float(cfg.speed_fraction)
    tcp = base.tcp_speed_max if cfg.tcp_speed_max is None else float(cfg.tcp_speed_max)
    check_caps(gait, frac, tcp)
    # jump_policy "scale": a command that comes a period late (the host missed a package: a loaded machine) is
    # two periods ahead on the controller's time-parameterised path; it is shortened along the path to the
    # per-period cap (counted, summary.json robot_link.scaled) instead of aborting the walk. The dry run never
    # misses a period, so it never scales
    return SafetyConfig(floor_z=w.floor_height - w.base_position[2], stop_decel=ccfg.supervisor.stop_decel,
                        speed_fraction=frac, tcp_speed_max=tcp, jump_policy="scale",
                        watchdog_timeout=RELAXED_HOST_WATCHDOG if cfg.relaxed_watchdogs else
                        SafetyConfig().watchdog_timeout)


def start_pose(ccfg: ControllerConfig, start_xy, q_ref) -> np.ndarray:
    """The joints of the start configuration's apex pose: A' at `start_xy`, the apex at the gait's height,
    rocked to +rock (hand start) or at rest (swing-up), heading as the gait; the hole's centre where the holding
    force presses the rod against the ring (twin.model.statics), the hole's axis along the rod and the bar from
    the flange perpendicular to it, away from the arm's base (the twin's cage, twin.sim.holders.Cage); IK
    nearest q_ref. ValueError if unreachable."""
    from twin.model import ur10, ur10_fast
    from twin.model.geometry import load_preset
    from twin.model.kinematics import ConeKinematics
    from twin.model.statics import holding_force, ring_offset

    gait, w = ccfg.gait, ccfg.workcell
    preset = load_preset(ccfg.preset)
    kin = ConeKinematics(preset.geometry, gait.ab)
    phi0 = gait.rock if gait.start == "hand" else 0.0
    conf = kin.rest_configuration(np.array([start_xy[0], start_xy[1], gait.hee]), phi0, gait.heading)
    up = np.array([0.0, 0.0, w.floor_height])
    rod = conf.rotation @ preset.geometry.rod_direction
    f = holding_force(conf, preset.geometry.rod_direction, preset.mass.com_vec, preset.mass.mass)
    hole = conf.apex + up + ring_offset(f, rod, w.cage_clearance)
    out = hole - np.asarray(w.base_position, dtype=float)
    out[2] = 0.0
    z = out - (out @ rod) * rod
    if np.linalg.norm(z) < 1e-6:
        raise ValueError("the rod points at the arm's base: no tool orientation for the start pose")
    z /= np.linalg.norm(z)
    t_world = np.eye(4)
    t_world[:3, 0], t_world[:3, 1], t_world[:3, 2] = rod, np.cross(z, rod), z
    t_world[:3, 3] = hole - t_world[:3, :3] @ np.asarray(w.tcp_offset, dtype=float)
    t_base = np.linalg.inv(w.world_from_base()) @ t_world
    params = ur10.UR10 if w.arm == "ur10" else ur10.UR10E
    return np.asarray(ur10_fast.ik_nearest(t_base, np.asarray(q_ref, dtype=float), params), dtype=float)


# ---- the run ------------------------------------------------------------------------------------------------
def apex_displacement(events: list[dict], result) -> tuple[float, float, float]:
    """The walk of the apex foot A' as the controller tracks it (the arm's hole), free of the zigzag: from the apex
    held at the first step zero to the one held at the last step zero on the same side (waypoints 0 and j, j the
    largest even index: consecutive step zeros alternate sides). Returns (displacement, its direction, the time
    between those two zeros); (0, nan, 0) with fewer than three steps. `events` is unused (kept for callers)."""
    wp, tz = result.apex_waypoints, result.step_zero_times
    n = min(len(wp), len(tz))
    if n < 3:
        return 0.0, math.nan, 0.0
    j = (n - 1) - ((n - 1) % 2)
    d = np.asarray(wp[j][:2]) - np.asarray(wp[0][:2])
    return float(np.hypot(*d)), math.atan2(d[1], d[0]), float(tz[j] - tz[0])


class _ProgressLog:
    """The controller's RunLog: the run folder's writer, and a progress bar on steps."""

    def __init__(self, writer, bar=None, shadow=None):
        self.writer, self.bar, self.shadow = writer, bar, shadow
        self._last = 0
        self._rows = 0

    def signal(self, row: dict) -> None:
        self.writer.signal(row)
        sh = self.shadow
        if sh is not None and sh.active:
            sh.signal(row)
            self._rows += 1
            if self._rows % 25 == 0 and (off := sh.poll()) is not None:
                _shadow_off_event(self.writer, off, row["t"])
        if self.bar is not None and row.get("step", 0) != self._last:
            self.bar.update(row["step"] - self._last)
            self._last = row["step"]

    def event(self, kind: str, t: float, **data) -> None:
        self.writer.event(kind, t, **data)
        if self.shadow is not None:
            self.shadow.event(kind, t, **data)


def _start_shadow(cfg: LiveRunConfig, out: Path, start_xy):
    """The shadow twin's process (twin.experiments.shadow.ShadowFeed), spawned once the robot is connected; it
    starts its session (and shadow.csv) when the controller starts."""
    from twin.experiments.shadow import ShadowFeed

    return ShadowFeed(out / "shadow.csv", gait=cfg.gait, start_xy=start_xy, lag_limit=cfg.shadow_lag_limit)


def _shadow_ready(feed, report, timeout: float = 60.0):
    """Wait until the shadow's process has imported what it needs (a blocking wait on its queue: the RTDE
    keepalive thread runs meanwhile, nothing streams yet); None, the process ended, if it is not ready."""
    w0 = time.monotonic()
    if not feed.wait_ready(timeout):
        report(f"shadow twin: not ready after {time.monotonic() - w0:.0f} s, running without it")
        feed.close(timeout=5.0)
        return None
    report(f"shadow twin: ready (its own process, shadow.csv; it switches itself off if it falls "
           f"{feed.lag_limit:g} s behind)")
    return feed


def _shadow_off_event(writer, off: dict, t_now: float) -> None:
    """events.jsonl's `shadow_off`: at the row the shadow gave up on (or now, when it failed on none)."""
    t = off.get("t")
    t = float(t) if isinstance(t, (int, float)) and math.isfinite(t) else float(t_now)
    writer.event("shadow_off", t, **{k: v for k, v in off.items() if k != "t"})


def _events(writer) -> list:
    from twin.runs.folder import RunFolder

    try:
        writer.flush()
        return RunFolder(writer.path).events
    except (OSError, ValueError):
        return []


def connect(cfg: LiveRunConfig, ccfg: ControllerConfig, safety: SafetyConfig):
    """(RtdeRobot, SerialImu); RobotError / ImuError when either refuses (the robot is closed again)."""
    from bridge.rtde.backend import RtdeRobot
    from bridge.serial_imu import SerialImu

    gait = ccfg.gait
    script_config = None
    if cfg.relaxed_watchdogs:
        from bridge.rtde import script as rs

        def script_config(period):  # RtdeRobot knows the period once connected
            from twin.model.ur10 import UR10

            return rs.ServoScriptConfig.for_period(period, watchdog_hz=RELAXED_RTDE_WATCHDOG_HZ,
                                                   stale_limit=int(RELAXED_STALE / period),
                                                   max_step=RELAXED_STEP_PERIODS * max(UR10.qd_max) * period,
                                                   stop_decel=float(safety.stop_decel))

    robot = RtdeRobot(cfg.robot, armed=cfg.armed, safety=safety, rtde_port=cfg.rtde_port, script_port=cfg.script_port,
                      timeout=cfg.rtde_timeout, lookahead_time=gait.lookahead_time, gain=gait.servo_gain,
                      hold_grace=cfg.hold_grace, script_config=script_config)
    try:
        imu = SerialImu(cfg.imu)
    except BaseException:
        robot.close()
        raise
    return robot, imu


def run_live(cfg: LiveRunConfig, out: str | Path, *, report: Callable[[str], None] = print,
             confirm: Callable[[str], bool] | None = None, progress: bool = False, plots: bool = True,
             on_connected: Callable[[Any, Any], None] | None = None) -> LiveRunResult:
    """Check, (maybe) approach the start pose, run the controller, write the run folder `out` (see the module
    docstring). `confirm(question)` is asked before the arm moves to the start pose (None: refuse to move it);
    errors before any motion are LiveRunRefused (a ValueError), RobotError / ImuError from the connection."""
    from bridge.dry_run import DryRunConfig, default_start, run_dry
    from bridge.interrupts import sigterm_as_interrupt
    from twin.control.controller import RockWalkController
    from twin.runs.folder import RunWriter
    from twin.runs.summary import summarize

    gait = cfg.gait
    check_address_armed(cfg.robot, cfg.armed)  # NotArmed (a ValueError) before any connection
    ccfg = controller_config(cfg)
    safety = safety_config(cfg, ccfg)
    mount = None
    if cfg.mount is not None:
        from twin.estimation.mount import load_mount

        try:
            mount = load_mount(cfg.mount)
        except (ValueError, OSError) as exc:
            raise LiveRunRefused("--mount", str(exc)) from None
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise LiveRunRefused("--out", f"{out} exists and is not a folder")
    if not out.parent.exists():
        raise LiveRunRefused("--out", f"the parent folder {out.parent} does not exist")
    start_xy = tuple(cfg.start_xy) if cfg.start_xy is not None else default_start(gait)
    prediction = None
    if gait.kind == "regulated" and gait.start == "hand":
        from twin.model.prediction import predict

        prediction = predict(gait, preset=ccfg.preset, damping=ccfg.damping, start_xy=start_xy)
    dry = None
    if cfg.dry_run_first:  # before the robot's connection: the dry run would starve its keepalive (the program's
        # RTDE watchdog ends the program after 100 ms without a package); the rate is read from the controller
        from bridge.rtde.backend import period_for_version
        from bridge.rtde.client import RtdeClient

        probe = RtdeClient(cfg.robot, port=cfg.rtde_port, timeout=cfg.rtde_timeout)
        try:
            rate = int(round(1.0 / period_for_version(probe.controller_version)))
        finally:
            probe.close()
        report(f"dry run of the identical settings first (bridge.dry_run, {rate} Hz) ...")
        out.mkdir(exist_ok=True)  # the dry run's folder goes inside the live run's
        dry = run_dry(DryRunConfig(gait=gait, rate=rate, start_xy=start_xy, seed=cfg.seed), out / "dry-run",
                      progress=False, plots=plots)
        ds = dry.summary
        report(f"  dry run: {ds['steps']} steps, {ds['displacement_m']:.3f} m in {ds['duration_s']:.1f} s "
               f"({ds['speed_cm_s']:.2f} cm/s), stopped because {ds['stopped_because']}")
    robot, imu = connect(cfg, ccfg, safety)
    # the shadow's process once connected (its imports would compete with the connection on a loaded machine: a
    # servo program that took longer than rtde_timeout to start was refused, measured), ready before any motion
    shadow = None
    if cfg.shadow:
        try:
            shadow = _start_shadow(cfg, out, start_xy)
        except BaseException:
            robot.close()
            imu.close()
            raise
    if on_connected is not None:
        on_connected(robot, imu)
    writer = None
    ctl = None
    summary: dict = {}
    checks: dict = {}
    wall0 = time.monotonic()
    try:
        if shadow is not None:
            shadow = _shadow_ready(shadow, report)
        q_now = np.asarray(robot.last_state.q, dtype=float)
        try:
            q_start = start_pose(ccfg, start_xy, q_now)
        except ValueError as exc:
            raise LiveRunRefused("--start-xy", f"the start pose at {start_xy} is out of reach: {exc}") from None
        checks = premotion_checks(robot, imu, ccfg, cfg, mount, report, prediction, q_start)
        far = float(np.max(np.abs(q_start - q_now)))
        checks["start_pose_distance_rad"] = far
        if far > START_TOLERANCE:
            seconds = far / cfg.approach_speed + cfg.approach_speed / cfg.approach_accel
            what = "hand-start apex pose" if gait.start == "hand" else "start pose (object at rest in the cage)"
            question = (f"move the arm to the {what} ({math.degrees(far):.1f} deg on the leading joint, about "
                        f"{seconds:.0f} s at {cfg.approach_speed:g} rad/s)?")
            if confirm is None or not confirm(question):
                raise LiveRunRefused("--yes", f"the arm is {math.degrees(far):.1f} deg from the start pose and the "
                                              f"move to it was not confirmed (nothing moved)")
            report(f"moving to the start pose at {cfg.approach_speed:g} rad/s ...")
            robot.move_j(q_start, speed=cfg.approach_speed, accel=cfg.approach_accel)
            report("  at the start pose")
        else:
            report(f"the arm is at the start pose ({math.degrees(far):.2f} deg off): nothing to approach")
        if gait.start == "hand":
            report("HOLD: set the object with X on the floor and A in the cage, rocked to "
                   f"{math.degrees(gait.rock):.0f} deg, and let go; the controller takes over at the release "
                   f"(Ctrl-C stops the arm)")
        config_dict = {"kind": "live-run", "robot": cfg.robot, "imu": cfg.imu, "armed": cfg.armed,
                       "rate_hz": 1.0 / robot.period, "controller_version": checks.get("controller_version"),
                       "start_xy": list(start_xy), "mount": cfg.mount, "gait": dataclasses.asdict(gait),
                       "workcell": dataclasses.asdict(ccfg.workcell), "safety": dataclasses.asdict(safety),
                       "supervisor": dataclasses.asdict(ccfg.supervisor), "dry_run_first": cfg.dry_run_first,
                       "seed": cfg.seed, "hold_grace_s": cfg.hold_grace,
                       "imu_timeout_s": ccfg.supervisor.imu_timeout, "relaxed_watchdogs": cfg.relaxed_watchdogs,
                       "heading_source": ccfg.heading_source, "shadow": shadow is not None}
        writer = RunWriter(out, config_dict)
        writer.event("checks", robot.clock.now(), **checks)
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=gait.steps, unit="step", desc="live run", file=sys.stderr, leave=False)
        paper = None
        if gait.kind == "paper":
            from twin.control.paper import paper_waypoints
            from twin.model.geometry import load_preset
            from twin.model.kinematics import ConeKinematics

            paper = paper_waypoints(gait, ConeKinematics(load_preset(ccfg.preset).geometry, gait.ab), start_xy)
        imu.drain()  # what came while checking and approaching is stale
        if shadow is not None:
            shadow.start(robot.period)
        ctl = RockWalkController(robot, imu, robot.clock, ccfg, log=_ProgressLog(writer, bar, shadow), mount=mount,
                                 paper_plan=paper)
        hold = ccfg.supervisor.release_timeout if gait.start == "hand" else 0.0
        max_time = cfg.max_time if cfg.max_time is not None else hold + 2.2 * gait.steps * 1.6 + 10
        t_run = robot.clock.now()
        # the periods' threads (this loop, the RTDE reader, the IMU reader) get the interpreter from the planner's
        # thread within SWITCH_INTERVAL, not Python's default 5 ms (2.5 periods at 500 Hz)
        switch = sys.getswitchinterval()
        sys.setswitchinterval(min(switch, SWITCH_INTERVAL))
        try:
            with sigterm_as_interrupt():
                ctl.run(max_time=t_run + max_time)
        finally:
            sys.setswitchinterval(switch)
            if bar is not None:
                bar.close()
        if dry is not None:
            summary["dry_run"] = _dry_figures(dry)
    finally:
        try:
            robot.stop()
        except RobotError:  # the link is gone: the program's watchdog has stopped the arm
            pass
        finally:
            try:  # what the controller said (its text messages: the servo program's faults, watchdogs)
                controller_messages = [m.message for m in robot.client.messages()]
            except Exception:
                controller_messages = []
            robot.close()
            imu_stats = imu.stats()
            imu.close()
        if shadow is not None:  # after the arm stopped: it finishes its backlog
            shadow_summary = shadow.close()
            if writer is not None:
                if shadow.off is not None and not any(e.get("event") == "shadow_off" for e in _events(writer)):
                    _shadow_off_event(writer, shadow.off, robot.clock.now())
                summary["shadow"] = shadow_summary
        if writer is not None:
            result = ctl.result if ctl is not None else None
            writer.flush()
            if result is not None:
                s = summarize(writer.path, result, gait, prediction=prediction, wall_s=time.monotonic() - wall0,
                              sim_s=time.monotonic() - wall0, start_xy=start_xy, preset=ccfg.preset)
                s.update(_live_figures(writer.path, result, gait, start_xy))
                s["imu_link"] = {"samples": imu_stats.samples, "bad": imu_stats.bad, "dropped": imu_stats.dropped,
                                 "link_losses": imu_stats.link_losses}
                s["robot_link"] = {"hold_refreshes": robot.hold_refreshes, "watchdog_trips": robot.watchdog_trips,
                                   "scaled": robot.filter.scaled, "rejected": robot.filter.rejected,
                                   "faults_seen": list(robot.faults_seen), "timing": robot.timing.figures(),
                                   "controller_messages": controller_messages[-50:]}
                if result.stopped_because in ("robot_error",):
                    s["recover"] = recovery_advice(result.message)
                s.update(summary)
                summary = s
            writer.close(summary if summary else None)
    if plots and writer is not None:
        from twin.runs.plots import plot_run

        try:
            plot_run(out, predicted=prediction)
        except Exception as exc:  # a plot must not hide the run's outcome
            report(f"warning: plots failed: {type(exc).__name__}: {exc}")
    return LiveRunResult(out=out, controller=ctl.result if ctl is not None else None, summary=summary, checks=checks,
                         link_timing=robot.timing)


def _live_figures(path: Path, result, gait: GaitConfig, start_xy) -> dict:
    from twin.runs.folder import RunFolder

    run = RunFolder(path)
    d, direction, dt = apex_displacement(run.events, result)
    want = gait.heading if gait.goal is None else math.atan2(gait.goal[1] - start_xy[1], gait.goal[0] - start_xy[0])
    amps = np.degrees(np.array(result.amplitudes))
    late = amps[3:] if len(amps) > 3 else amps
    duration = (result.step_zero_times[-1] - result.t_release) if (result.step_zero_times and
                                                                   result.t_release is not None) else 0.0
    return {"truth": False, "displacement_m": d, "apex_displacement_m": d, "duration_s": duration,
            "displacement_source": "apex foot A' (the arm's hole, as the controller tracks it) from the first step "
                                   "zero to the last one on the same side (the zigzag's turning points), over "
                                   "`apex_span_s`",
            "apex_span_s": dt, "speed_cm_s": 100 * d / dt if dt > 0 else 0.0,
            "heading_error_deg": (math.degrees((direction - want + math.pi) % (2 * math.pi) - math.pi)
                                  if math.isfinite(direction) else math.nan),
            "amplitude_deg_mean": float(np.mean(late)) if len(late) else math.nan,
            "amplitude_deg_sd": float(np.std(late)) if len(late) else math.nan,
            "amplitude_source": "estimated (UKF)", "amplitudes_deg": [round(float(a), 3) for a in amps],
            "fell": result.stopped_because == "fall"}


def _dry_figures(dry) -> dict:
    from twin.runs.folder import RunFolder

    s = dry.summary
    run = RunFolder(dry.out)
    d, _, dt = apex_displacement(run.events, dry.controller)
    keys = ("displacement_m", "duration_s", "speed_cm_s", "steps", "fell", "stopped_because", "amplitude_deg_mean",
            "amplitude_deg_sd", "est_amplitude_deg_mean", "predicted_displacement_m")
    out = {k: s.get(k) for k in keys}
    out["apex_displacement_m"] = d
    out["apex_speed_cm_s"] = 100 * d / dt if dt > 0 else 0.0
    out["folder"] = str(dry.out)
    return out


__all__ = ["LiveRunConfig", "LiveRunRefused", "LiveRunResult", "apex_displacement", "calib_fields", "connect",
           "controller_config", "premotion_checks", "recovery_advice", "run_live", "safety_config", "start_pose"]
