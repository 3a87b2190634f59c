"""`StreamingRobot`: blocking move_j / move_l built on a backend's streaming sync() + servo_j().

A backend (bridge.pybullet_backend.PyBulletRobot, bridge.rtde.backend.RtdeRobot) implements

    period                 control period, s
    clock                  the robot's time (twin.robot.clock: wall time live, simulation time on the twin)
    sync() -> RobotState   block one period, return the state (raise a RobotError when the robot cannot move)
    servo_j(q, *, lookahead_time=None, gain=None)
                           the joint target for the coming period (through the safety filter); None keeps
                           the backend's current lookahead_time / gain (twin.robot.interfaces.Robot)
    stop(), close()        after close(), `check_open` makes every other call raise RobotClosed

and optionally `check_target(q)` (static safety checks of a move's goal before the move starts) and
`joint_speed_caps` (per-joint caps, rad/s, that a move's profile must respect).

move_j streams the synchronised joint trajectory of twin.robot.trajectory (trapezoid by default, quintic on request),
one sample per period, then keeps sending the goal until the arm has settled there. move_l streams a Cartesian
straight line with orientation slerp; the whole joint path (ik_nearest per period, seeded with the previous
solution) is computed and checked before anything moves. Both give up with RobotTimeout after `timeout`
seconds of robot time (counted in periods, so a simulation and the real clock behave alike). Any RobotError in
between stops the arm (best effort) and propagates unchanged.

Pure: imports no pybullet. The kinematics and the default speed caps are twin.model.ur10's (the UR10's one source).
"""
from __future__ import annotations

import abc
import math
from typing import Any, Sequence

import numpy as np

from twin.model import ur10, ur10_fast
from twin.robot.interfaces import Clock, RobotClosed, RobotError, RobotState, RobotTimeout, SafetyViolation
from twin.robot.trajectory import JointTrajectory, LineTrajectory, joint_path_for_line, positive_number


class UnreachableMove(SafetyViolation, ValueError):
    """A move_l whose line cannot be followed (no IK, singularity, too fast): refused before moving."""


class StreamingRobot(abc.ABC):
    """Base class: subclasses supply the streaming primitives, this class the blocking moves."""

    period: float
    #: the robot's time (set by the backend)
    clock: Clock
    #: per-joint speed caps the move profiles respect, rad/s (backends set it from their safety config; if one
    #: gives none, the UR10's joint speed maxima, twin.model.ur10.UR10.qd_max)
    joint_speed_caps: tuple[float, ...] = ur10.UR10.qd_max
    #: TCP speed cap the joint moves respect (m/s; None: none); backends set it from their safety config
    tcp_speed_cap: float | None = None
    #: a move has arrived when every joint is within this of the goal (rad) ...
    settle_position_tol: float = 2e-3
    #: ... and every joint is slower than this (rad/s)
    settle_velocity_tol: float = 2e-2
    #: robot time allowed after the profile ends for the arm to settle, s
    settle_time: float = 2.0
    #: margin on the speed caps when planning (sampling and rounding must never touch the filter's limit)
    plan_speed_margin: float = 0.98

    _kinematics: Any = None
    _closed: bool = False

    # ---- streaming primitives (the backend's) -------------------------------------------------------------
    @abc.abstractmethod
    def sync(self) -> RobotState: ...

    @abc.abstractmethod
    def servo_j(
        self, q: Sequence[float], *, lookahead_time: float | None = None, gain: float | None = None
    ) -> None: ...

    @abc.abstractmethod
    def stop(self) -> None: ...

    @abc.abstractmethod
    def close(self) -> None: ...

    def check_target(self, q: Sequence[float]) -> None:
        """Static checks of a goal (joint limits, workspace); the backends route this to their safety filter."""

    @property
    def closed(self) -> bool:
        return self._closed

    def check_open(self, what: str) -> None:
        """RobotClosed (a RobotError) once the robot is closed: `what` names the call refused."""
        if self._closed:
            raise RobotClosed(f"{what}: the robot is closed")

    # ---- kinematics ---------------------------------------------------------------------------------------
    @property
    def kinematics(self):
        """An object with fk(q) -> 4x4, ik_nearest(T, q_ref) -> q, pose_to_matrix(x, y, z, rx, ry, rz) -> 4x4
        (default: twin.model.ur10_fast, the UR10's closed forms in plain floats, equal to twin.model.ur10's to
        1e-12 and about ten times cheaper on one configuration)."""
        if self._kinematics is None:
            self._kinematics = ur10_fast
        return self._kinematics

    @kinematics.setter
    def kinematics(self, k) -> None:
        self._kinematics = k

    # ---- blocking moves -----------------------------------------------------------------------------------
    def _caps(self, speed: float) -> np.ndarray:
        caps = np.asarray(self.joint_speed_caps, dtype=float) * self.plan_speed_margin
        return np.minimum(caps, speed)

    @staticmethod
    def _start(state: RobotState) -> np.ndarray:
        """Where a new move starts: the controller's current target (continuous with what it executes)."""
        t = np.asarray(state.target_q, dtype=float)
        if t.shape == (6,) and np.all(np.isfinite(t)):
            return t
        return np.asarray(state.q, dtype=float)

    def _timeout(self, duration: float, timeout: float | None) -> int:
        if timeout is None:
            timeout = duration + self.settle_time
        timeout = positive_number("timeout", timeout)
        return max(1, math.ceil(timeout / self.period - 1e-9))

    def _settled(self, state: RobotState, goal: np.ndarray) -> bool:
        err = np.max(np.abs(np.asarray(state.q) - goal))
        vel = np.max(np.abs(np.asarray(state.qd)))
        return bool(err <= self.settle_position_tol and vel <= self.settle_velocity_tol)

    def stream(self, path: np.ndarray, goal: np.ndarray, max_periods: int, what: str, **servo_kw) -> RobotState:
        """Send path[k] each period, then `goal` until settled; RobotTimeout after max_periods periods."""
        n = 0
        try:
            state = None
            for q in path:
                if n >= max_periods:
                    break
                state = self.sync()
                self.servo_j(q, **servo_kw)
                n += 1
            while n < max_periods:
                state = self.sync()
                if self._settled(state, goal):
                    return state
                self.servo_j(goal, **servo_kw)
                n += 1
        except RobotError:
            try:
                self.stop()
            except RobotError:
                pass
            raise
        err = float("nan") if state is None else float(np.max(np.abs(np.asarray(state.q) - goal)))
        try:
            self.stop()
        except RobotError:
            pass
        raise RobotTimeout(
            f"{what} did not settle within {max_periods * self.period:.3f} s (max joint error {err:.4f} rad, "
            f"tolerance {self.settle_position_tol} rad)"
        )

    def move_j(
        self,
        q: Sequence[float],
        speed: float = 1.05,
        accel: float = 1.4,
        *,
        profile: str = "trapezoid",
        timeout: float | None = None,
    ) -> RobotState:
        """Move to joint position q (rad) with the leading joint at most `speed` rad/s, `accel` rad/s^2.

        Every joint is also kept under `joint_speed_caps`. Returns the state once the arm has settled.
        """
        self.check_open("move_j")
        speed = positive_number("speed", speed)
        accel = positive_number("accel", accel)
        goal = np.asarray(q, dtype=float).reshape(-1)
        if goal.shape != (6,):
            raise ValueError(f"q must have 6 joint values, got {goal.size}")
        if not np.all(np.isfinite(goal)):
            raise ValueError(f"q must be finite joint values (rad), got {goal.tolist()}")
        self.check_target(goal)
        state = self.sync()
        traj, path = self.joint_path(self._start(state), goal, speed, accel, profile=profile)
        return self.stream(path, goal, self._timeout(traj.duration, timeout), "move_j")

    def _tcp_speed(self, start: np.ndarray, path: np.ndarray) -> float:
        fk = self.kinematics.fk
        pts = np.array([np.asarray(fk(q), dtype=float)[:3, 3] for q in np.vstack([start, path])])
        return float(np.max(np.linalg.norm(np.diff(pts, axis=0), axis=1))) / self.period if len(pts) > 1 else 0.0

    def joint_path(
        self, start_q: Sequence[float], goal: Sequence[float], speed: float, accel: float, *, profile: str = "trapezoid"
    ) -> tuple[JointTrajectory, np.ndarray]:
        """The synchronised joint trajectory and its per-period samples, slowed if needed so the TCP stays under
        `tcp_speed_cap` (the joint profile is time-scaled by k: speeds x k, accelerations x k^2)."""
        start = np.asarray(start_q, dtype=float)
        caps = self._caps(speed)
        traj = JointTrajectory(start, goal, caps, accel, profile=profile)
        path = traj.samples(self.period)
        if self.tcp_speed_cap is None:
            return traj, path
        target = self.tcp_speed_cap * self.plan_speed_margin
        for _ in range(6):
            v = self._tcp_speed(start, path)
            if v <= target:
                return traj, path
            k = 0.97 * target / v
            caps, accel = caps * k, accel * k * k
            traj = JointTrajectory(start, goal, caps, accel, profile=profile)
            path = traj.samples(self.period)
        raise UnreachableMove(
            f"move_j: could not keep the TCP under tcp_speed_cap {self.tcp_speed_cap} m/s (peak {v:.3f} m/s)"
        )

    def line_path(
        self,
        start_q: Sequence[float],
        pose: Sequence[float],
        speed: float = 0.25,
        accel: float = 1.2,
        *,
        angular_speed: float = 1.05,
        angular_accel: float = 1.4,
        profile: str = "trapezoid",
    ) -> tuple[LineTrajectory, np.ndarray]:
        """The line from FK(start_q) to `pose` and its joint path (one row per period), checked, nothing sent."""
        kin = self.kinematics
        t0 = np.asarray(kin.fk(np.asarray(start_q, dtype=float)), dtype=float)
        t1 = np.asarray(kin.pose_to_matrix(*(float(v) for v in pose)), dtype=float)
        line = LineTrajectory(t0, t1, speed, accel, angular_speed, angular_accel, profile=profile)
        max_step = np.asarray(self.joint_speed_caps, dtype=float) * self.plan_speed_margin * self.period
        try:
            path = joint_path_for_line(line, self.period, start_q, kin.ik_nearest, max_step=max_step)
        except ValueError as exc:
            raise UnreachableMove(str(exc)) from None
        return line, path

    def move_l(
        self,
        pose: Sequence[float],
        speed: float = 0.25,
        accel: float = 1.2,
        *,
        angular_speed: float = 1.05,
        angular_accel: float = 1.4,
        profile: str = "trapezoid",
        timeout: float | None = None,
    ) -> RobotState:
        """Move the TCP on a straight line to pose (x, y, z, rx, ry, rz) in the base frame, speed m/s, accel m/s^2."""
        self.check_open("move_l")
        p = np.asarray(pose, dtype=float).reshape(-1)
        if p.shape != (6,) or not np.all(np.isfinite(p)):
            raise ValueError(f"pose must be 6 finite numbers (x, y, z, rx, ry, rz), got {list(pose)!r}")
        speed = positive_number("speed", speed)
        accel = positive_number("accel", accel)
        state = self.sync()
        start = self._start(state)
        line, path = self.line_path(
            start, p, speed, accel, angular_speed=angular_speed, angular_accel=angular_accel, profile=profile
        )
        goal = path[-1]
        self.check_target(goal)
        return self.stream(path, goal, self._timeout(line.duration, timeout), "move_l")


__all__ = ["StreamingRobot", "UnreachableMove"]
