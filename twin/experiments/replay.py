"""Replay: the twin re-simulates a recorded run from its measured joint trajectory (`rockwalk replay`).

A run folder (a dry run, an emulated or a real live run: twin.runs.folder) holds the arm's measured joints q0..q5
once per control period. The replay builds the twin's scene (the run's own twin configuration -- config.toml
[scene], or the defaults for a run that has none -- with an optional world file on top, e.g. a calibrated one),
places the object where the run started (hand start: at rest at the commanded lean, held by the hand until it
let go; swing-up: at rest upright) and drives the simulated arm along the measured joints. The twin's joint
servo is a discrete first-order lag (twin.sim.arm: each 1 ms physics step closes dt / 10 ms of the error), and
a robot's setpoint is held over each control period, so the replay holds over period k the setpoint that
takes that servo from the measured q[k-1] to the measured q[k] exactly (drive "q", the default: on a dry run it
reproduces the rocking angle to 0.04 deg rms and the step times to 2 ms; a smooth target led by the servo's
time constant gave 0.24 deg and +10 ms, measured). Drive "target" holds the recorded setpoints target_q instead
(a twin run's own input: its replay repeats the run). Nothing decides anything: the object responds to the arm
as the twin predicts it would.

What it writes is a run folder of the twin's prediction, with the recorded run's columns where they mean the
same (t, phase, step, moving, apex_cmd_*: copied; q, target_q and tcp: the twin's arm) and

    true_*      the twin's object (as a dry run's truth columns),
    est_*       the run's own estimator (its model: the run's gait, preset and damping) on the twin's simulated
                BNO055 (the twin's IMU, with the world's differences): what the run's controller would have
                read had the world been the twin. est_psi is the heading as the controller tracks it
                (twin.estimation.heading: from the fused orientation, referenced once at the start; the
                estimator's psi_dot integrated only while the fused orientation gives none, or for a run whose
                controller had heading_source "rate").

so `rockwalk compare RUN REPLAY` compares like with like. The release time of a hand start is the run's
(config.toml release_after_s: a dry or emulated run); for a real run it is estimated from the estimated
rocking angle (the last instant before the controller's release event at which phi was still where the hand
held it).

`Follower` is the driving part on its own (the scene, the hand, the IMU and the estimator, advanced to a time
with a joint target function): the replay uses it over a recorded trajectory, a shadow twin over a live one.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from twin.config import from_dict
from twin.estimation.estimator import EstimatorConfig, RockingEstimator
from twin.estimation.heading import heading_at_sample
from twin.model.dynamics import RockingModel
from twin.model.gait import GaitConfig
from twin.model.kinematics import ConeKinematics
from twin.model.geometry import load_preset
from twin.model.ur10 import UR10, UR10E, tcp_pose
from twin.runs.folder import RunFolder, RunWriter
from twin.sim.imu import SimImu, SimImuConfig
from twin.sim.scene_config import SceneConfig
from twin.sim.world import WorldConfig, apply_world, world_from_dict

#: the controller's lag between a relocation's planned times and the arm (lookahead + 1/gain + the arm's lag, at
#: the gait defaults): the estimator is told the apex moves over [t_start - LAG, t_end + LAG]
MOVE_MARGIN = 0.041
#: how the run's controller tells its estimator that the apex moves (twin.control.controller._command): each
#: period of a move, from its start minus the lag until the period its servo target passed the move's end (that
#: call included), apex_moving(True), and no call otherwise -- the estimator leaves the moving mode by itself
#: move_settle s after the last one (twin.estimation.estimator, since main's 6b6120c). The replay calls the same
#: (MoveCalls). It used to call True on every row from the first relocation on ("sticky", what the controller did
#: before 6b6120c): the replay's estimator then never left the moving mode nor learnt its stiffness and damping,
#: while the run's did -- which biased the latency fit (27.9-34.5 ms for 20 ms injected, measured)
#: events of the run copied into the replay's folder: the controller's decisions that moved the arm
COPIED_EVENTS = ("release", "kick", "zero_velocity", "relocation", "phase", "finish", "fault")


@dataclass(frozen=True)
class ReplayConfig:
    #: the world the twin's prediction happens in, on top of the run's twin (None: the run's twin itself)
    world: WorldConfig | None = None
    imu: bool = True  # simulate the IMU and run the estimator (the est_* columns)
    seed: int | None = None  # simulated IMU seed (None: the run's)
    release_s: float | None = None  # s, the hand's release (None: the run's, or estimated)
    max_time: float | None = None  # s of the run to replay (None: all of it)
    #: "q": the measured joints (any run: the setpoint per period that makes the twin's arm pass through them);
    #: "target": the recorded servo setpoints target_q (a twin run's own arm input)
    drive: str = "q"

    def __post_init__(self):
        if self.drive not in ("q", "target"):
            raise ValueError(f"replay drive must be 'q' or 'target', got {self.drive!r}")


@dataclass
class ReplayResult:
    out: Path
    rows: int
    sim_s: float
    wall_s: float
    release_s: float | None
    summary: dict = field(default_factory=dict)


# ---- what the run says -----------------------------------------------------------------------------------------
def run_gait(run: RunFolder) -> GaitConfig:
    g = dict(run.config.get("gait", {}))
    if "goal" in g and g["goal"] is not None:
        g["goal"] = tuple(g["goal"])
    return from_dict(GaitConfig, g, where="config.toml [gait]") if g else GaitConfig()


def run_scene(run: RunFolder, gait: GaitConfig) -> SceneConfig:
    """The twin the run's controller modelled: config.toml [scene] (a dry run's), or the default scene; its AB is
    the gait's."""
    s = dict(run.config.get("scene", {}))
    s.pop("gui", None)
    cfg = from_dict(SceneConfig, s, where="config.toml [scene]") if s else SceneConfig()
    return dataclasses.replace(cfg, ab=gait.ab, gui=False)


def run_imu(run: RunFolder) -> SimImuConfig:
    d = dict(run.config.get("imu", {}))
    return from_dict(SimImuConfig, d, where="config.toml [imu]") if d else SimImuConfig()


def run_world(run: RunFolder) -> WorldConfig:
    """The world the run happened in, when it says (a dry run with --world); the twin otherwise."""
    return world_from_dict(run.config.get("world"))


def run_heading_source(run: RunFolder) -> str:
    """Where the run's controller read its heading: config.toml heading_source when the run says, else the
    controller's default (twin.control.config.ControllerConfig: "imu", the fused orientation)."""
    from twin.control.config import ControllerConfig

    ctl = run.config.get("controller")
    src = ctl.get("heading_source") if isinstance(ctl, dict) else run.config.get("heading_source")
    return str(src) if src is not None else ControllerConfig.__dataclass_fields__["heading_source"].default


def run_period(run: RunFolder) -> float:
    t = run.signals["t"]
    return float(np.median(np.diff(t))) if len(t) > 1 else 0.008


def estimate_release(run: RunFolder, tol: float = math.radians(0.3)) -> float | None:
    """The hand's release, s on the run's clock: config.toml release_after_s when the run knows it (the twin's
    hand let go then), else the last row before the controller's release event where the estimated phi was still
    within `tol` of its median while held, less the time the model's object takes to leave it by `tol` from rest
    (None: no hand start)."""
    rel = run.events_of("release")
    if "release_after_s" in run.config:
        return float(run.config["release_after_s"])
    if not rel:
        return None
    s = run.signals
    gait = run_gait(run)
    accel = rest_accel(gait, run_scene(run, gait).preset)
    return release_from_estimate(s["t"], s["est_phi"], s.get("phase", []), float(rel[0]["t"]), tol, accel=accel)[0]


def release_from_estimate(t, phi, phase, t_rel: float, tol: float = math.radians(0.3),
                          accel=None) -> tuple[float, float | None]:
    """(the hand's release, the held rocking angle) from the rows so far: the last row before the controller's
    release event at t_rel where the estimated phi was still within `tol` of its median over the hold (the rows of
    phase "hold" up to 0.2 s before t_rel); (t_rel, None) when the hold has no estimate.

    `accel`: the object's rocking acceleration |phi_ddot| at rest at an angle (a callable of phi, rad/s^2; the
    model's). Released from rest, the object leaves the held angle by tol only after sqrt(2 tol / |phi_ddot|)
    (0.1 s at 14 deg): with it, the release is placed that much before that last row."""
    t = np.asarray(t, dtype=float)
    phi = np.asarray(phi, dtype=float)
    hold = np.array([p == "hold" for p in phase], dtype=bool) & (t < t_rel - 0.2) & np.isfinite(phi)
    if not hold.any():
        return t_rel, None
    phi0 = float(np.median(phi[hold]))
    before = np.nonzero((t <= t_rel) & (np.abs(phi - phi0) <= tol))[0]
    if not len(before):
        return t_rel, phi0
    t_out = float(t[before[-1]])
    if accel is not None:
        a = abs(float(accel(phi0)))
        if a > 0.0 and math.isfinite(a):
            t_out = max(t_out - math.sqrt(2.0 * tol / a), float(t[0]))
    return t_out, phi0


def rest_accel(gait: GaitConfig, preset: str = "cad_1p04kg"):
    """|phi_ddot| at rest at an angle with the apex held at the gait's height (the model's reduced form: gravity's
    torque over the inertia), for release_from_estimate."""
    model = RockingModel(load_preset(preset), gait.ab, gait.hee)

    def accel(phi: float) -> float:
        m, _, _, dv, _ = model.reduced_terms(float(phi), gait.hee)
        return dv / m

    return accel


class Follower:
    """The twin driven by joint targets: the scene (with the world's differences), the hand of a hand start, the
    twin's simulated IMU and the run's estimator on it. `advance(t, target)` steps the physics to time t (the
    scene's clock), setting the arm's target from `target(tau)` every physics step; `row(t)` is a signals row of
    the twin's state."""

    def __init__(self, gait: GaitConfig, twin_scene: SceneConfig, twin_imu: SimImuConfig,
                 world: WorldConfig | None = None, *, q0, start_apex_xy, imu: bool = True, hand: bool | None = None,
                 arm: str = "ur10", phi0: float | None = None, heading: float | None = None,
                 heading_source: str = "imu"):
        from twin.estimation.heading import HeadingTracker
        from twin.sim.hand import Hand

        if heading_source not in ("imu", "rate"):
            raise ValueError(f"heading_source must be 'imu' or 'rate', got {heading_source!r}")
        from twin.sim.scene import Scene

        self.gait = gait
        scene_cfg, imu_cfg = apply_world(world, twin_scene, twin_imu)
        self.scene = Scene(scene_cfg)
        try:
            s = self.scene
            if phi0 is None:
                phi0 = gait.rock if gait.start == "hand" else 0.0
            heading = gait.heading if heading is None else heading
            apex0 = np.array([start_apex_xy[0], start_apex_xy[1], gait.hee + s.rim_floor_offset])
            s.reset_rest(apex0, phi0, heading, q_ref=np.asarray(q0, dtype=float))
            self.hand = None
            if (gait.start == "hand") if hand is None else hand:
                self.hand = Hand(s)
                self.hand.hold()
            self.imu = s.attach_imu(SimImu(imu_cfg)) if imu else None
        except BaseException:
            self.scene.close()
            raise
        # the run's estimator: the model the controller had (its gait and the twin's preset and damper)
        model_kin = ConeKinematics(load_preset(twin_scene.preset).geometry, gait.ab)
        self.estimator = RockingEstimator(EstimatorConfig(preset=twin_scene.preset, ab=gait.ab, hee=gait.hee,
                                                          damping=twin_scene.damping)) if imu else None
        if self.estimator is not None:
            self.estimator.held(self.hand is not None)
        self.psi = model_kin.psi_for_lean(phi0, gait.hee, heading)
        self._psi_t: float | None = None
        # the heading as the controller tracks it (twin.control.controller: the fused orientation's azimuth,
        # referenced to the start pose's psi at the first sample; psi_dot integrated only when that fails)
        self.heading = None
        if self.estimator is not None and heading_source == "imu":
            self.heading = HeadingTracker(self.estimator.r_bs)
            self.heading.reference(self.psi)
        self.est = None
        self.last_sample = None  # the twin's simulated IMU: its last sample the estimator took
        self.params = UR10 if arm == "ur10" else UR10E
        self.last_target = np.asarray(s.arm.joint_positions(), dtype=float)

    @property
    def time(self) -> float:
        return self.scene.time

    def release(self) -> None:
        """The hand lets go."""
        if self.hand is not None and self.hand.holding:
            self.hand.release()

    def released(self) -> None:
        """The controller saw the release: the estimator leaves its held mode (as the controller switches it)."""
        if self.estimator is not None:
            self.estimator.held(False)

    def apex_moving(self, moving: bool) -> None:
        if self.estimator is not None:
            self.estimator.apex_moving(moving)

    def advance(self, t_end: float, target: Callable[[float], np.ndarray]) -> None:
        """Physics steps until the scene's time reaches t_end (to the nearest step), the arm's target set from
        target(tau) before each step (tau: the step's end time)."""
        s = self.scene
        dt = s.time_step
        arm = s.arm
        n = int(round((t_end - s.time) / dt))
        for _ in range(max(n, 0)):
            q = target(s.time + dt)
            arm.set_joint_targets(q)
            self.last_target = q
            s.step()
        self._drain()

    def _drain(self) -> None:
        if self.imu is None:
            return
        while (x := self.imu.read(0.0)) is not None:
            est = self.estimator.update(x)
            if est is None:
                continue
            t_state = est.t_device if est.t_state is None else est.t_state
            z = self.estimator.last_z
            psi_m = heading_at_sample(self.heading, x.quat, float(z[1]) if z is not None else math.nan, est.phi)
            if psi_m is not None:
                self.psi = psi_m
            elif self._psi_t is not None and not est.reset:
                self.psi += est.psi_dot * (t_state - self._psi_t)
            self._psi_t = t_state
            self.est = est
            self.last_sample = x

    def row(self, t: float) -> dict:
        """The twin's columns of a signals row at the run's time t."""
        s = self.scene
        q = s.arm.joint_positions()
        row = {"t": t}
        for i in range(6):
            row[f"q{i}"] = q[i]
        for i in range(6):
            row[f"target_q{i}"] = float(self.last_target[i])
        pose = tcp_pose(np.asarray(q), self.params)
        for i, k in enumerate(("x", "y", "z", "rx", "ry", "rz")):
            row[f"tcp_{k}"] = float(pose[i])
        est = self.est
        if est is not None:
            row.update(est_phi=est.phi, est_theta=est.theta, est_psi=self.psi, est_phi_dot=est.phi_dot)
        else:
            row.update(est_phi=math.nan, est_theta=math.nan, est_psi=math.nan, est_phi_dot=math.nan)
        row.update(s.truth())
        return row

    def close(self) -> None:
        self.scene.close()

    def __enter__(self) -> "Follower":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class MoveCalls:
    """The periods at which the run's controller said apex_moving(True) (see above), from its relocation and kick
    events: `add(event)` as they come (in time order of their moves), `at(now)` for each row in turn -- True when
    the controller called apex_moving(True) in the period ending at `now`."""

    def __init__(self, lag: float = MOVE_MARGIN):
        self.lag = float(lag)
        self._moves: list[tuple[float, float]] = []  # (t_start, t_end), run's clock
        self._i = 0

    def add(self, event: dict) -> None:
        t_start = float(event.get("t_start", float(event.get("t", 0.0)) + self.lag))
        self._moves.append((t_start, t_start + float(event.get("duration", 0.8))))
        self._moves[self._i:] = sorted(self._moves[self._i:])

    def at(self, now: float) -> bool:
        if self._i >= len(self._moves):
            return False
        t_start, t_end = self._moves[self._i]
        t = now + self.lag  # the servo target's time (the controller feeds the stream `lag` ahead)
        if t < t_start - 1e-9:
            return False
        if t > t_end + 1e-12:  # the move's last period: the controller says True once more, then holds its end
            self._i += 1
        return True


def controller_lag(gait: GaitConfig, run: RunFolder | None = None) -> float:
    """The controller's stream lead (twin.control.controller: lookahead + 1 / gain + the workcell's arm lag)."""
    from twin.control.config import Workcell, stream_lead

    wc = run.config.get("workcell") if run is not None else None
    arm_lag = float(wc.get("arm_lag", Workcell().arm_lag)) if isinstance(wc, dict) else Workcell().arm_lag
    return stream_lead(gait, Workcell(arm_lag=arm_lag))


def replay(run_dir: str | Path, out: str | Path, config: ReplayConfig | None = None, *,
           progress: bool = False) -> ReplayResult:
    """Replay the run folder `run_dir` in the twin and write the prediction's run folder `out` (module doc)."""
    from twin.runs.metrics import walk_summary

    cfg = config or ReplayConfig()
    wall0 = time.perf_counter()
    run = RunFolder(run_dir)
    sig = run.signals
    if "q0" not in sig or len(sig.get("t", [])) < 3:
        raise ValueError(f"{run.path}: no measured joint trajectory (signals.csv needs t and q0..q5 rows)")
    gait = run_gait(run)
    twin_scene, twin_imu = run_scene(run, gait), run_imu(run)
    if cfg.seed is not None:
        twin_imu = dataclasses.replace(twin_imu, seed=cfg.seed)
    t_run = np.asarray(sig["t"], dtype=float)
    qs = np.column_stack([sig[f"q{i}"] for i in range(6)])
    if cfg.drive == "target":
        if "target_q0" not in sig:
            raise ValueError(f"{run.path}: no target_q columns to drive the replay with")
        setpoints = np.column_stack([sig[f"target_q{i}"] for i in range(6)])
    period = run_period(run)
    # the replay's clock: the scene's, 0 at the start; the run's first row is one period after its start
    t0 = float(t_run[0]) - period
    tau = t_run - t0
    release = cfg.release_s if cfg.release_s is not None else estimate_release(run)
    release_tau = None if release is None or gait.start != "hand" else release - t0
    start = run.events_of("start")
    if "start_xy" in run.config:
        start_xy = tuple(run.config["start_xy"])
    elif start and "apex" in start[0]:
        start_xy = tuple(start[0]["apex"][:2])
    else:
        raise ValueError(f"{run.path}: the run says nowhere where it started (no start_xy, no start event)")
    arm_kind = run.config.get("robot", {}).get("arm", "ur10") if isinstance(run.config.get("robot"), dict) else "ur10"
    calls = MoveCalls(controller_lag(gait, run))
    for e in sorted(run.events_of("relocation") + run.events_of("kick"),
                    key=lambda e: float(e.get("t_start", e["t"]))):
        calls.add(e)
    end_tau = float(tau[-1]) if cfg.max_time is None else min(float(tau[-1]), cfg.max_time - t0)
    config_dict = {"kind": "replay", "source": str(run.path), "source_kind": run.config.get("kind", ""),
                   "rate_hz": round(1.0 / period), "start_xy": list(start_xy), "gait": dataclasses.asdict(gait),
                   "scene": dataclasses.asdict(twin_scene), "imu": dataclasses.asdict(twin_imu),
                   "drive": cfg.drive, "time_offset_s": t0, "simulated_imu": cfg.imu}
    if release is not None:
        config_dict["release_after_s"] = release
    if cfg.world is not None and not cfg.world.is_twin:
        config_dict["world"] = cfg.world.to_dict()
    phase = sig.get("phase", ["walk"] * len(tau))
    step = sig.get("step", np.zeros(len(tau)))
    moving = sig.get("moving", np.zeros(len(tau)))
    apex_cmd = [sig.get(f"apex_cmd_{k}", np.full(len(tau), math.nan)) for k in "xyz"]
    bar = None
    with Follower(gait, twin_scene, twin_imu, cfg.world, q0=qs[0], start_apex_xy=start_xy, imu=cfg.imu,
                  arm=arm_kind, heading_source=run_heading_source(run)) as f:
        if cfg.drive == "q":
            # the setpoint held over each period that brings the twin's arm (a discrete first-order servo: each
            # physics step closes kp = dt / T of the error) from the measured q[k-1] to the measured q[k]
            kp = f.scene.time_step / f.scene.arm.servo_time_constant
            a = 1.0 - (1.0 - kp) ** round(period / f.scene.time_step)
            setpoints = qs.copy()
            setpoints[1:] = qs[:-1] + (qs[1:] - qs[:-1]) / a
        writer = RunWriter(out, config_dict)
        try:
            writer.event("start", 0.0 + t0, phase=str(phase[0]), q=qs[0].tolist(), source=str(run.path))
            # the run's decisions, which moved the arm the replay follows (so the replay's steps are the run's)
            for e in run.events:
                if e.get("event") in COPIED_EVENTS:
                    writer.event(e["event"], e["t"], **{k: v for k, v in e.items() if k not in ("event", "t")},
                                 copied=True)

            def target(x: float) -> np.ndarray:
                """The setpoint over the period (tau[k-1], tau[k]] that holds x: row k's."""
                j = int(np.searchsorted(tau, x - 1e-9))
                return setpoints[min(j, len(tau) - 1)]

            if progress:
                from tqdm import tqdm
                import sys

                bar = tqdm(total=len(tau), unit="row", desc="replay", file=sys.stderr, leave=False)
            released = release_tau is None
            seen = run.events_of("release")
            seen_tau = float(seen[0]["t"]) - t0 if seen else (release_tau if release_tau is not None else None)
            estimator_held = seen_tau is not None and gait.start == "hand"
            rows = 0
            for k in range(len(tau)):
                if tau[k] > end_tau + 1e-9:
                    break
                if not released and tau[k] >= release_tau - 1e-9:
                    f.advance(release_tau, target)
                    f.release()
                    released = True
                    writer.event("hand_release", release_tau + t0,
                                 source="given" if cfg.release_s is not None else "run")
                f.advance(tau[k], target)
                row = f.row(float(t_run[k]))
                row = {"t": row.pop("t"), "phase": str(phase[k]), "step": float(step[k]), "moving": float(moving[k]),
                       **row, "apex_cmd_x": float(apex_cmd[0][k]), "apex_cmd_y": float(apex_cmd[1][k]),
                       "apex_cmd_z": float(apex_cmd[2][k])}
                # the estimator's modes change after the period's samples, as the controller changes them
                if estimator_held and tau[k] >= seen_tau - 1e-9:
                    f.released()
                    estimator_held = False
                if calls.at(float(t_run[k])):
                    f.apex_moving(True)
                writer.signal(row)
                rows += 1
                if bar is not None and k % 50 == 0:
                    bar.update(50)
            writer.event("replay_end", float(t_run[min(rows, len(t_run)) - 1]), rows=rows)
            sim_s = f.time
        finally:
            if bar is not None:
                bar.close()
            writer.flush()
        summary = walk_summary(writer.path, gait)
        summary.update(kind="replay", source=str(run.path), rows=rows, sim_s=sim_s,
                       wall_s=time.perf_counter() - wall0)
        summary["real_time_factor"] = sim_s / summary["wall_s"] if summary["wall_s"] > 0 else math.nan
        writer.close(summary)
    return ReplayResult(out=Path(out), rows=rows, sim_s=sim_s, wall_s=summary["wall_s"],
                        release_s=release, summary=summary)


__all__ = ["Follower", "MoveCalls", "ReplayConfig", "ReplayResult", "controller_lag", "estimate_release", "replay",
           "run_gait", "release_from_estimate", "rest_accel", "run_heading_source", "run_imu", "run_scene", "run_world"]
