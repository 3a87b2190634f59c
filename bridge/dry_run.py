"""The dry run: the whole stack in the twin -- PyBullet scene, the simulated BNO055, the PyBullet robot backend
(the same servoj law and safety filter as the real path), the estimator and the controller -- writing a run
folder (twin.runs.folder).

The controller gets a Robot, an Imu and a Clock and nothing else. Between control periods the *world* acts, as
on the bench: the operator's hand lets go (hand start), and for tests and rehearsals faults can be injected at
given simulation times (the IMU link dies, the object is knocked, the robot protective-stops). The world runs in
the robot backend's step function, so the controller never sees it except through its sensors.

Truth (the object's pose, angles, apex and contact from the simulation) is logged beside the controller's
signals, which the summary and the plots use.
"""
from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bridge.interrupts import sigterm_as_interrupt
from bridge.preflight import check_reachable
from bridge.pybullet_backend import PyBulletRobot
from bridge.safety import SafetyConfig
from twin.control.config import ControllerConfig, Workcell
from twin.control.controller import ControllerResult, RockWalkController
from twin.model.gait import GaitConfig
from twin.robot.interfaces import CB3_PERIOD, E_SERIES_PERIOD, ImuSample
from twin.runs.folder import RunWriter
from twin.sim.hand import Hand
from twin.sim.imu import SimImu, SimImuConfig
from twin.sim.scene import Scene
from twin.sim.scene_config import SceneConfig
from twin.sim.world import WorldConfig, apply_world

RATES = {125: CB3_PERIOD, 500: E_SERIES_PERIOD}


@dataclass(frozen=True)
class Faults:
    """Faults injected into the world at simulation times (s; None: never)."""

    imu_stop: float | None = None  # the IMU's link dies: no more samples
    knock: float | None = None  # an impulse knocks the object over
    knock_impulse: float = 1.5  # N s, horizontal, along the walk's sideways direction
    protective_stop: float | None = None  # the robot protective-stops


@dataclass(frozen=True)
class DryRunConfig:
    gait: GaitConfig = field(default_factory=GaitConfig)
    rate: int = 125  # Hz: 125 (UR10 CB3) or 500 (e-Series)
    start_xy: tuple[float, float] | None = None  # world A' at the start; None: centred on the walk
    release_after: float = 1.0  # s the hand holds the object before it lets go (hand start)
    scene: SceneConfig = field(default_factory=SceneConfig)
    imu: SimImuConfig = field(default_factory=SimImuConfig)
    seed: int = 0
    max_time: float | None = None  # s of simulated time; None: from the number of steps
    faults: Faults = field(default_factory=Faults)
    predict: bool = True  # run the model's gait prediction for the summary
    #: the world the run happens in against the twin the controller models (twin.sim.world; None: the twin)
    world: WorldConfig | None = None
    #: s of simulated time the robot holds the arm before the controller starts (the IMU's samples of that time
    #: are drained, as bridge.live_run drains what came during its checks): the set-up time of the live path, when
    #: a lockstep comparison (bridge.lockstep) aligns the two
    hold_before: float = 0.0
    # the twin's scene when it differs from `scene`, the nominal object that the controller and the prediction
    # are told (robustness studies, bridge.sweep.perturbation); its ab is used as given. None: `scene`
    world_scene: SceneConfig | None = None
    #: where the controller plans its relocations (twin.control.config.ControllerConfig.planning): "inline" (the
    #: dry run's default: deterministic), or "background", the live run's worker thread
    planning: str = "inline"


class LinkFailure:
    """The IMU as the controller sees it: the scene's SceneImu, with a link that can die at `fail_at` (from then
    on nothing is delivered, as when a serial cable is pulled: the reader just stops getting lines)."""

    def __init__(self, imu, fail_at: float | None = None):
        self._imu = imu
        self.fail_at = fail_at

    def read(self, timeout: float | None = None) -> ImuSample | None:
        s = self._imu.read(timeout)
        if s is not None and self.fail_at is not None and s.t_host >= self.fail_at:
            return None
        return s

    def samples(self):
        while (s := self.read()) is not None:
            yield s

    def close(self) -> None:
        self._imu.close()


class World:
    """What happens around the controller between its periods: the hand, injected faults."""

    def __init__(self, scene: Scene, cfg: DryRunConfig, hand: Hand | None, imu: LinkFailure, video=None):
        self.scene, self.cfg, self.hand, self.imu = scene, cfg, hand, imu
        self.video = video
        self.robot: PyBulletRobot | None = None
        self.events: list[tuple[float, str]] = []
        self._knocked = False
        self._stopped = False
        if cfg.faults.imu_stop is not None:
            imu.fail_at = cfg.faults.imu_stop

    def step(self, duration: float) -> None:
        t = self.scene.time
        f = self.cfg.faults
        if self.hand is not None and self.hand.holding and t >= self.cfg.release_after:
            self.hand.release()
            self.events.append((t, "hand released"))
        if f.knock is not None and not self._knocked and t >= f.knock:
            self._knocked = True
            self._knock()
            self.events.append((t, "knocked"))
        if f.protective_stop is not None and not self._stopped and t >= f.protective_stop:
            self._stopped = True
            self.robot.trigger_protective_stop()
            self.events.append((t, "protective stop"))
        self.scene.step_for(duration)
        if self.video is not None:
            self.video.maybe_capture()

    def _knock(self) -> None:
        import pybullet as p

        s = self.scene
        v, w = p.getBaseVelocity(s.object, physicsClientId=s.client)
        h = self.cfg.gait.heading
        side = np.array([-math.sin(h), math.cos(h), 0.0])
        dv = side * self.cfg.faults.knock_impulse / s.mass
        p.resetBaseVelocity(s.object, (np.array(v) + dv).tolist(), w, physicsClientId=s.client)


class TruthLog:
    """The controller's RunLog, with the simulation's truth added to every signal row."""

    COLUMNS = Scene.TRUTH_COLUMNS

    def __init__(self, writer: RunWriter, scene: Scene, tqdm_bar=None, steps: int = 0):
        self.writer, self.scene = writer, scene
        self.bar = tqdm_bar
        self._last_step = 0

    def signal(self, row: dict) -> None:
        row.update(self.scene.truth())
        self.writer.signal(row)
        if self.bar is not None and row.get("step", 0) != self._last_step:
            self.bar.update(row["step"] - self._last_step)
            self._last_step = row["step"]

    def event(self, kind: str, t: float, **data: Any) -> None:
        self.writer.event(kind, t, **data)


def default_start(gait: GaitConfig) -> tuple[float, float]:
    """A' at the start: the gait's own (GaitConfig.start_xy), or else the walk centred in front of the robot (the
    default workcell stands the arm at y = -0.9 m, facing +y): half the expected walk behind the origin along the
    heading."""
    if gait.start_xy is not None:
        return gait.start_xy
    expected = 0.011 * gait.steps  # m: about 11 mm a step at the row-1 amplitude (the model's prediction)
    expected = min(expected, 1.1)
    return (-0.5 * expected * math.cos(gait.heading), -0.5 * expected * math.sin(gait.heading))


def twin_workcell(scene_cfg: SceneConfig) -> Workcell:
    """The twin's workcell (the arm's base on its pedestal, the cage's hole on tool0): what the dry run gives
    the controller, and a live run rehearsed on the emulated twin."""
    from twin.model.geometry import load_preset

    rod_d = load_preset(scene_cfg.preset).geometry.rod_diameter
    return Workcell(base_position=scene_cfg.arm_base_position, base_yaw=scene_cfg.arm_base_yaw,
                    tcp_offset=(0.0, 0.0, scene_cfg.cage_standoff),
                    cage_clearance=0.5 * (scene_cfg.cage_hole_diameter - rod_d), floor_height=0.0,
                    pedestal_half_size=scene_cfg.pedestal_half_size if scene_cfg.has_pedestal else None)


def twin_controller_config(gait: GaitConfig, scene_cfg: SceneConfig) -> ControllerConfig:
    """The controller's configuration in the twin: the gait, the twin's workcell, its object preset and damping."""
    return ControllerConfig(gait=gait, workcell=twin_workcell(scene_cfg), preset=scene_cfg.preset,
                            damping=scene_cfg.damping)


def twin_safety(ccfg: ControllerConfig, scene_cfg: SceneConfig) -> SafetyConfig:
    """The safety filter of the dry run: the floor plane under the arm's base, the controller's stop deceleration,
    the gait's declared speed caps."""
    gait = ccfg.gait
    return SafetyConfig(floor_z=-scene_cfg.arm_base_position[2], stop_decel=ccfg.supervisor.stop_decel,
                        speed_fraction=gait.speed_fraction, tcp_speed_max=gait.tcp_speed_max)


def _check_reachable(ccfg: ControllerConfig, scene: Scene, gait: GaitConfig, start_xy, prediction) -> None:
    check_reachable(ccfg, scene.arm.joint_positions(), gait, prediction)


@dataclass
class DryRunResult:
    out: Path
    controller: ControllerResult
    summary: dict
    wall_s: float
    sim_s: float


def run_dry(cfg: DryRunConfig, out: str | Path, *, progress: bool = True, gui: bool = False,
            video: str | Path | None = None, plots: bool = True) -> DryRunResult:
    """Run the dry run and write the run folder `out` (see the module docstring); `video`: an .mp4 or .gif
    rendered headless; `plots`: the run folder's PNGs."""
    from twin.runs.summary import summarize

    gait = cfg.gait
    if cfg.rate not in RATES:
        raise ValueError(f"--rate must be 125 (CB3) or 500 (e-Series) Hz, got {cfg.rate!r}")
    period = RATES[cfg.rate]
    nominal = dataclasses.replace(cfg.scene, ab=gait.ab, gui=gui or cfg.scene.gui)
    scene_cfg = nominal if cfg.world_scene is None else dataclasses.replace(cfg.world_scene, gui=nominal.gui)
    start_xy = cfg.start_xy if cfg.start_xy is not None else default_start(gait)
    ccfg = dataclasses.replace(twin_controller_config(gait, nominal), planning=cfg.planning)
    wall0 = time.perf_counter()
    prediction = None
    imu_cfg = dataclasses.replace(cfg.imu, seed=cfg.seed)
    # the simulated world: the twin's scene and IMU with the world's differences (the controller, the estimator
    # and the prediction keep the twin's: scene_cfg, cfg.imu)
    built_scene, built_imu = apply_world(cfg.world, scene_cfg, imu_cfg)
    with Scene(built_scene) as scene:
        phi0 = gait.rock if gait.start == "hand" else 0.0
        apex0 = np.array([start_xy[0], start_xy[1], gait.hee + scene.rim_floor_offset])
        scene.reset_rest(apex0, phi0, gait.heading)
        hand = None
        if gait.start == "hand":
            hand = Hand(scene)
            hand.hold()
        if gait.goal is not None:
            _check_reachable(ccfg, scene, gait, start_xy, None)
        if cfg.predict and gait.kind == "regulated" and gait.start == "hand":
            from twin.model.prediction import predict

            prediction = predict(gait, preset=nominal.preset, damping=nominal.damping, start_xy=start_xy)
        if gait.goal is None:
            _check_reachable(ccfg, scene, gait, start_xy, prediction)
        imu = LinkFailure(scene.attach_imu(SimImu(built_imu)))
        recorder = None
        if video is not None:
            from twin.sim.video import VideoRecorder

            recorder = VideoRecorder(scene, video)
        world = World(scene, cfg, hand, imu, recorder)
        robot = PyBulletRobot(scene.arm, period, step_fn=world.step, safety=twin_safety(ccfg, scene_cfg))
        world.robot = robot
        clock = robot.clock  # simulation time (twin.robot.clock.SimClock), the IMU's t_host clock too
        config_dict = {"kind": "dry-run", "rate_hz": cfg.rate, "seed": cfg.seed, "start_xy": list(start_xy),
                       "release_after_s": cfg.release_after, "gait": dataclasses.asdict(gait),
                       "scene": dataclasses.asdict(nominal), "imu": dataclasses.asdict(imu_cfg),
                       "faults": dataclasses.asdict(cfg.faults)}
        if cfg.world is not None and not cfg.world.is_twin:
            config_dict["world"] = cfg.world.to_dict()
        if cfg.world_scene is not None:
            config_dict["world_scene"] = dataclasses.asdict(scene_cfg)  # what the twin was built with
        writer = RunWriter(out, config_dict)
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=gait.steps, unit="step", desc="dry run", file=sys.stderr, leave=False)
        log = TruthLog(writer, scene, bar, gait.steps)
        paper = None
        if gait.kind == "paper":
            from twin.control.paper import paper_waypoints

            paper = paper_waypoints(gait, scene.kin, start_xy)
        while clock.now() < cfg.hold_before - 1e-9:  # the live path's set-up time (bridge.lockstep)
            robot.sync()
        if cfg.hold_before > 0:
            for _ in imu.samples():
                pass
        ctl = RockWalkController(robot, imu, clock, ccfg, log=log, paper_plan=paper)
        max_time = cfg.max_time if cfg.max_time is not None else cfg.release_after + 2.2 * gait.steps * 1.6 + 10
        result = ctl.result
        try:
            with sigterm_as_interrupt():
                ctl.run(max_time=max_time)
        finally:
            if bar is not None:
                bar.close()
            result = ctl.result
            sim_s = scene.time
            wall = time.perf_counter() - wall0
            writer.flush()
            summary = summarize(writer.path, result, gait, prediction=prediction, wall_s=wall, sim_s=sim_s,
                                start_xy=start_xy, preset=nominal.preset)
            if recorder is not None:
                recorder.close()
                summary["video"] = str(video)
                summary["video_frames"] = recorder.frames
            writer.close(summary)
    if plots:
        from twin.model.geometry import load_preset
        from twin.model.planner import GaitPlanner, GaitSpec
        from twin.runs.plots import plot_run

        ideal = None
        if gait.kind == "regulated" or gait.kind == "paper":
            ideal = GaitPlanner(load_preset(nominal.preset).geometry).plan(GaitSpec(
                ab=gait.ab, hee=gait.hee, rock=gait.rock, steps=gait.steps, heading=gait.heading,
                start=tuple(start_xy)))
        plot_run(out, ideal=ideal, predicted=prediction)
    return DryRunResult(out=Path(out), controller=result, summary=summary, wall_s=wall, sim_s=sim_s)


__all__ = ["DryRunConfig", "DryRunResult", "Faults", "World", "check_reachable", "default_start", "run_dry",
           "twin_controller_config", "twin_safety", "twin_workcell"]
