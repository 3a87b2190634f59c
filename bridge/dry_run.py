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
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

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


class SceneClock:
    """Simulation time (twin.robot.interfaces.Clock): the controller's clock in the twin."""

    def __init__(self, scene: Scene):
        self._scene = scene

    def now(self) -> float:
        return float(self._scene.time)

    def sleep_until(self, t: float) -> None:  # time advances only with the robot's sync()
        return None


class _SceneImuFeed:
    """The scene's simulated IMU as an Imu: samples delivered so far, oldest first; read() never waits (in
    simulation time nothing arrives between two steps). `fail_at`: from that time on nothing is delivered."""

    def __init__(self, scene: Scene):
        self._scene = scene
        self._i = 0
        self.fail_at: float | None = None

    def read(self, timeout: float | None = None) -> ImuSample | None:
        buf = self._scene.imu_samples
        if self._i < len(buf):
            s = buf[self._i]
            if self.fail_at is not None and s.t_host >= self.fail_at:
                return None
            self._i += 1
            return s
        return None

    def samples(self):
        while (s := self.read()) is not None:
            yield s

    def close(self) -> None:
        pass


class World:
    """What happens around the controller between its periods: the hand, injected faults."""

    def __init__(self, scene: Scene, cfg: DryRunConfig, hand: Hand | None, imu: _SceneImuFeed):
        self.scene, self.cfg, self.hand, self.imu = scene, cfg, hand, imu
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

    COLUMNS = ("true_phi", "true_theta", "true_psi", "true_apex_x", "true_apex_y", "true_apex_z",
               "true_centre_x", "true_centre_y", "true_contact_x", "true_contact_y")

    def __init__(self, writer: RunWriter, scene: Scene, tqdm_bar=None, steps: int = 0):
        self.writer, self.scene = writer, scene
        self.bar = tqdm_bar
        self._last_step = 0

    def signal(self, row: dict) -> None:
        from twin.sim.dissipation import rim_lowest_point

        s = self.scene
        pos, rot = s._body_pose()  # noqa: SLF001 -- the scene's body pose in the geometry frame
        from twin.model.kinematics import euler_from_rotation

        psi, theta, phi = euler_from_rotation(rot)
        apex = pos + rot @ s.kin.apex_body
        g = rim_lowest_point(pos, rot, s.geometry.rim_radius)
        row.update(true_phi=phi, true_theta=theta, true_psi=psi, true_apex_x=apex[0], true_apex_y=apex[1],
                   true_apex_z=apex[2] - s.rim_floor_offset, true_centre_x=pos[0], true_centre_y=pos[1],
                   true_contact_x=g[0], true_contact_y=g[1])
        self.writer.signal(row)
        if self.bar is not None and row.get("step", 0) != self._last_step:
            self.bar.update(row["step"] - self._last_step)
            self._last_step = row["step"]

    def event(self, kind: str, t: float, **data: Any) -> None:
        self.writer.event(kind, t, **data)


def default_start(gait: GaitConfig) -> tuple[float, float]:
    """A' at the start, so that the walk is centred in front of the robot (the default workcell stands the arm
    at y = -0.9 m, facing +y): start half the expected walk behind the origin along the heading."""
    expected = 0.011 * gait.steps  # m: about 11 mm a step at the row-1 amplitude (the model's prediction)
    expected = min(expected, 1.1)
    return (-0.5 * expected * math.cos(gait.heading), -0.5 * expected * math.sin(gait.heading))


@dataclass
class DryRunResult:
    out: Path
    controller: ControllerResult
    summary: dict
    wall_s: float
    sim_s: float


def run_dry(cfg: DryRunConfig, out: str | Path, *, progress: bool = True, gui: bool = False,
            video=None) -> DryRunResult:
    """Run the dry run and write the run folder `out` (see the module docstring)."""
    from twin.runs.summary import summarize

    gait = cfg.gait
    if cfg.rate not in RATES:
        raise ValueError(f"--rate must be 125 (CB3) or 500 (e-Series) Hz, got {cfg.rate!r}")
    period = RATES[cfg.rate]
    scene_cfg = dataclasses.replace(cfg.scene, ab=gait.ab, gui=gui or cfg.scene.gui)
    start_xy = cfg.start_xy if cfg.start_xy is not None else default_start(gait)
    workcell = Workcell(base_position=scene_cfg.arm_base_position, base_yaw=scene_cfg.arm_base_yaw,
                        tcp_offset=(0.0, 0.0, scene_cfg.cage_standoff))
    ccfg = ControllerConfig(gait=gait, workcell=dataclasses.replace(workcell, floor_height=0.0),
                            preset=scene_cfg.preset, damping=scene_cfg.damping)
    wall0 = time.perf_counter()
    prediction = None
    if cfg.predict and gait.kind == "regulated" and gait.start == "hand":
        from twin.model.prediction import predict

        prediction = predict(gait, preset=scene_cfg.preset, damping=scene_cfg.damping, start_xy=start_xy)
    with Scene(scene_cfg) as scene:
        phi0 = gait.rock if gait.start == "hand" else 0.0
        apex0 = np.array([start_xy[0], start_xy[1], gait.hee + scene.rim_floor_offset])
        scene.reset_rest(apex0, phi0, gait.heading)
        hand = None
        if gait.start == "hand":
            hand = Hand(scene)
            hand.hold()
        imu_cfg = dataclasses.replace(cfg.imu, seed=cfg.seed)
        scene.attach_imu(SimImu(imu_cfg))
        imu = _SceneImuFeed(scene)
        world = World(scene, cfg, hand, imu)
        base_z = scene_cfg.arm_base_position[2]
        robot = PyBulletRobot(scene.arm, period, step_fn=world.step, safety=SafetyConfig(floor_z=-base_z))
        world.robot = robot
        clock = SceneClock(scene)
        config_dict = {"kind": "dry-run", "rate_hz": cfg.rate, "seed": cfg.seed, "start_xy": list(start_xy),
                       "release_after_s": cfg.release_after, "gait": dataclasses.asdict(gait),
                       "scene": dataclasses.asdict(scene_cfg), "imu": dataclasses.asdict(imu_cfg),
                       "faults": dataclasses.asdict(cfg.faults)}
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
        ctl = RockWalkController(robot, imu, clock, ccfg, log=log,
                                 paper_waypoints=None if paper is None else paper.waypoints)
        if paper is not None:
            ctl.paper_sweep = paper.sweep
        max_time = cfg.max_time if cfg.max_time is not None else cfg.release_after + 2.2 * gait.steps * 1.6 + 10
        previous = signal.getsignal(signal.SIGTERM)

        def _term(signum, frame):
            raise KeyboardInterrupt

        try:
            signal.signal(signal.SIGTERM, _term)
        except ValueError:  # not in the main thread
            previous = None
        result = ctl.result
        try:
            while ctl.phase.value != "done":
                ctl.step()
                if scene.time > max_time:
                    ctl._stop(__import__("twin.control.controller", fromlist=["StopReason"]).StopReason.STALL,
                              f"the run exceeded its time limit of {max_time:.0f} s")
        except KeyboardInterrupt:
            ctl.run()  # the controller stops the arm and settles
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)
            if bar is not None:
                bar.close()
            result = ctl.result
            sim_s = scene.time
            wall = time.perf_counter() - wall0
            summary = summarize(writer.path, result, gait, prediction=prediction, wall_s=wall, sim_s=sim_s,
                                start_xy=start_xy, preset=scene_cfg.preset)
            writer.close(summary)
    return DryRunResult(out=Path(out), controller=result, summary=summary, wall_s=wall, sim_s=sim_s)


__all__ = ["DryRunConfig", "DryRunResult", "Faults", "SceneClock", "World", "run_dry"]
