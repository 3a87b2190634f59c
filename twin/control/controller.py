"""The rock-and-walk controller: one state machine, the same on the twin and on a UR10.

Why this file is long (about 700 lines): it is one state machine whose phases, zero handling, relocations,
supervision and logging share the run state (the held pose, the running move, the tracked heading and caged
point, the regulator); what stands alone is beside it: twin.control.relocation (the move and its joint path),
twin.control.phases (phases, stop reasons, the result), twin.control.supervision (the stop decisions),
twin.control.config, twin.control.workspace.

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

Supervision (its decisions: twin.control.supervision) stops the walk and holds the apex (the arm decelerates and stays): fall (tilt or rocking angle
outside the safe range, or the estimator re-initialised mid-walk), stall (no zero within
`stall_periods` free-rocking periods), collapse (amplitude below `collapse_fraction` of the commanded one at two
zeros in a row), workspace (the next relocation unreachable), IMU silent for `imu_timeout`, and any RobotError
or ImuError. Ctrl-C (KeyboardInterrupt) stops the arm the same way.

Imports model/, estimation/ and robot/ only.
"""
from __future__ import annotations

import collections
import math
import time

import numpy as np

from twin.control.config import ControllerConfig, stream_lead
from twin.control.phases import ControllerResult, NullLog, Phase, RunLog, StopReason
from twin.control.relocation import JointPathPlanner, Relocation, Unreachable, bar_roll
from twin.control import supervision
from twin.control.workspace import pedestal_clearance
from twin.estimation.heading import HeadingTracker, heading_at_sample
from twin.estimation.estimator import EstimatorConfig, RockingEstimate, RockingEstimator
from twin.estimation.mount import MountConfig
from twin.estimation.zero_velocity import (ThresholdConfig, ThresholdTrigger, ZeroVelocityConfig, ZeroVelocityEvent,
                                           ZeroVelocityPredictor)
from twin.model import ur10, ur10_fast
from twin.model.dynamics import RockingModel
from twin.model.gait import (AmplitudeRegulator, StepMap, Steering, forward_sense, lean_direction, mean_direction)
from twin.model.statics import holding_force, ring_offset
from twin.model.geometry import load_preset
from twin.model.prediction import fit_step_map
from twin.robot.interfaces import Clock, Imu, ImuError, ImuSample, Robot, RobotError, RobotState


#: IMU samples the estimator takes per control period at most (the rest wait for the next periods, in order): the
#: BNO055's 100 Hz is at most 2 a period at 125 Hz in the twin, so a dry run never waits; a live host behind by a
#: backlog is level again within a few periods (250 samples a second at 125 Hz against 100 coming)
SAMPLES_PER_PERIOD = 2


class RockWalkController:
    """See the module docstring. `run()` until done; `step()` is one control period (for lockstep tests)."""

    def __init__(self, robot: Robot, imu: Imu, clock: Clock | None = None, config: ControllerConfig | None = None,
                 *, log: RunLog | None = None, mount: MountConfig | None = None,
                 estimator_config: EstimatorConfig | None = None, zero_velocity: ZeroVelocityConfig | None = None,
                 step_map: StepMap | None = None, paper_plan=None):
        self.config = cfg = config or ControllerConfig()
        gait = cfg.gait
        # the robot's clock unless told otherwise: the IMU's host time stamps must be on the same clock
        self.robot, self.imu, self.clock = robot, imu, clock if clock is not None else robot.clock
        self.log = log or NullLog()
        self.params = ur10.UR10 if cfg.workcell.arm == "ur10" else ur10.UR10E
        self.preset = load_preset(cfg.preset)
        self.model = RockingModel(self.preset, gait.ab, gait.hee, damping=cfg.damping)
        self.kin = self.model.kin  # the gait's: ab as commanded
        #: the caged point's distance from B as the measured tilt says (config.track_ab), and its kinematics
        self.ab_eff = gait.ab
        self.resets = 0  # estimator re-initialisations survived while walking (the measured tilt in range)
        self.kin_eff = self.kin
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
        self.paper = paper_plan
        if gait.kind == "paper" and self.paper is None:
            raise ValueError("the paper gait needs its apex waypoints (twin.control.paper.paper_waypoints)")
        w = cfg.workcell
        #: the stream is fed ahead by this: the servoj law's lag (lookahead + 1/gain) plus the arm's own
        self.lag = stream_lead(gait, w)
        #: the speed caps the relocations are timed for (the gait's: the safety filter is configured with them;
        #: a backend that publishes tighter caps wins)
        caps = tuple(gait.speed_fraction * v for v in self.params.qd_max)
        published = getattr(robot, "joint_speed_caps", None)
        if published:
            caps = tuple(min(a, b) for a, b in zip(caps, published))
        self.joint_speed_caps = caps
        self.tcp_speed_cap = min(gait.tcp_speed_max, getattr(robot, "tcp_speed_cap", None) or math.inf)
        self.speed_margin = 0.85
        self.period_free = self.model.linearised_period()
        self.theta_eq = self.model.equilibrium_tilt()  # of kin_eff (the gait's ab until the caged point is tracked)
        self.t_wb = w.world_from_base()
        self.t_bw = np.linalg.inv(self.t_wb)
        self.tcp = np.array(w.tcp_offset, dtype=float)
        self.planner = JointPathPlanner(self.params, self.t_bw, self.tcp, reach=w.reach,
                                        joint_speed_caps=self.joint_speed_caps, tcp_speed_cap=self.tcp_speed_cap,
                                        speed_margin=self.speed_margin)
        # run state
        self.phase = Phase.HOLD if gait.start == "hand" else Phase.SWING_UP
        self.result = ControllerResult()
        self.result.estimator_stats = self.estimator.stats
        self.state: RobotState | None = None
        self.q_hold: np.ndarray | None = None
        self.tool_hold: np.ndarray | None = None  # tool0 (base frame) held between moves
        self.apex_w: np.ndarray | None = None  # the apex (world): the rod point the ring touches
        self.move: Relocation | None = None
        self.move_start: float | None = None  # the last finished relocation
        self.move_end: float | None = None
        self.est: RockingEstimate | None = None
        self.psi = 0.0  # tracked heading, rad
        self._last_now: float | None = None  # the clock at the last step
        self._woke_at: float | None = None  # the clock when the loop last woke from a stall longer than the IMU limit
        self._psi_t: float | None = None
        self.heading = HeadingTracker(self.estimator.r_bs) if cfg.heading_source == "imu" else None
        self.last_sample_host: float | None = None  # host time of the newest sample delivered
        self._imu_backlog: collections.deque[ImuSample] = collections.deque()  # delivered, not yet estimated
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
        self._side = 0.0  # sign of the estimated phi, and its extreme on that side so far
        self._side_max = 0.0
        self.last_extreme: float | None = None  # the extreme of the last completed side
        #: the estimate's offset in phi (rad), from consecutive zeros: the object is symmetric about phi = 0 (its
        #: centre of mass lies in the plane of the rod and the disk's axis), so in a steady gait the two sides'
        #: arrivals are equal and their signed mean is the offset of the estimate (a mount error, a drifting
        #: fusion or bias state); it is taken out of every arrival and extreme the regulator sees
        self.phi_offset = 0.0
        self._last_signed_arrival: float | None = None
        self._pending_turn = 0.0  # the second half of the last pair's turn, for the next relocation
        #: config.planning == "background": the worker thread and the relocation being planned in it
        self._planning_pool = None
        self._pending: tuple | None = None  # (future, move, asked duration, contact)

    # ---- frames and the cage -------------------------------------------------------------------------------
    def hole_world(self, tool_base: np.ndarray) -> np.ndarray:
        """The ring's centre (the tool point tcp_offset), world."""
        p = tool_base[:3, :3] @ self.tcp + tool_base[:3, 3]
        return self.t_wb[:3, :3] @ p + self.t_wb[:3, 3]

    def _base(self, p_world) -> np.ndarray:
        return self.planner.base(p_world)

    def _configuration(self, apex_w, psi: float, phi: float):
        return self.kin_eff.configuration(np.array([apex_w[0], apex_w[1], self.config.gait.hee]), psi, phi)

    def _statics(self, apex_w, psi: float, phi: float):
        """(rod direction, holding force) at a configuration, world."""
        conf = self._configuration(apex_w, psi, phi)
        rod = conf.rotation @ self.preset.geometry.rod_direction
        f = holding_force(conf, self.preset.geometry.rod_direction, self.preset.mass.com_vec, self.preset.mass.mass,
                          self.model.g)
        return rod, f

    def _apex_from_hole(self, hole_w, psi: float, phi: float) -> np.ndarray:
        """The apex the ring holds: the hole's centre minus the clearance along the holding force (a fixed point
        of A = H - c f(A): two iterations move it by microns)."""
        c = self.config.workcell.cage_clearance
        a = np.asarray(hole_w, dtype=float).copy()
        for _ in range(3):
            rod, f = self._statics(a, psi, phi)
            a = np.asarray(hole_w, dtype=float) - ring_offset(f, rod, c)
        return a

    def apex_height(self) -> float:
        return float(self.apex_w[2] - self.config.workcell.floor_height)

    # ---- the loop ------------------------------------------------------------------------------------------
    def run(self, max_time: float | None = None) -> ControllerResult:
        """Period after period until DONE (`max_time`: the clock time after which the walk is stopped as a stall).
        Ctrl-C / SIGTERM (a KeyboardInterrupt) stops the arm and settles; a second one ends at once."""
        try:
            while self.phase is not Phase.DONE:
                self.step()
                if max_time is not None and self.clock.now() > max_time:
                    self.abort(StopReason.STALL, f"the run exceeded its time limit of {max_time:.0f} s")
        except KeyboardInterrupt:
            self.interrupt()
            try:
                while self.phase is not Phase.DONE:
                    self.step()
            except KeyboardInterrupt:
                self.phase = Phase.DONE
        finally:
            self.close()
        return self.result

    def interrupt(self) -> None:
        """Stop the walk now (Ctrl-C, SIGTERM): the arm is stopped; keep calling step() until DONE to settle."""
        self._stop(StopReason.INTERRUPTED, "interrupted (Ctrl-C / SIGTERM): the arm was stopped")

    def abort(self, why: StopReason, message: str) -> None:
        """Stop the walk for a reason found outside the controller (a time limit, an operator's stop)."""
        self._stop(why, message)

    def step(self) -> None:
        try:
            state = self.robot.sync()
        except RobotError as exc:
            self._robot_failed(exc)
            return
        t0 = time.perf_counter()
        self.state = state
        now = self.clock.now()
        if self._last_now is not None and now - self._last_now > self.config.supervisor.imu_timeout:
            # this loop itself stalled (a descheduled or SIGSTOPped host): the IMU reader stalled with it, so the
            # silence counts again from the wake (_supervise), and the robot's own account of the stall (a fault its
            # program raised meanwhile, in the packages waiting in the socket) is read first; a sensor that is
            # really silent is stopped one silence limit after the wake
            self._woke_at = now
        self._last_now = now
        if self.q_hold is None:
            self._begin(state, now)
        if self.phase in (Phase.FINISH, Phase.ABORT):
            self._settle(now)
            self._log(now)
            self.result.cost_per_period_s.append(time.perf_counter() - t0)
            return
        try:
            self._drain_imu(now)
        except ImuError as exc:  # the sensor link is gone (or closed under us)
            self._stop(StopReason.IMU_ERROR, f"IMU failure: {type(exc).__name__}: {exc}")
            self._settle(now)
            self._log(now)
            return
        if self._pending is not None:
            self._adopt_plan(now)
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
        gait = self.config.gait
        self.q_hold = np.asarray(state.q, dtype=float)
        self.tool_hold = ur10_fast.fk(self.q_hold, self.params)
        self.t_begin = now
        phi0 = gait.rock if gait.start == "hand" else 0.0
        self.psi = self.kin.psi_for_lean(phi0, gait.hee, gait.heading)
        if self.heading is not None:
            self.heading.reference(self.psi)  # the fused heading's changes are followed from here
        self.apex_w = self._apex_from_hole(self.hole_world(self.tool_hold), self.psi, phi0)
        h = self.apex_height()
        if abs(h - gait.hee) > 0.02:
            self.log.event("warning", now, message=f"apex height {h:.3f} m differs from the gait's hee "
                                                   f"{gait.hee:.3f} m")
        self.estimator.held(self.phase is Phase.HOLD)
        self.log.event("start", now, phase=self.phase.value, q=self.q_hold.tolist(), apex=self.apex_w.tolist(),
                       hole=self.hole_world(self.tool_hold).tolist(), psi=self.psi,
                       step_map=None if self.step_map is None else vars(self.step_map))

    # ---- IMU -----------------------------------------------------------------------------------------------
    def _drain_imu(self, now: float) -> None:
        """Take every sample the IMU has delivered (the newest one's host time is what the silence check sees),
        and run the estimator on at most SAMPLES_PER_PERIOD of them, oldest first: a live host that fell behind
        (a zero's work, a busy machine) catches up over a few periods instead of spending one period on a backlog
        of tens of samples (3 ms each on the 2-core machine), which left the arm without a command for 50-250 ms."""
        backlog = self._imu_backlog
        while True:
            s = self.imu.read(timeout=0.0)
            if s is None:
                break
            backlog.append(s)
            self.last_sample_host = float(s.t_host)
        for _ in range(min(len(backlog), SAMPLES_PER_PERIOD)):
            self._on_sample(backlog.popleft(), now)

    def _on_sample(self, s: ImuSample, now: float) -> None:
        est = self.estimator.update(s)
        ev = None
        if self.threshold is not None:
            ev = self.threshold.update(s)
        if est is None:
            if ev is not None:
                self._on_zero(ev, now)
            return
        t_state = est.t_device if est.t_state is None else est.t_state
        z = self.estimator.last_z
        psi_m = heading_at_sample(self.heading, s.quat, float(z[1]) if z is not None else math.nan, est.phi)
        if psi_m is not None:
            self.psi = psi_m
        elif self._psi_t is not None and not est.reset:
            self.psi += est.psi_dot * (t_state - self._psi_t)
        self._psi_t = t_state
        self.est = est
        side = 1.0 if est.phi > 0 else -1.0
        if side == self._side:
            self._side_max = max(self._side_max, abs(est.phi))
        else:  # a side completed: its extreme is the amplitude of that half-swing
            if self._side and self.phase is Phase.WALK and self.result.t_release is not None:
                self.last_extreme = self._side_max
                self.result.amplitudes.append(self._side_max)
            self._side, self._side_max = side, abs(est.phi)
        if est.reset and self.phase is Phase.WALK:
            # the filter started again (the motion left its model for a moment: a knock, or a jolt of the arm);
            # whether the object fell, the measured tilt says (the fused orientation, not the filter's state)
            z = self.estimator.last_z
            if supervision.reset_fell(z, self.theta_eq, self.config.supervisor):
                self._stop(StopReason.FALL, supervision.RESET_FALL_MESSAGE)
                return
            self.resets += 1
            self.log.event("estimator_reset", now, theta_measured=float(z[0]), phi_measured=float(z[1]))
        zp = self.predictor.update(est)
        if self.threshold is None:
            ev = zp
        if ev is not None:
            self._on_zero(ev, now)

    # ---- supervision ---------------------------------------------------------------------------------------
    def _supervise(self, now: float) -> None:
        """twin.control.supervision.supervise on the run state: a stop it calls for is made."""
        last_sample = self.last_sample_host
        if last_sample is not None and self._woke_at is not None:
            last_sample = max(last_sample, self._woke_at)
        verdict = supervision.supervise(now, self.config.supervisor, phase=self.phase, t_begin=self.t_begin,
                                        last_sample=last_sample, est=self.est, theta_eq=self.theta_eq,
                                        t_last_zero=self.t_last_zero, period_free=self.period_free,
                                        running=self._running(), last=self._last_move(), lag=self.lag)
        if verdict is not None:
            self._stop(*verdict)

    def _running(self) -> tuple[float, float] | None:
        """(t_start, t_end) of the relocation in progress, or None."""
        return None if self.move is None else (self.move.t_start, self.move.t_end)

    def _last_move(self) -> tuple[float, float] | None:
        """(t_start, t_end) of the last finished relocation, or None."""
        return None if self.move_end is None else (self.move_start, self.move_end)

    def _moved_within(self, t0: float, t1: float) -> bool:
        """A relocation ran (as the arm executes it: until the lag after its end) at some time in [t0, t1]."""
        return supervision.moved_within(t0, t1, self._running(), self._last_move(), self.lag)

    def _moving(self, now: float) -> bool:
        """A relocation runs at `now` (its end as the arm executes it: the lag after the commands)."""
        return supervision.moving(now, self._running(), self._last_move(), self.lag)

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
        if side == self.last_zero_side or self._moving(ev.t_zero_host) or self._pending is not None:
            self.log.event("zero_ignored", now, t_zero=ev.t_zero_host, phi=phi, why="same side" if side ==
                           self.last_zero_side else "during a relocation")
            return
        self.last_zero_side = side
        self.t_last_zero = ev.t_zero_host
        if self._last_signed_arrival is not None and self.phase is Phase.WALK and self.steps >= 2:
            # the signed mean of two consecutive arrivals, low-passed over about three pairs
            self.phi_offset += 0.3 * (0.5 * (phi + self._last_signed_arrival) - self.phi_offset)
        self._last_signed_arrival = phi
        amp = abs(phi - self.phi_offset)
        gait, sup = self.config.gait, self.config.supervisor
        if self.phase is Phase.WALK:
            self._track_ab(amp)
        psi_zero = self.psi + (est.psi_dot * (ev.t_zero_host - now) if est is not None else 0.0)
        # where the rod touches the ring now: the holding force turns as the object rocks, and the rod rolls
        # round the ring with it, so the apex is found again from the hole's centre at every zero
        self.apex_w = apex_w = self._apex_from_hole(self.hole_world(self.tool_hold), psi_zero, phi)
        conf = self._configuration(apex_w, psi_zero, phi)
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
            self.result.arrivals.append(amp)
            self.result.step_zero_times.append(ev.t_zero_host)
            self.result.apex_waypoints.append(apex_w.tolist())
            self.result.contacts.append(contact_w.tolist())
            self.low_amplitude, collapsed = supervision.collapse(amp, gait.rock, self.low_amplitude, sup)
            if collapsed:
                self._stop(StopReason.COLLAPSE, supervision.collapse_message(amp))
                return
            if self.steps >= gait.steps and gait.goal is None:
                self._stop(StopReason.STEPS, f"{self.steps} steps done")
                return
        # the relocation that ends this step
        pair_end = self.steps > 0 and self.steps % 2 == 0 and self.phase is Phase.WALK
        turn = 0.0
        foot = apex_w[:2]
        if pair_end and len(self.leans) >= 2:
            if gait.goal is not None:
                pts = self.result.apex_waypoints
                pair_len = (float(np.linalg.norm(np.asarray(pts[-1][:2]) - np.asarray(pts[-3][:2])))
                            if len(pts) >= 3 else 0.0)
                if self.steering.arrived(foot, pair_len):
                    self._stop(StopReason.GOAL, f"at the goal: A' {np.round(foot, 3).tolist()} m")
                    return
            # the pair's turn, spread over this relocation and the next one: each changes the pumping by half as
            # much (a turn tau makes a pair's two relocations differ by tau)
            tau = self.steering.turn(foot, mean_direction(self.leans[-1], self.leans[-2]))
            turn, self._pending_turn = 0.5 * tau, 0.5 * tau
        elif self._pending_turn:
            turn, self._pending_turn = self._pending_turn, 0.0
        sense = forward_sense(self.kin_eff, phi, gait.hee)
        t_start = max(ev.t_zero_host + gait.move.timing, now + self.lag)
        if gait.kind == "paper":
            k = self.steps  # waypoint k is the apex after the k-th relocation
            if k >= len(self.paper.waypoints):
                self._stop(StopReason.STEPS, "the paper gait's waypoints are done")
                return
            delta = float(self.paper.sweep)
            angle = sense * delta
            # the pivot that turns the apex onto the waypoint by `angle` (the chord rule's pivot about G_end)
            a0, b = apex_w[:2], np.asarray(self.paper.waypoints[k], dtype=float)[:2]
            c, s = math.cos(angle), math.sin(angle)
            m = np.array([[1 - c, s], [-s, 1 - c]])
            pivot = np.linalg.solve(m, b - np.array([c * a0[0] - s * a0[1], s * a0[0] + c * a0[1]]))
            path = "chord"
        else:
            extreme = None if self.last_extreme is None else self.last_extreme - self.phi_offset * (-side)
            delta = self.regulator.relocation(amp, extreme)
            self.last_extreme = None  # each measured extreme enters the integral once
            angle = sense * delta + turn
            pivot = contact_w[:2]
            path = gait.move.path
        rod0, f0 = self._statics(apex_w, psi_zero, phi)
        move = Relocation(index=self.steps, t_zero=ev.t_zero_host, t_start=t_start, duration=gait.move.duration,
                          angle=angle, delta=delta, turn=turn, amplitude=amp, path=path, pivot=np.array(pivot),
                          apex0=apex_w.copy(), rod0=rod0, force0=f0, hole0=self.hole_world(self.tool_hold),
                          push_mass=gait.move.push_mass if gait.move.push_offset else 0.0,
                          clearance=self.config.workcell.cage_clearance, tool_rot0=self.tool_hold[:3, :3].copy(),
                          tool_yaw=turn + gait.move.tool_turn * (angle - turn))
        if gait.move.bar_radial and gait.kind != "paper":
            move.tool_roll = bar_roll(move, self.t_wb)
        if self.config.planning == "background":
            self._plan_in_background(move, contact_w, phi, psi_zero)
            return
        if not self._plan(move, phi, psi_zero):
            return
        self._start_move(move, contact_w, now)

    def _start_move(self, move: Relocation, contact_w: np.ndarray, now: float) -> None:
        """A planned relocation becomes the current one (and the log's record of it)."""
        # planning takes wall time on a live robot (tens of ms of IK): the move may not start in the past
        move.t_start = max(move.t_start, self.clock.now() + self.lag)
        self.move = move
        rec = {"index": move.index, "t_zero": move.t_zero, "t_start": move.t_start, "duration": move.duration,
               "angle": move.angle, "delta": move.delta, "turn": move.turn, "amplitude": move.amplitude,
               "ab_tracked": self.ab_eff, "pedestal_clearance": move.pedestal_clearance, "tool_roll": move.tool_roll,
               "apex_start": move.apex0.tolist(), "apex_end": move.apex_end().tolist(),
               "contact": contact_w.tolist(), "pivot": move.pivot.tolist()}
        self.result.relocations.append(rec)
        self.log.event("relocation", now, **rec)

    def _track_ab(self, amp: float) -> None:
        """config.track_ab: the AB whose model tilt at |phi| = amp and the gait's height is the tilt measured
        now (the fused orientation, the object at rest at a zero), low-passed into ab_eff."""
        k = self.config.track_ab
        z = self.estimator.last_z
        if k <= 0.0 or z is None or not math.isfinite(float(z[0])):
            return
        from scipy.optimize import brentq

        from twin.model.kinematics import ConeKinematics

        gait, geom = self.config.gait, self.preset.geometry
        span = self.config.track_ab_range
        theta_m = float(z[0])

        def tilt_error(ab: float) -> float:
            return ConeKinematics(geom, ab).tilt(amp, gait.hee) - theta_m

        lo, hi = max(gait.ab - span, gait.hee + 1e-3), min(gait.ab + span, geom.rod_length)
        for _ in range(8):  # a short AB cannot reach the apex height at this rocking angle: start nearer
            try:
                f_lo = tilt_error(lo)
                break
            except ValueError:
                lo = 0.5 * (lo + gait.ab)
        else:
            return
        try:
            f_hi = tilt_error(hi)
            if f_lo * f_hi > 0:  # beyond the range: the nearer end
                ab = lo if abs(f_lo) < abs(f_hi) else hi
            else:
                ab = brentq(tilt_error, lo, hi, xtol=1e-8)
        except ValueError:
            return
        new = self.ab_eff + k * (ab - self.ab_eff)
        if abs(new - self.kin_eff.ab) > 5e-4:
            self.kin_eff = ConeKinematics(geom, new)
            self.theta_eq = self.kin_eff.tilt(0.0, gait.hee)  # the fall check's equilibrium follows the caged point
        self.ab_eff = new

    def _tool(self, move: Relocation, u: float) -> np.ndarray:
        return self.planner.tool(move, u)

    def _plan_in_background(self, move: Relocation, contact_w: np.ndarray, phi: float, psi: float) -> None:
        """config.planning == "background": the joint path is solved in a worker thread (the planner's inputs are
        the move and the held joints, nothing it shares with the periods); _adopt_plan takes it when ready."""
        if self._planning_pool is None:
            from concurrent.futures import ThreadPoolExecutor

            self._planning_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="relocation-planner")
        future = self._planning_pool.submit(self._checked_plan, move, self.q_hold.copy(), self.kin_eff, phi, psi)
        self._pending = (future, move, move.duration, contact_w)

    def _adopt_plan(self, now: float) -> None:
        """The background plan, once it is done: the move starts (or a WORKSPACE stop, as _plan makes it)."""
        future, move, asked, contact_w = self._pending
        if not future.done():
            return
        self._pending = None
        if self.phase in (Phase.FINISH, Phase.ABORT, Phase.DONE):
            return  # the walk stopped while the plan was made
        if self._planned(move, asked, future.result, now):
            self._start_move(move, contact_w, now)

    def close(self) -> None:
        """Ends the background planner's thread (config.planning == "background"); nothing else to release."""
        pool, self._planning_pool = self._planning_pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)

    def _plan(self, move: Relocation, phi: float, psi: float) -> bool:
        """The move's joint path and duration (twin.control.relocation.JointPathPlanner), made at rocking angle phi
        and heading psi; False (and a WORKSPACE stop) when it cannot be made (_checked_plan)."""
        asked = move.duration
        return self._planned(move, asked, lambda: self._checked_plan(move, self.q_hold, self.kin_eff, phi, psi), None)

    def _checked_plan(self, move: Relocation, q_hold: np.ndarray, kin, phi: float, psi_zero: float) -> bool:
        """The object's clearance of the pedestal over the swing after the move (Unreachable if under the workcell's
        margin), then the joint path (JointPathPlanner.plan: True if stretched). `kin`: the caged point's kinematics
        and `phi`, `psi_zero` the zero's rocking angle and heading when the move was made (a background plan runs
        while they change)."""
        w = self.config.workcell
        if w.pedestal_half_size is not None:
            gait = self.config.gait
            # the next swing, with a margin: from the zero's side, past the arrival by the counter-roll (about 0.6
            # of the relocation, docs/gait.md), to as far on the other side
            lim = max(move.amplitude, gait.rock) + 0.6 * abs(move.delta)
            side = 1.0 if phi > 0 else -1.0
            end = move.apex_end()
            apex = np.array([end[0], end[1], gait.hee])
            h = gait.hee
            psi_end = psi_zero + move.angle
            psi_from = psi_end + kin.heading_change(phi, side * lim, h)
            clear = pedestal_clearance(kin, w, apex, psi_from, side * lim, -side * lim)
            move.pedestal_clearance = clear
            if clear < w.pedestal_margin:
                raise Unreachable(f"the object would pass {100 * clear:.1f} cm from the robot's pedestal in the "
                                  f"swing after relocation {move.index} (margin {100 * w.pedestal_margin:.0f} cm): "
                                  "walking stopped, the apex held")
        return self.planner.plan(move, q_hold)

    def _planned(self, move: Relocation, asked: float, plan, t: float | None) -> bool:
        """The outcome of a plan (`plan()`: the planner's call, or the background plan's result): a WORKSPACE stop
        and False when unreachable; a `move_stretched` event (at t, or now) when its duration grew from `asked`."""
        try:
            stretched = plan()
        except Unreachable as exc:
            self._stop(StopReason.WORKSPACE, str(exc))
            return False
        if stretched:
            self.log.event("move_stretched", self.clock.now() if t is None else t, duration=move.duration,
                           asked=asked)
        return True

    # ---- commands ------------------------------------------------------------------------------------------
    def _command(self, now: float) -> np.ndarray | None:
        sup = self.config.supervisor
        if self.phase is Phase.HOLD:
            est = self.est
            if est is not None and supervision.released(now, self.t_begin, est.phi_dot, sup):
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
        q = move.q_at(t)
        self.estimator.apex_moving(now <= move.t_end + self.lag)
        if t > move.t_end:  # the move is over: hold its end
            self.move_start, self.move_end = move.t_start, move.t_end
            self.q_hold = move.q_at(move.t_end)
            self.tool_hold = self._tool(move, 1.0)
            self.apex_w = move.apex_end()
            self.move = None
        return q

    def _kick(self, now: float) -> None:
        """Swing-up: one relocation from rest (the counter-roll starts the rocking)."""
        gait = self.config.gait
        self.swing_up_kicked = True
        self.result.t_release = now
        apex_w = self.apex_w
        conf = self._configuration(apex_w, self.psi, 0.0)
        contact_w = np.array([conf.contact[0], conf.contact[1], self.config.workcell.floor_height])
        angle = forward_sense(self.kin, -1e-3, gait.hee) * self.config.swing_up.kick
        rod0, f0 = self._statics(apex_w, self.psi, 0.0)
        move = Relocation(index=0, t_zero=now, t_start=now + self.lag, duration=gait.move.duration, angle=angle,
                          delta=abs(angle), turn=0.0, amplitude=0.0, path=gait.move.path, pivot=contact_w[:2].copy(),
                          apex0=apex_w.copy(), rod0=rod0, force0=f0, hole0=self.hole_world(self.tool_hold),
                          push_mass=gait.move.push_mass if gait.move.push_offset else 0.0,
                          clearance=self.config.workcell.cage_clearance, tool_rot0=self.tool_hold[:3, :3].copy(),
                          tool_yaw=gait.move.tool_turn * angle)
        if self._plan(move, 0.0, self.psi):  # from rest
            move.t_start = max(move.t_start, self.clock.now() + self.lag)  # planning took wall time (live)
            self.move = move
            self.t_last_zero = now
            self.log.event("kick", now, angle=angle, contact=contact_w.tolist())

    # ---- stopping ------------------------------------------------------------------------------------------
    def _stop(self, why: StopReason, message: str) -> None:
        phase = supervision.stop_phase(self.phase, why)
        if phase is None:
            return
        now = self.clock.now()
        fault = phase is Phase.ABORT
        self.phase = phase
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
        """FINISH: let a running move end, then hold; ABORT: the arm ramps down. Then DONE."""
        if self.phase is Phase.FINISH and self.q_hold is not None and not self._stopped:
            if self.move is not None:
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
        if supervision.settled(now, self._stop_at, self.config.supervisor):
            self.phase = Phase.DONE

    def _robot_failed(self, exc: RobotError) -> None:
        now = self.clock.now()
        if self.phase not in supervision.STOPPING:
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
            row.update(zip(_Q_COLUMNS, st.q))
            row.update(zip(_TARGET_Q_COLUMNS, st.target_q))
            row.update(zip(_TCP_COLUMNS, st.tcp_pose))
        if self.move is not None and now + self.lag >= self.move.t_start:
            apex_cmd = self.move.apex_at(min(max((now + self.lag - self.move.t_start) / self.move.duration, 0.0), 1.0))
        else:
            apex_cmd = self.apex_w if self.apex_w is not None else (math.nan,) * 3
        row["apex_cmd_x"], row["apex_cmd_y"], row["apex_cmd_z"] = (float(v) for v in apex_cmd)
        if est is not None:
            row.update(est_phi=est.phi, est_theta=est.theta, est_psi=self.psi, est_phi_dot=est.phi_dot,
                       est_stiffness=est.stiffness, est_damping=math.nan if est.damping is None else est.damping)
        else:
            row.update(est_phi=math.nan, est_theta=math.nan, est_psi=math.nan, est_phi_dot=math.nan,
                       est_stiffness=math.nan, est_damping=math.nan)
        z = self.estimator.last_z
        row["meas_theta"], row["meas_phi"] = (float(z[0]), float(z[1])) if z is not None else (math.nan, math.nan)
        row["amplitude"] = self.result.amplitudes[-1] if self.result.amplitudes else math.nan
        row["arrival"] = self.result.arrivals[-1] if self.result.arrivals else math.nan
        self.log.signal(row)


# the signal columns of the robot's state (built once: _log runs every period)
_Q_COLUMNS = tuple(f"q{i}" for i in range(6))
_TARGET_Q_COLUMNS = tuple(f"target_q{i}" for i in range(6))
_TCP_COLUMNS = tuple(f"tcp_{k}" for k in ("x", "y", "z", "rx", "ry", "rz"))

__all__ = ["ControllerResult", "Phase", "Relocation", "RockWalkController", "RunLog", "StopReason"]  # (re-exported)
