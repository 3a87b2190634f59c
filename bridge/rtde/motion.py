"""The emulated UR controller's joint setpoint generator: one setpoint per controller period.

Why a module of its own: this is the part of a UR controller between the running script and the joint servos
(what movej, movel, servoj, speedj and stopj do to `target_q`), and it needs neither sockets, nor threads, nor
the robot's safety state. bridge.rtde.emulator.UrEmulator steps it once per period; the register protocols
(bridge.rtde.ur_rtde_protocol, bridge.rtde.script) command it; tests drive it alone against analytic profiles.

Kinematics and speed limits are the one source of the UR10's facts, twin.model.ur10 (docs/sources.md s5):
`ur10.fk` / `ur10.ik_nearest` for movel, `ur10.UR10.qd_max` for every speed cap.
"""
from __future__ import annotations

import enum
import math
from typing import Sequence

import numpy as np

from twin.model import ur10
from twin.robot.servo_model import SERVO_ACCEL_MAX, ServoConfig, ServoJ
from twin.robot.trajectory import JointTrajectory, LineTrajectory, joint_path_for_line

#: the UR10's joint speed maxima, rad/s (twin.model.ur10.UR10.qd_max: the one source)
QD_MAX = np.array(ur10.UR10.qd_max)
#: rad/s^2 for every program stop the controller makes by itself (dashboard stop/pause, stop script, RTDE
#: watchdog). The real controller's ramp is not published; this is the emulator's assumption.
PROGRAM_STOP_DECEL = 10.0
#: speedj's acceleration when the script gives none (a value <= 0), rad/s^2: the emulator's fallback
SPEEDJ_DEFAULT_ACCEL = 1.4


class MotionMode(enum.Enum):
    """What the setpoint generator is doing this period."""

    HOLD = "hold"  # setpoint fixed, speed zero
    MOVEJ = "movej"  # a synchronised joint trapezoid (twin.robot.trajectory.JointTrajectory)
    MOVEL = "movel"  # a TCP line, as a joint path (twin.robot.trajectory.joint_path_for_line)
    SERVOJ = "servoj"  # tracking a streamed target through twin.robot.servo_model.ServoJ
    SPEEDJ = "speedj"  # ramping to a joint velocity
    STOP = "stop"  # ramping the speed to zero (ServoJ.brake), then HOLD


class MotionGenerator:
    """What the UR controller does between the script and the joints: one setpoint per period.

    Modes (`MotionMode`): HOLD, MOVEJ / MOVEL (trajectories of twin.robot.trajectory), SERVOJ (track the streamed
    target through twin.robot.servo_model.ServoJ), SPEEDJ (ramp to a joint velocity with the given
    acceleration), STOP (ramp the velocity to zero with the given deceleration: ServoJ.brake, then HOLD).

    servoj is twin.robot.servo_model's law (an approximation of UR's: a critically damped second-order filter per joint
    of lag lookahead_time + 1/gain, exact in discrete time, capped at the joint speed and `servo_accel_max`, a
    fixed target never passed; see that module). bridge.pybullet_backend.PyBulletRobot runs the same ServoJ, so
    a servo stream gives the same target_q sequence on the twin and on the emulator.

    The state `q`, `qd`, `qdd` (the setpoint, published as target_q / target_qd / target_qdd) is the ServoJ's
    state (`self.servo`), shared by every mode.
    """

    def __init__(self, q0: Sequence[float], period: float, *, servo_accel_max: float = SERVO_ACCEL_MAX):
        if not (isinstance(servo_accel_max, (int, float)) and math.isfinite(servo_accel_max) and servo_accel_max > 0):
            raise ValueError(f"servo_accel_max must be > 0 rad/s^2, got {servo_accel_max!r}")
        if not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0):
            raise ValueError(f"period must be > 0 s, got {period!r}")
        self.period = float(period)
        self.servo_accel_max = float(servo_accel_max)
        self.servo = ServoJ(ServoConfig(period=self.period, speed_caps=tuple(QD_MAX), accel_max=self.servo_accel_max),
                            q0)
        self.mode = MotionMode.HOLD
        self.goal: np.ndarray | None = None  # the final joint target of a movej/movel
        self._traj: JointTrajectory | None = None  # MOVEJ's profile
        self._t = 0.0  # time into MOVEJ's profile, s
        self._path: np.ndarray | None = None  # MOVEL's joint path, one row per period
        self._k = 0  # next row of MOVEL's path
        self._target = self.q.copy()  # SERVOJ's target
        self._speed = np.zeros(6)  # SPEEDJ's target velocity
        self._accel = SPEEDJ_DEFAULT_ACCEL  # SPEEDJ's acceleration, STOP's deceleration

    # the setpoint state is the servo's
    @property
    def q(self) -> np.ndarray:
        return self.servo.q

    @q.setter
    def q(self, v) -> None:
        self.servo.q = np.array(v, dtype=float)

    @property
    def qd(self) -> np.ndarray:
        return self.servo.qd

    @qd.setter
    def qd(self, v) -> None:
        self.servo.qd = np.array(v, dtype=float)

    @property
    def qdd(self) -> np.ndarray:
        return self.servo.qdd

    @qdd.setter
    def qdd(self, v) -> None:
        self.servo.qdd = np.array(v, dtype=float)

    @property
    def servo_params(self) -> tuple[float, float]:
        return self.servo.params

    @property
    def servo_lag(self) -> float:
        return self.servo.lag

    @property
    def moving_to_goal(self) -> bool:
        return self.mode in (MotionMode.MOVEJ, MotionMode.MOVEL)

    def hold(self, q: Sequence[float] | None = None) -> None:
        if q is not None:
            self.q = np.array(q, dtype=float)
        self.qd[:] = 0.0
        self.qdd[:] = 0.0
        self.mode = MotionMode.HOLD
        self.goal = None

    def movej(self, q: Sequence[float], speed: float, accel: float) -> None:
        q = np.asarray(q, dtype=float)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise ValueError(f"movej: target must be 6 finite joint angles, got {q!r}")
        if not (speed > 0 and accel > 0):
            raise ValueError(f"movej: speed and acceleration must be > 0, got {speed}, {accel}")
        self._traj = JointTrajectory(self.q, q, np.minimum(speed, QD_MAX), accel)
        self._t = 0.0
        self.goal = q.copy()
        self.mode = MotionMode.MOVEJ

    def movel(self, pose: Sequence[float], speed: float, accel: float) -> None:
        """A straight TCP line to `pose` (x, y, z, rx, ry, rz): ValueError if it is unreachable or too fast."""
        if not (speed > 0 and accel > 0):
            raise ValueError(f"movel: speed and acceleration must be > 0, got {speed}, {accel}")
        line = LineTrajectory(ur10.fk(self.q), ur10.pose_to_matrix(*pose), speed, accel)
        path = joint_path_for_line(line, self.period, self.q, ur10.ik_nearest, max_step=QD_MAX * self.period)
        self._path = path
        self._k = 0
        self.goal = path[-1].copy()
        self.mode = MotionMode.MOVEL

    def set_servo_parameters(self, lookahead_time: float, gain: float) -> None:
        """servoj's (lookahead_time, gain) from now on; ValueError outside the controller's ranges."""
        try:
            self.servo.set_parameters(lookahead_time, gain)
        except ValueError as exc:
            raise ValueError(f"servoj: {exc}") from None

    def servoj(self, q: Sequence[float], lookahead_time: float = 0.1, gain: float = 300.0) -> None:
        q = np.asarray(q, dtype=float)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise ValueError(f"servoj: target must be 6 finite joint angles, got {q!r}")
        if (lookahead_time, gain) != self.servo.params:
            self.set_servo_parameters(lookahead_time, gain)
        self._target = q.copy()
        self.goal = None
        self.mode = MotionMode.SERVOJ

    def speedj(self, qd: Sequence[float], accel: float) -> None:
        qd = np.asarray(qd, dtype=float)
        if qd.shape != (6,) or not np.all(np.isfinite(qd)):
            raise ValueError(f"speedj: velocity must be 6 finite joint speeds, got {qd!r}")
        self._speed = np.clip(qd, -QD_MAX, QD_MAX)
        self._accel = accel if accel > 0 else SPEEDJ_DEFAULT_ACCEL
        self.goal = None
        self.mode = MotionMode.SPEEDJ

    def stop(self, decel: float) -> None:
        """Ramp every joint's speed to zero at `decel` rad/s^2 (ServoJ.brake), then hold."""
        self._accel = decel if decel > 0 else PROGRAM_STOP_DECEL
        self._speed = np.zeros(6)
        self.goal = None
        self.mode = MotionMode.STOP if np.any(self.qd != 0.0) else MotionMode.HOLD

    def step(self) -> None:
        """Advance the setpoint by one period in the current mode."""
        T = self.period
        q_prev, qd_prev = self.q.copy(), self.qd.copy()
        if self.mode is MotionMode.MOVEJ:
            self._t += T
            q, qd, qdd = self._traj.at(self._t)
            self.q, self.qd, self.qdd = q, qd, qdd
            if self._t >= self._traj.duration:
                self.q = self._traj.q1.copy()
                self.qd[:] = 0.0
                self.qdd[:] = 0.0
                self.mode = MotionMode.HOLD
            return
        if self.mode is MotionMode.MOVEL:
            if self._k < len(self._path):
                self.q = self._path[self._k].copy()
                self._k += 1
            if self._k >= len(self._path):
                self.mode = MotionMode.HOLD
                self.qd[:] = 0.0
                self.qdd[:] = 0.0
                return
        elif self.mode is MotionMode.SERVOJ:
            self.servo.update(self._target, T)
            return
        elif self.mode is MotionMode.STOP:
            self.servo.brake(self._accel, T)
            if self.servo.at_rest:
                self.mode = MotionMode.HOLD
            return
        elif self.mode is MotionMode.SPEEDJ:
            dv = np.clip(self._speed - self.qd, -self._accel * T, self._accel * T)
            self.qd = self.qd + dv
            self.q = self.q + self.qd * T
            self.qdd = dv / T
            return
        # HOLD, and MOVEL's path rows: speed and acceleration by finite differences
        self.qd = (self.q - q_prev) / T
        self.qdd = (self.qd - qd_prev) / T


__all__ = ["MotionGenerator", "MotionMode", "PROGRAM_STOP_DECEL", "QD_MAX", "SPEEDJ_DEFAULT_ACCEL"]
