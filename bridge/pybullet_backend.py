"""`PyBulletRobot`: the Robot interface on the PyBullet twin (any twin.robot.interfaces.SimulatedArm).

Each `sync()` advances the simulation by exactly one control period (0.008 s CB3 or 0.002 s e-Series), through
`step_fn` (default: the arm's own `step`; pass a scene's step so the arm and the object advance together), and
returns a RobotState: q, qd from the arm, target_q = the controller's setpoint (below), tcp_pose by twin.model.ur10
forward kinematics, modes. No wall-clock sleep unless `realtime=True` (then sync() paces to the period like a
robot, on `pace_clock`, a twin.robot.clock.WallClock by default).

`clock` is the twin's time, a twin.robot.clock.SimClock on the arm's simulation time whose sleep_until(t) syncs
period by period until t: a controller given `robot.clock` waits in simulation time here and in wall time on
the UR10 (RtdeRobot.clock), and the host watchdog below times out on it.

The controller between the commands and the joints is the one the RTDE emulator (bridge.rtde.emulator) plays:
twin.robot.servo_model.ServoJ, the project's approximation of UR's servoj. `servo_j(q)` goes through the same
bridge.safety.SafetyFilter as the real path and sets the servo's target (and its lookahead_time / gain); every
`sync()` then advances the servo by one period -- servoj towards the last target, or the stop ramp -- and
hands the setpoint to the arm's own joint servo (`set_joint_targets`, with the servo's speed caps, the UR10
joint maxima, as the emulator does), then steps. So the same servo_j stream gives the same target_q sequence
here and through RtdeRobot + the emulator (tests/bridge/test_pybullet_backend.py, tests/bridge/rtde/test_backend.py), and the
setpoint lags a stream by lookahead_time + 1/gain (0.103 s at the defaults) on both.

`stop()` ramps every joint's setpoint speed to zero at the safety config's `stop_decel` (4 rad/s^2, the servo
program's stopj deceleration) and holds; so does the host watchdog (bridge.safety.HostWatchdog, the trip both
backends share), on simulation time: when servoing and no command came for `watchdog_timeout` (50 ms), sync()
stops the arm (counted in `watchdog_trips`) and the next servo_j raises WatchdogTripped.

Faults can be injected for dry runs: `trigger_protective_stop()` holds the arm where it is at once (setpoint =
actual joints, as the emulator's protective stop) and makes sync() raise ProtectiveStop until
`unlock_protective_stop()`. A setpoint the arm refuses (beyond a joint limit) is a protective stop too, as on
the emulator. `trigger_link_lost()` plays a dropped RTDE link: sync() and servo_j raise LinkLost (no period
passes, as no package arrives) and the arm's own servo is left braking to rest, as the controller stops a
robot whose host went silent, until `restore_link()`. After close() sync(), servo_j, the moves and
reset_setpoint() raise RobotClosed; stop() and close() do nothing. `state()` reads the state without stepping
and never raises. After moving the arm by other means (arm.reset_joints, a scene reset) call
`reset_setpoint()`: the setpoint holds where it was, otherwise.
"""
from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np

from bridge.safety import SafetyConfig, SafetyFilter
from twin.robot.clock import SimClock, WallClock
from twin.robot.interfaces import (
    CB3_PERIOD,
    Clock,
    LinkLost,
    ProtectiveStop,
    RobotMode,
    RobotState,
    RuntimeState,
    SafetyMode,
    SimulatedArm,
)
from twin.robot.streaming import StreamingRobot
from twin.robot.servo_model import GAIN_RANGE, LOOKAHEAD_RANGE, ServoConfig, ServoJ, check_servo_parameters  # noqa: F401


def braking_target(q: Sequence[float], qd: Sequence[float], decel: float) -> np.ndarray:
    """Where each joint comes to rest decelerating at `decel` rad/s^2 (stopj's stopping point, continuous)."""
    q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
    return q + np.sign(qd) * qd * qd / (2.0 * decel)


def _floats(v) -> tuple[float, ...]:
    """A joint vector as a tuple of plain floats (tolist() for a float array: the same numbers, faster)."""
    if isinstance(v, np.ndarray) and v.dtype == np.float64:
        return tuple(v.tolist())
    return tuple(float(x) for x in v)


class PyBulletRobot(StreamingRobot):
    """Robot interface on a simulated arm. See the module docstring.

    `servo`: the servo model's configuration (twin.robot.servo_model.ServoConfig; its period must be this robot's;
    default: ServoConfig(period=period), the emulator's). The servo itself is `self.servo` (a ServoJ).
    """

    def __init__(
        self,
        arm: SimulatedArm,
        period: float = CB3_PERIOD,
        *,
        safety: SafetyConfig | SafetyFilter | None = None,
        realtime: bool = False,
        step_fn: Callable[[float], None] | None = None,
        kinematics=None,
        servo: ServoConfig | None = None,
        pace_clock: Clock | None = None,
    ):
        if not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0):
            raise ValueError(f"period must be a positive number of seconds, got {period!r}")
        n = period / arm.time_step
        if abs(n - round(n)) > 1e-6 or round(n) < 1:
            raise ValueError(
                f"period ({period} s) must be a whole multiple of the arm's physics step ({arm.time_step} s)"
            )
        if servo is not None and not isinstance(servo, ServoConfig):
            raise ValueError(f"servo must be a twin.robot.servo_model.ServoConfig, got {type(servo).__name__}")
        if servo is not None and abs(servo.period - period) > 1e-12:
            raise ValueError(f"servo.period ({servo.period} s) must be the robot's period ({period} s)")
        self.arm = arm
        self.period = float(period)
        self.realtime = bool(realtime)
        self.clock = SimClock(self._sim_time, self.sync)
        self.pace_clock = pace_clock if pace_clock is not None else WallClock()
        self._step = step_fn if step_fn is not None else arm.step
        if kinematics is not None:
            self.kinematics = kinematics
        if isinstance(safety, SafetyFilter):
            self.filter = safety
        else:
            self.filter = SafetyFilter(safety or SafetyConfig(), self.period, fk=self.kinematics.fk)
        self.joint_speed_caps = tuple(float(v) for v in self.filter.config.speed_caps)
        self.tcp_speed_cap = float(self.filter.config.tcp_speed_max)
        self.servo = ServoJ(servo or ServoConfig(period=self.period), arm.joint_positions())
        self._arm_caps = tuple(self.servo.config.speed_caps)  # what the emulator gives the arm's joint servo
        self._command: np.ndarray | None = None  # the last accepted servo_j target
        self._mode = "hold"  # "servo" (servoj towards _command), "stop" (ramp down), "hold"
        self._servoing = False
        self._protective_stop = False
        self._link_lost = False
        self._closed = False
        self._next_wall: float | None = None
        self.syncs = 0
        self._state = self.state()

    def _sim_time(self) -> float:
        return float(self.arm.time)

    @property
    def watchdog_trips(self) -> int:
        """Host watchdog trips so far (bridge.safety.HostWatchdog.trips)."""
        return self.filter.watchdog.trips

    # ---- state ------------------------------------------------------------------------------------------
    def state(self) -> RobotState:
        """The current state, without stepping and without raising."""
        joint_state = getattr(self.arm, "joint_state", None)  # both from one query where the arm has it
        q, qd = joint_state() if joint_state is not None else (self.arm.joint_positions(), None)
        kin = self.kinematics
        if hasattr(kin, "tcp_pose"):  # the default (twin.model.ur10_fast): plain floats
            pose = kin.tcp_pose(q)
        else:
            from twin.model.ur10 import matrix_to_pose

            pose = matrix_to_pose(np.asarray(kin.fk(np.asarray(q)), dtype=float))
        return RobotState(
            timestamp=float(self.arm.time),
            q=tuple(q),
            qd=tuple(qd if qd is not None else self.arm.joint_velocities()),
            target_q=_floats(self.servo.q),
            tcp_pose=tuple(pose),
            robot_mode=RobotMode.RUNNING,
            safety_mode=SafetyMode.PROTECTIVE_STOP if self._protective_stop else SafetyMode.NORMAL,
            runtime_state=RuntimeState.PLAYING,
            protective_stop=self._protective_stop,
        )

    @property
    def last_state(self) -> RobotState:
        return self._state

    @property
    def mode(self) -> str:
        """The setpoint generator's mode: "servo", "stop" (ramping down) or "hold"."""
        return self._mode

    # ---- Robot ------------------------------------------------------------------------------------------
    def _advance_setpoint(self) -> None:
        """One controller period of the servo model; the setpoint goes to the arm's joint servo."""
        if self._protective_stop:
            return  # held at the actual joints
        if self._mode == "servo":
            self.servo.update(self._command, self.period)
        elif self._mode == "stop":
            self.servo.brake(self.filter.config.stop_decel, self.period)
            if self.servo.at_rest:
                self._mode = "hold"
        try:
            self.arm.set_joint_targets(_floats(self.servo.q), self._arm_caps)
        except ValueError:  # a setpoint beyond a joint limit: the robot would protective-stop (as the emulator)
            self._hold_actual()
            self._protective_stop = True

    def sync(self) -> RobotState:
        """Advance exactly one period and return the state (ProtectiveStop while one is active)."""
        self.check_open("sync")
        self._check_link("sync")
        if self.realtime:
            now = self.pace_clock.now()
            if self._next_wall is None:
                self._next_wall = now
            self._next_wall += self.period
            if self._next_wall > now:
                self.pace_clock.sleep_until(self._next_wall)
            elif self._next_wall < now - self.period:  # fell behind by more than a period: re-anchor, don't burst
                self._next_wall = now
        self._advance_setpoint()
        self._step(self.period)
        self.syncs += 1
        if self._servoing:
            self.filter.watchdog.poll(self.clock.now(), self._begin_stop)
        self._state = self.state()
        if self._protective_stop:
            raise ProtectiveStop("protective stop (injected in the twin): clear it with unlock_protective_stop()")
        return self._state

    def servo_j(self, q: Sequence[float], *, lookahead_time: float | None = None, gain: float | None = None) -> None:
        """Joint target for the coming period, through the safety filter (raises SafetyViolation, no motion).

        The servo model tracks it from the next sync() on. lookahead_time / gain: None keeps the current ones
        (initially the servo config's, 0.1 s / 300), a value sets them from now on -- as RtdeRobot.servo_j does,
        so a controller gets the same servo on both backends. The first call after a watchdog trip raises
        WatchdogTripped (the stream was broken, the arm stopped)."""
        self.check_open("servo_j")
        cur_la, cur_g = self.servo.params
        lookahead_time = cur_la if lookahead_time is None else lookahead_time
        gain = cur_g if gain is None else gain
        check_servo_parameters(lookahead_time, gain)
        self._check_link("servo_j")
        self.filter.watchdog.raise_if_tripped()
        cmd = self.filter.filter(q, self._state)
        if (lookahead_time, gain) != self.servo.params:
            self.servo.set_parameters(lookahead_time, gain)
        self._command = np.array(cmd, dtype=float)
        self._mode = "servo"
        self._servoing = True
        self.filter.watchdog.feed(self.clock.now())

    def check_target(self, q: Sequence[float]) -> None:
        self.filter.check_target(q)

    def _begin_stop(self) -> None:
        """Ramp down from the current setpoint motion (at rest already: hold)."""
        self._mode = "stop" if not self.servo.at_rest else "hold"
        self._command = None
        self._servoing = False
        self.filter.reset()

    def _hold_actual(self) -> None:
        self.servo.reset(self.arm.joint_positions())
        self.arm.set_joint_targets(_floats(self.servo.q), self._arm_caps)
        self._mode = "hold"
        self._command = None
        self._servoing = False
        self.filter.reset()

    def stop(self) -> None:
        """Decelerate (the setpoint ramps down at the safety config's stop_decel) and hold where it comes to rest.

        Like stopj in the servo program: the ramp runs over the following sync() calls. Closed: nothing to do."""
        if self._closed:
            return
        if self._mode == "servo":
            self._begin_stop()
        else:
            self._servoing = False
            self._command = None
            self.filter.reset()

    def close(self) -> None:
        """No more syncs: the arm's own servo is left on the ramp's stopping point (clipped to the joint
        limits), so a scene stepped on afterwards still sees the arm come to rest."""
        if self._closed:
            return
        self._park()
        self._closed = True

    def _park(self) -> None:
        """Nobody syncs any more: leave the arm's own servo on the stop ramp's resting point (within the limits)."""
        c = self.filter.config
        if not self.servo.at_rest:
            target = braking_target(self.servo.q, self.servo.qd, c.stop_decel)
            target = np.clip(target, c.joint_min, c.joint_max)
            try:
                self.arm.set_joint_targets(tuple(float(v) for v in target), self._arm_caps)
            except ValueError:
                pass
        self._mode = "hold"
        self._servoing = False
        self._command = None
        self.filter.reset()

    def reset_setpoint(self) -> None:
        """The arm was put somewhere by other means (arm.reset_joints, a scene reset): make the setpoint its
        joints, at rest, and forget the stream (otherwise the next sync() servos it back to the old setpoint,
        as a controller would)."""
        self.check_open("reset_setpoint")
        self._hold_actual()
        self._state = self.state()

    # ---- fault injection (dry runs, tests) --------------------------------------------------------------
    def trigger_protective_stop(self) -> None:
        """The controller halts the arm where it is (setpoint := actual joints) and reports a protective stop."""
        self._hold_actual()
        self._protective_stop = True
        self._state = self.state()

    def unlock_protective_stop(self) -> None:
        self._protective_stop = False
        self._state = self.state()

    def trigger_link_lost(self) -> None:
        """The link drops: sync() and servo_j raise LinkLost until restore_link(); the arm brakes to rest."""
        self._park()
        self._link_lost = True

    def restore_link(self) -> None:
        """The link is back: the setpoint is the arm's joints, at rest (the stream starts again from there)."""
        self._link_lost = False
        self._hold_actual()
        self._state = self.state()

    def _check_link(self, what: str) -> None:
        if self._link_lost:
            raise LinkLost(f"{what}: link lost (injected in the twin): restore it with restore_link()")


__all__ = ["PyBulletRobot", "braking_target", "check_servo_parameters"]
