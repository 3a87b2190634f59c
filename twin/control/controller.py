"""The rock-and-walk controller: one state machine, the same on the twin and on a UR10.

It talks to a Robot (sync / servo_j / stop), an Imu (read) and a Clock (now) -- twin.robot.interfaces -- and
nothing else: which backend drives the arm, it never knows. Each control period:

    state = robot.sync()                        # blocks one period (the twin steps, the UR10 sends a package)
    every new IMU sample -> estimator -> zero-velocity predictor (or the authors' threshold trigger)
    supervision (IMU silence, fall, stall, collapse, workspace)
    the phase's command -> robot.servo_j(q)     # every period, also while holding (feeds the watchdogs)

Phases: HOLD (hand start: the arm holds the apex where the person placed it, until the estimator sees the
release), SWING_UP (from rest: a kick, then regulated relocations until the amplitude is reached), WALK (a
relocation at every zero that ends a step), FINISH / ABORT (stop the arm, keep the link alive while it ramps
down, log why), DONE.

Relocation (twin.model.gait): at the predicted zero that ends a step, the tool is turned rigidly about the
vertical through the contact G by the relocation angle (path "arc"; "chord": the straight line to the same end
pose), minimum-jerk over move.duration, starting move.timing after the zero. The contact is the model's, from
the commanded apex, the estimated rocking angle at the zero and the tracked heading psi (psi0 from the start
pose, then the estimator's psi_dot integrated). Each period the servo target is the move's pose `lag` ahead
(lag = lookahead_time + 1/gain, the servoj law's lag: twin.robot.servo_model), so the arm moves on time.
Zeros are taken strictly alternating in side (the counter-roll during a move makes a turning point on the near
side: it is not the end of a step).

Supervision stops the walk and holds the apex (the arm decelerates and stays): fall (tilt or rocking angle
outside the safe range, or the estimator re-initialised mid-walk), stall (no zero within
`stall_periods` free-rocking periods), collapse (amplitude below `collapse_fraction` of the commanded one at two
zeros in a row), workspace (the next relocation unreachable), IMU silent for `imu_timeout`, and any RobotError
or ImuError. Ctrl-C (KeyboardInterrupt) stops the arm the same way.

Imports model/, estimation/ and robot/ only.
"""
from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass, field
from typing import Any, Protocol, Sequence

import numpy as np

from twin.control.config import ControllerConfig
from twin.estimation.estimator import EstimatorConfig, RockingEstimate, RockingEstimator
from twin.estimation.mount import MountConfig
from twin.estimation.zero_velocity import (ThresholdConfig, ThresholdTrigger, ZeroVelocityConfig, ZeroVelocityEvent,
                                           ZeroVelocityPredictor)
from twin.model import ur10
from twin.model.dynamics import RockingModel, minimum_jerk
from twin.model.gait import (AmplitudeRegulator, StepMap, Steering, forward_sense, lean_direction, mean_direction,
                             rotate_about)
from twin.model.geometry import load_preset
from twin.model.prediction import fit_step_map
from twin.robot.interfaces import Clock, Imu, ImuSample, Robot, RobotError, RobotState


class Phase(enum.Enum):
    HOLD = "hold"
    SWING_UP = "swing-up"
    WALK = "walk"
    FINISH = "finish"
    ABORT = "abort"
    DONE = "done"


class StopReason(str, enum.Enum):
    STEPS = "steps"
    GOAL = "goal"
    FALL = "fall"
    STALL = "stall"
    COLLAPSE = "collapse"
    WORKSPACE = "workspace"
    IMU_SILENT = "imu_silent"
    IMU_ERROR = "imu_error"
    ROBOT_ERROR = "robot_error"
    RELEASE_TIMEOUT = "release_timeout"
    SWING_UP_FAILED = "swing_up_failed"
    INTERRUPTED = "interrupted"


FAULTS = {StopReason.FALL, StopReason.STALL, StopReason.COLLAPSE, StopReason.WORKSPACE, StopReason.IMU_SILENT,
          StopReason.IMU_ERROR, StopReason.ROBOT_ERROR, StopReason.RELEASE_TIMEOUT, StopReason.SWING_UP_FAILED,
          StopReason.INTERRUPTED}


class RunLog(Protocol):
    """Where the controller writes (twin.runs.RunWriter; or nothing)."""

    def signal(self, row: dict) -> None: ...

    def event(self, kind: str, t: float, **data: Any) -> None: ...


class _NullLog:
    def signal(self, row: dict) -> None:
        pass

    def event(self, kind: str, t: float, **data: Any) -> None:
        pass


@dataclass
class Relocation:
    """One apex move: the tool turned about the vertical through `pivot` (base frame) by `angle`."""

    index: int  # the step it ends (1-based count of steps done)
    t_zero: float  # host time of the zero it is aimed at
    t_start: float
    duration: float
    angle: float  # rad about +z
    delta: float  # rad, the regulated magnitude (without the turn)
    turn: float  # rad
    pivot: np.ndarray  # (2,) base frame
    tool_start: np.ndarray  # 4x4 base frame
    path: str
    tool_yaw: float  # rad, how much the tool's orientation turns (the steering turn)
    tcp: np.ndarray  # (3,) the apex in tool0's frame
    amplitude: float  # |phi| at the zero, rad
    apex_start_world: np.ndarray
    apex_end_world: np.ndarray

    def tool_at(self, t: float) -> np.ndarray:
        s = minimum_jerk((t - self.t_start) / self.duration)[0]
        return _tool_along(self.tool_start, self.pivot, self.angle, s, self.path, self.tool_yaw, self.tcp)

    @property
    def t_end(self) -> float:
        return self.t_start + self.duration


def _tool_along(tool: np.ndarray, pivot, angle: float, s: float, path: str, tool_yaw: float,
                tcp: np.ndarray) -> np.ndarray:
    """The tool pose a fraction s of the way through a relocation: the apex (the tool point `tcp`) turned about
    the vertical through `pivot` by s * angle (or a fraction s along the straight chord to the same end), the
    tool's orientation turned about the vertical by s * tool_yaw only. The cage does not need to turn with the
    object's alternating yaw (the rod turns a few degrees in the hole, which its clearance allows), and keeping
    the orientation keeps the wrists slow: a full-angle yaw would ask a wrist for 1.9 angle / duration rad/s."""
    a = angle * s
    apex = tool[:3, :3] @ tcp + tool[:3, 3]
    if path == "arc":
        p = rotate_about(apex, pivot, a)
    else:
        end = rotate_about(apex, pivot, angle)
        p = apex + s * (end - apex)
    y = tool_yaw * s
    c, sn = math.cos(y), math.sin(y)
    rot = np.array([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]]) @ tool[:3, :3]
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = p - rot @ tcp
    return out


@dataclass
class ControllerResult:
    stopped_because: str = ""
    fault: bool = False
    message: str = ""
    steps: int = 0  # zeros that ended a step while walking
    swing_up_steps: int = 0
    t_release: float | None = None  # host time the walk began (release / swing-up start)
    t_end: float | None = None
    amplitudes: list[float] = field(default_factory=list)  # rad, |phi| at each step-ending zero
    relocations: list[dict] = field(default_factory=list)
    apex_waypoints: list[list[float]] = field(default_factory=list)  # world apex held during each step
    contacts: list[list[float]] = field(default_factory=list)  # world contact estimate at each zero
    cost_per_period_s: list[float] = field(default_factory=list)
    estimator_stats: Any = None  # twin.estimation.estimator.EstimatorStats (live counters)


class RockWalkController:
    """See the module docstring. `run()` until done; `step()` is one control period (for lockstep tests)."""

    def __init__(self, robot: Robot, imu: Imu, clock: Clock, config: ControllerConfig | None = None, *,
                 log: RunLog | None = None, mount: MountConfig | None = None,
                 estimator_config: EstimatorConfig | None = None, zero_velocity: ZeroVelocityConfig | None = None,
                 step_map: StepMap | None = None, paper_waypoints: Sequence[Sequence[float]] | None = None):
        self.config = cfg = config or ControllerConfig()
        gait = cfg.gait
        self.robot, self.imu, self.clock = robot, imu, clock
        self.log = log or _NullLog()
        self.params = ur10.UR10 if cfg.workcell.arm == "ur10" else ur10.UR10E
        self.model = RockingModel(load_preset(cfg.preset), gait.ab, gait.hee, damping=cfg.damping)
        self.kin = self.model.kin
        est_cfg = estimator_config or EstimatorConfig(preset=cfg.preset, ab=gait.ab, hee=gait.hee,
                                                      damping=cfg.damping)
        if abs(est_cfg.ab - gait.ab) > 1e-9 or abs(est_cfg.hee - gait.hee) > 1e-9:
            raise ValueError("the estimator's ab/hee must be the gait's")
        self.estimator = RockingEstimator(est_cfg, mount, model=self.model)
        zv = zero_velocity or ZeroVelocityConfig()
        lead = max(zv.lead, -gait.move.timing + 0.03)
        if lead != zv.lead:
            import dataclasses

            zv = dataclasses.replace(zv, lead=lead)
        self.predictor = ZeroVelocityPredictor(self.estimator.table, zv)
        self.threshold = ThresholdTrigger(ThresholdConfig()) if gait.trigger == "threshold" else None
        self.step_map = step_map if step_map is not None else (
            fit_step_map(self.model, gait) if gait.kind == "regulated" else None)
        self.regulator = AmplitudeRegulator(gait.rock, self.step_map, gait.regulator) if self.step_map else None
        self.steering = Steering(gait)
        self.paper_waypoints = None if paper_waypoints is None else np.asarray(paper_waypoints, dtype=float)
        if gait.kind == "paper" and self.paper_waypoints is None:
            raise ValueError("the paper gait needs its apex waypoints (twin.control.paper.paper_waypoints)")
        self.lag = gait.lookahead_time + 1.0 / gait.servo_gain
        #: the backend's joint speed caps (StreamingRobot backends publish theirs: the safety filter's); the
        #: relocations are timed to stay within `speed_margin` of them
        self.joint_speed_caps = tuple(getattr(robot, "joint_speed_caps", None) or
                                      tuple(0.25 * v for v in self.params.qd_max))
        self.speed_margin = 0.85
        self.period_free = self.model.linearised_period()
        self.theta_eq = self.model.equilibrium_tilt()
        w = cfg.workcell
        self.t_wb = w.world_from_base()
        self.t_bw = np.linalg.inv(self.t_wb)
        self.tcp = np.array(w.tcp_offset, dtype=float)
        # run state
        self.phase = Phase.HOLD if gait.start == "hand" else Phase.SWING_UP
        self.result = ControllerResult()
        self.result.estimator_stats = self.estimator.stats
        self.state: RobotState | None = None
        self.q_hold: np.ndarray | None = None
        self.tool_hold: np.ndarray | None = None
        self.move: Relocation | None = None
        self.move_start: float | None = None  # the last finished relocation
        self.move_end: float | None = None
        self.est: RockingEstimate | None = None
        self.psi = 0.0  # tracked heading, rad
        self._psi_t: float | None = None
        self.last_sample_host: float | None = None
        self.t_begin: float | None = None
        self.t_last_zero: float | None = None
        self.last_zero_side = 0.0
        self.low_amplitude = 0
        self.leans: list[float] = []
        self.steps = 0
        self.swing_up_zeros = 0
        self.swing_up_kicked = False
        self._stop_at: float | None = None
        self._stopped = False
        self.zero_events = 0

    # ---- frames --------------------------------------------------------------------------------------------
    def apex_world(self, tool_base: np.ndarray) -> np.ndarray:
        p = tool_base[:3, :3] @ self.tcp + tool_base[:3, 3]
        return self.t_wb[:3, :3] @ p + self.t_wb[:3, 3]

    def _world_to_base_xy(self, p_world) -> np.ndarray:
        p = np.array([p_world[0], p_world[1], 0.0])
        return (self.t_bw[:3, :3] @ p + self.t_bw[:3, 3])[:2]

    def apex_height(self) -> float:
        return float(self.apex_world(self.tool_hold)[2] - self.config.workcell.floor_height)

    # ---- the loop ------------------------------------------------------------------------------------------
    def run(self) -> ControllerResult:
        try:
            while self.phase is not Phase.DONE:
                self.step()
        except KeyboardInterrupt:
            self._stop(StopReason.INTERRUPTED, "interrupted (Ctrl-C / SIGTERM): the arm was stopped")
            try:
                while self.phase is not Phase.DONE:
                    self.step()
            except KeyboardInterrupt:
                self.phase = Phase.DONE
        return self.result

    def step(self) -> None:
        try:
            state = self.robot.sync()
        except RobotError as exc:
            self._robot_failed(exc)
            return
        t0 = time.perf_counter()
        self.state = state
        now = self.clock.now()
        if self.q_hold is None:
            self._begin(state, now)
        if self.phase in (Phase.FINISH, Phase.ABORT):
            self._settle(now)
            self._log(now)
            self.result.cost_per_period_s.append(time.perf_counter() - t0)
            return
        try:
            self._drain_imu(now)
        except RobotError as exc:
            self._robot_failed(exc)
            return
        except Exception as exc:  # an ImuError from the reader: the sensor link is gone
            if type(exc).__name__.startswith("Imu") or isinstance(exc, (OSError, ConnectionError)):
                self._stop(StopReason.IMU_ERROR, f"IMU failure: {exc}")
                self._settle(now)
                self._log(now)
                return
            raise
        if self.phase not in (Phase.FINISH, Phase.ABORT):
            self._supervise(now)
        q = None
        if self.phase not in (Phase.FINISH, Phase.ABORT):
            q = self._command(now)
        if q is not None:
            try:
                self.robot.servo_j(q, lookahead_time=self.config.gait.lookahead_time,
                                   gain=self.config.gait.servo_gain)
            except RobotError as exc:
                self._robot_failed(exc)
                return
        else:
            self._settle(now)
        self._log(now)
        self.result.cost_per_period_s.append(time.perf_counter() - t0)

    def _begin(self, state: RobotState, now: float) -> None:
        self.q_hold = np.asarray(state.q, dtype=float)
        self.tool_hold = ur10.fk(self.q_hold, self.params)
        gait = self.config.gait
        h = self.apex_height()
        self.t_begin = now
        if abs(h - gait.hee) > 0.02:
            self.log.event("warning", now, message=f"apex height {h:.3f} m differs from the gait's hee "
                                                   f"{gait.hee:.3f} m")
        phi0 = gait.rock if gait.start == "hand" else 0.0
        self.psi = self.kin.psi_for_lean(phi0, gait.hee, gait.heading)
        self.estimator.held(self.phase is Phase.HOLD)
        self.log.event("start", now, phase=self.phase.value, q=self.q_hold.tolist(),
                       apex=self.apex_world(self.tool_hold).tolist(), psi=self.psi,
                       step_map=None if self.step_map is None else vars(self.step_map))

    # ---- IMU -----------------------------------------------------------------------------------------------
    def _drain_imu(self, now: float) -> None:
        while True:
            s = self.imu.read(timeout=0.0)
            if s is None:
                return
            self._on_sample(s, now)

    def _on_sample(self, s: ImuSample, now: float) -> None:
        self.last_sample_host = float(s.t_host)
        est = self.estimator.update(s)
        ev = None
        if self.threshold is not None:
            ev = self.threshold.update(s)
        if est is None:
            if ev is not None:
                self._on_zero(ev, now)
            return
        t_state = est.t_device if est.t_state is None else est.t_state
        if self._psi_t is not None and not est.reset:
            self.psi += est.psi_dot * (t_state - self._psi_t)
        self._psi_t = t_state
        self.est = est
        if est.reset and self.phase is Phase.WALK:
            self._stop(StopReason.FALL, "the estimator re-initialised while walking (the motion left its model)")
            return
        zp = self.predictor.update(est)
        if self.threshold is None:
            ev = zp
        if ev is not None:
            self._on_zero(ev, now)

    # ---- supervision ---------------------------------------------------------------------------------------
    def _supervise(self, now: float) -> None:
        sup = self.config.supervisor
        if self.last_sample_host is None:
            if now - self.t_begin > sup.imu_timeout + 0.5:  # nothing ever came
                self._stop(StopReason.IMU_SILENT, f"no IMU sample within {sup.imu_timeout + 0.5:.2f} s of the start")
            return
        if now - self.last_sample_host > sup.imu_timeout:
            self._stop(StopReason.IMU_SILENT, f"IMU silent for {now - self.last_sample_host:.3f} s "
                                              f"(limit {sup.imu_timeout} s)")
            return
        est = self.est
        if est is None:
            return
        if self.phase in (Phase.WALK, Phase.SWING_UP) and not self._moving(now - sup.after_move):
            # not during a relocation (and `after_move` after it): the fused orientation the estimator reads is
            # off by the apex's acceleration then (the BNO055 takes it for tilt), and the fixed-apex model too
            if abs(est.theta - self.theta_eq) > sup.tilt_margin or abs(est.phi) > sup.phi_max:
                self._stop(StopReason.FALL, f"the object left the safe range: theta {math.degrees(est.theta):.1f}"
                                            f" deg (equilibrium {math.degrees(self.theta_eq):.1f}), phi "
                                            f"{math.degrees(est.phi):.1f} deg")
                return
        if self.phase is Phase.WALK and self.t_last_zero is not None:
            if now - self.t_last_zero > sup.stall_periods * self.period_free and not self._moving(now):
                self._stop(StopReason.STALL, f"no zero for {now - self.t_last_zero:.2f} s "
                                             f"({sup.stall_periods} free periods)")
                return
        if self.phase is Phase.HOLD and now - self.t_begin > sup.release_timeout:
            self._stop(StopReason.RELEASE_TIMEOUT, f"no release within {sup.release_timeout} s")

    def _moving(self, now: float) -> bool:
        """A relocation runs at `now` (its end as the arm executes it: the servo lag after the commands)."""
        if self.move is not None:
            return now >= self.move.t_start and now <= self.move.t_end + self.lag
        return self.move_end is not None and self.move_start <= now <= self.move_end + self.lag

    # ---- zeros and relocations -----------------------------------------------------------------------------
    def _on_zero(self, ev: ZeroVelocityEvent, now: float) -> None:
        self.zero_events += 1
        est = self.est
        phi = ev.phi_at_zero if math.isfinite(ev.phi_at_zero) else (est.phi if est is not None else math.nan)
        if not math.isfinite(phi):
            return
        side = 1.0 if phi > 0 else -1.0
        if self.phase is Phase.HOLD:
            return
        if self.phase is Phase.SWING_UP and not self.swing_up_kicked:
            return
        if side == self.last_zero_side or self._moving(ev.t_zero_host):
            self.log.event("zero_ignored", now, t_zero=ev.t_zero_host, phi=phi, why="same side" if side ==
                           self.last_zero_side else "during a relocation")
            return
        self.last_zero_side = side
        self.t_last_zero = ev.t_zero_host
        amp = abs(phi)
        gait, sup = self.config.gait, self.config.supervisor
        apex_w = self.apex_world(self.tool_hold)
        psi_zero = self.psi + (est.psi_dot * (ev.t_zero_host - now) if est is not None else 0.0)
        conf = self.kin.configuration(np.array([apex_w[0], apex_w[1], gait.hee]), psi_zero, phi)
        contact_w = np.array([conf.contact[0], conf.contact[1], self.config.workcell.floor_height])
        self.leans.append(lean_direction(contact_w, apex_w))
        self.log.event("zero_velocity", now, t_zero=ev.t_zero_host, phi=phi, amplitude=amp, trigger=ev.kind,
                       late=ev.late, phase=self.phase.value, contact=contact_w.tolist(), psi=psi_zero)
        if self.phase is Phase.SWING_UP:
            self.swing_up_zeros += 1
            if amp >= 0.8 * gait.rock:
                self.phase = Phase.WALK
                self.result.swing_up_steps = self.swing_up_zeros
                self.log.event("phase", now, phase=self.phase.value, why=f"amplitude {math.degrees(amp):.1f} deg")
            elif self.swing_up_zeros > self.config.swing_up.max_rocks:
                self._stop(StopReason.SWING_UP_FAILED, f"swing-up did not reach 80 % of the amplitude in "
                                                       f"{self.config.swing_up.max_rocks} rocks")
                return
        else:
            self.steps += 1
            self.result.steps = self.steps
            self.result.amplitudes.append(amp)
            self.result.apex_waypoints.append(apex_w.tolist())
            self.result.contacts.append(contact_w.tolist())
            if amp < sup.collapse_fraction * gait.rock:
                self.low_amplitude += 1
                if self.low_amplitude >= 2:
                    self._stop(StopReason.COLLAPSE, f"the amplitude collapsed to {math.degrees(amp):.1f} deg")
                    return
            else:
                self.low_amplitude = 0
            if self.steps >= gait.steps and gait.goal is None:
                self._stop(StopReason.STEPS, f"{self.steps} steps done")
                return
        # the relocation
        pair_end = self.steps > 0 and self.steps % 2 == 0 and self.phase is Phase.WALK
        turn = 0.0
        foot = apex_w[:2]
        if pair_end and len(self.leans) >= 2:
            if gait.goal is not None:
                pairs = self.result.apex_waypoints
                pair_len = (float(np.linalg.norm(np.asarray(pairs[-1][:2]) - np.asarray(pairs[-3][:2])))
                            if len(pairs) >= 3 else 0.0)
                if self.steering.arrived(foot, pair_len):
                    self._stop(StopReason.GOAL, f"at the goal: A' {np.round(foot, 3).tolist()} m")
                    return
            turn = self.steering.turn(foot, mean_direction(self.leans[-1], self.leans[-2]))
        if gait.kind == "paper":
            k = self.steps  # waypoint k is the apex after the k-th relocation
            if k >= len(self.paper_waypoints):
                self._stop(StopReason.STEPS, "the paper gait's waypoints are done")
                return
            target = self.paper_waypoints[k]
            prev = self.paper_waypoints[k - 1] if k >= 1 else apex_w
            sense = forward_sense(self.kin, phi, gait.hee)
            delta = float(self._paper_sweep)
            angle = sense * delta
            move = self._relocation_to(target, prev, angle, ev, amp, delta, 0.0, contact_w)
        else:
            delta = self.regulator.relocation(amp)
            angle = forward_sense(self.kin, phi, gait.hee) * delta + turn
            move = self._relocation(contact_w, angle, ev, amp, delta, turn)
        if move is None:
            return
        self.move = move
        self.result.relocations.append({"index": move.index, "t_zero": move.t_zero, "t_start": move.t_start,
                                        "angle": move.angle, "delta": move.delta, "turn": move.turn,
                                        "amplitude": move.amplitude, "apex_start": move.apex_start_world.tolist(),
                                        "apex_end": move.apex_end_world.tolist(),
                                        "contact": contact_w.tolist()})
        self.log.event("relocation", now, **self.result.relocations[-1])

    @property
    def _paper_sweep(self) -> float:
        return getattr(self, "paper_sweep", 0.0)

    def _relocation(self, contact_w, angle, ev, amp, delta, turn) -> Relocation | None:
        gait = self.config.gait
        t_start = max(ev.t_zero_host + gait.move.timing, self.clock.now())
        pivot = self._world_to_base_xy(contact_w)
        move = Relocation(index=self.steps, t_zero=ev.t_zero_host, t_start=t_start, duration=gait.move.duration,
                          angle=angle, delta=delta, turn=turn, pivot=pivot, tool_start=self.tool_hold.copy(),
                          path=gait.move.path, tool_yaw=turn, tcp=self.tcp, amplitude=amp, apex_start_world=self.apex_world(self.tool_hold),
                          apex_end_world=np.zeros(3))
        return self._checked(move)

    def _relocation_to(self, target_w, prev_w, angle, ev, amp, delta, turn, contact_w) -> Relocation | None:
        """The paper gait: a straight move of the apex to a fixed waypoint, the tool yawed by `angle`."""
        gait = self.config.gait
        t_start = max(ev.t_zero_host + gait.move.timing, self.clock.now())
        # pick the pivot so that turning the current apex by `angle` about it lands on the waypoint
        a0 = self.apex_world(self.tool_hold)[:2]
        b = np.asarray(target_w, dtype=float)[:2]
        c, s = math.cos(angle), math.sin(angle)
        # solve (I - R) p = b - R a0 for the pivot p (exists for angle != 0)
        m = np.array([[1 - c, s], [-s, 1 - c]])
        pivot_w = np.linalg.solve(m, b - np.array([c * a0[0] - s * a0[1], s * a0[0] + c * a0[1]])) \
            if abs(angle) > 1e-9 else a0
        move = Relocation(index=self.steps, t_zero=ev.t_zero_host, t_start=t_start, duration=gait.move.duration,
                          angle=angle, delta=delta, turn=turn, pivot=self._world_to_base_xy(pivot_w),
                          tool_start=self.tool_hold.copy(), path="chord", tool_yaw=0.0, tcp=self.tcp, amplitude=amp,
                          apex_start_world=self.apex_world(self.tool_hold), apex_end_world=np.zeros(3))
        return self._checked(move)

    def _checked(self, move: Relocation) -> Relocation | None:
        """IK along the whole move, the reach limit, and the duration: stretched (never shortened) so that no
        joint exceeds `speed_margin` of the backend's speed caps at the minimum-jerk profile's peak (1.875 x the
        mean path speed). None (and a WORKSPACE stop) when the move cannot be made."""
        q = self.q_hold
        shoulder = np.array([0.0, 0.0, self.params.d1])
        reach = self.config.workcell.reach
        qs = []
        n = 16
        for s in np.linspace(0.0, 1.0, n + 1):
            tool = _tool_along(move.tool_start, move.pivot, move.angle, float(s), move.path, move.tool_yaw, self.tcp)
            if np.linalg.norm(tool[:3, 3] - shoulder) > reach:
                self._stop(StopReason.WORKSPACE, f"the next relocation leaves the reach ({reach} m) of the arm "
                                                 f"at {np.round(self.apex_world(tool), 3).tolist()} m")
                return None
            try:
                q = ur10.ik_nearest(tool, q, self.params)
            except ValueError as exc:
                self._stop(StopReason.WORKSPACE, f"the next relocation is unreachable: {exc}")
                return None
            qs.append(q)
        qs = np.array(qs)
        if np.max(np.abs(np.diff(qs, axis=0))) > math.pi / 4:
            self._stop(StopReason.WORKSPACE, "the next relocation needs an IK branch flip")
            return None
        dq_ds = np.max(np.abs(np.diff(qs, axis=0)), axis=0) * n  # rad per unit of s, per joint
        caps = np.asarray(self.joint_speed_caps, dtype=float) * self.speed_margin
        needed = float(np.max(1.875 * dq_ds / caps))
        if needed > move.duration:
            self.log.event("move_stretched", self.clock.now(), duration=needed, asked=move.duration)
            move.duration = needed
        end = _tool_along(move.tool_start, move.pivot, move.angle, 1.0, move.path, move.tool_yaw, self.tcp)
        move.apex_end_world = self.apex_world(end)
        return move

    # ---- commands ------------------------------------------------------------------------------------------
    def _command(self, now: float) -> np.ndarray | None:
        gait, sup = self.config.gait, self.config.supervisor
        if self.phase is Phase.HOLD:
            est = self.est
            if est is not None and now - self.t_begin > 0.3 and abs(est.phi_dot) > sup.release_speed:
                self.phase = Phase.WALK
                self.estimator.held(False)
                self.result.t_release = now
                self.t_last_zero = now
                self.last_zero_side = 1.0 if est.phi > 0 else -1.0
                self.log.event("release", now, phi=est.phi, phi_dot=est.phi_dot)
                self.log.event("phase", now, phase=self.phase.value, why="released")
            return self.q_hold
        if self.phase is Phase.SWING_UP and not self.swing_up_kicked:
            if now - self.t_begin >= self.config.swing_up.rest and self.est is not None:
                self._kick(now)
            return self.q_hold
        move = self.move
        if move is None:
            return self.q_hold
        t = now + self.lag
        if t < move.t_start:
            return self.q_hold
        tool = move.tool_at(t)
        try:
            q = ur10.ik_nearest(tool, self.q_hold if self._q_cmd is None else self._q_cmd, self.params)
        except ValueError as exc:
            self._stop(StopReason.WORKSPACE, f"IK failed during a relocation: {exc}")
            return None
        self._q_cmd = q
        moving = t <= move.t_end
        self.estimator.apex_moving(now <= move.t_end + self.lag)
        if not moving:  # the move is over: hold its end
            self.move_start, self.move_end = move.t_start, move.t_end
            self.tool_hold = move.tool_at(move.t_end)
            self.q_hold = q
            self.move = None
            self._q_cmd = None
            self.estimator.apex_moving(False)
        return q

    _q_cmd: np.ndarray | None = None

    def _kick(self, now: float) -> None:
        gait = self.config.gait
        self.swing_up_kicked = True
        self.result.t_release = now
        apex_w = self.apex_world(self.tool_hold)
        conf = self.kin.configuration(np.array([apex_w[0], apex_w[1], gait.hee]), self.psi, 0.0)
        contact_w = np.array([conf.contact[0], conf.contact[1], self.config.workcell.floor_height])
        angle = forward_sense(self.kin, -1e-3, gait.hee) * self.config.swing_up.kick
        ev = ZeroVelocityEvent("kick", now, now, 0.0, 0)
        move = self._relocation(contact_w, angle, ev, 0.0, abs(angle), 0.0)
        if move is not None:
            self.move = move
            self.t_last_zero = now
            self.log.event("kick", now, angle=angle, contact=contact_w.tolist())

    # ---- stopping ------------------------------------------------------------------------------------------
    def _stop(self, why: StopReason, message: str) -> None:
        if self.phase in (Phase.FINISH, Phase.ABORT, Phase.DONE):
            return
        now = self.clock.now()
        fault = why in FAULTS
        self.phase = Phase.ABORT if fault else Phase.FINISH
        self.result.stopped_because = why.value
        self.result.fault = fault
        self.result.message = message
        self.result.t_end = now
        self._stop_at = now
        self.log.event("fault" if fault else "finish", now, why=why.value, message=message)
        if fault:
            self._stop_arm()

    def _stop_arm(self) -> None:
        if self._stopped:
            return
        self._stopped = True
        try:
            self.robot.stop()
        except RobotError:
            pass

    def _settle(self, now: float) -> None:
        """FINISH: hold the last target until settled; ABORT: the arm ramps down. Then DONE."""
        if self.phase is Phase.FINISH and self.q_hold is not None and not self._stopped:
            if self.move is not None:  # let a running move end
                q = self._command(now)
                if q is not None:
                    try:
                        self.robot.servo_j(q, lookahead_time=self.config.gait.lookahead_time,
                                           gain=self.config.gait.servo_gain)
                    except RobotError as exc:
                        self._robot_failed(exc)
                    return
            self._stop_arm()
            self._stop_at = now
        if self._stop_at is not None and now - self._stop_at >= self.config.supervisor.settle_time:
            self.phase = Phase.DONE

    def _robot_failed(self, exc: RobotError) -> None:
        now = self.clock.now()
        if self.phase not in (Phase.FINISH, Phase.ABORT, Phase.DONE):
            self.result.stopped_because = StopReason.ROBOT_ERROR.value
            self.result.fault = True
            self.result.message = f"{type(exc).__name__}: {exc}"
            self.result.t_end = now
            self.log.event("fault", now, why=StopReason.ROBOT_ERROR.value, message=self.result.message)
        self._stop_arm()
        self.phase = Phase.DONE

    # ---- logging -------------------------------------------------------------------------------------------
    def _log(self, now: float) -> None:
        st, est = self.state, self.est
        row = {"t": now, "phase": self.phase.value, "step": self.steps, "moving": int(self._moving(now))}
        if st is not None:
            for i in range(6):
                row[f"q{i}"] = st.q[i]
            for i in range(6):
                row[f"target_q{i}"] = st.target_q[i]
            for i, k in enumerate(("x", "y", "z", "rx", "ry", "rz")):
                row[f"tcp_{k}"] = st.tcp_pose[i]
            a = self.apex_world(ur10.fk(np.asarray(st.q), self.params)) if False else None
        apex_cmd = self.apex_world(self.tool_hold) if self.move is None else self.apex_world(
            self.move.tool_at(min(now + self.lag, self.move.t_end)))
        row["apex_cmd_x"], row["apex_cmd_y"], row["apex_cmd_z"] = (float(v) for v in apex_cmd)
        if est is not None:
            row.update(est_phi=est.phi, est_theta=est.theta, est_psi=self.psi, est_phi_dot=est.phi_dot)
        else:
            row.update(est_phi=math.nan, est_theta=math.nan, est_psi=math.nan, est_phi_dot=math.nan)
        z = self.estimator.last_z
        row["meas_theta"], row["meas_phi"] = (float(z[0]), float(z[1])) if z is not None else (math.nan, math.nan)
        row["amplitude"] = self.result.amplitudes[-1] if self.result.amplitudes else math.nan
        self.log.signal(row)


__all__ = ["ControllerResult", "Phase", "Relocation", "RockWalkController", "RunLog", "StopReason"]
