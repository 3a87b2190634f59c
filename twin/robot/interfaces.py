"""The small interfaces the controller talks to: robot, IMU, clock (and the simulated arm the twin provides).

The controller is written against these and nothing else, so the identical controller runs on the PyBullet
twin (bridge.pybullet_backend) and on a UR10 over RTDE (bridge.rtde.backend). twin/ defines them; bridge/
implements them; twin never imports bridge.

Units: SI and radians. Joint vectors are 6-tuples ordered base, shoulder, elbow, wrist1, wrist2, wrist3.
tcp_pose is (x, y, z, rx, ry, rz) in the robot base frame, rotation as a rotation vector (UR convention).
"""
from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Iterator, Protocol, Sequence, runtime_checkable

CB3_PERIOD = 0.008  # s, 125 Hz (controller major version <= 3)
E_SERIES_PERIOD = 0.002  # s, 500 Hz


class RobotMode(enum.IntEnum):
    """UR robot_mode (RTDE output 'robot_mode')."""

    NO_CONTROLLER = -1
    DISCONNECTED = 0
    CONFIRM_SAFETY = 1
    BOOTING = 2
    POWER_OFF = 3
    POWER_ON = 4
    IDLE = 5
    BACKDRIVE = 6
    RUNNING = 7
    UPDATING_FIRMWARE = 8


class SafetyMode(enum.IntEnum):
    """UR safety_mode (RTDE output 'safety_mode')."""

    NORMAL = 1
    REDUCED = 2
    PROTECTIVE_STOP = 3
    RECOVERY = 4
    SAFEGUARD_STOP = 5
    SYSTEM_EMERGENCY_STOP = 6
    ROBOT_EMERGENCY_STOP = 7
    VIOLATION = 8
    FAULT = 9


class RuntimeState(enum.IntEnum):
    """UR runtime_state (RTDE output 'runtime_state')."""

    STOPPING = 0
    STOPPED = 1
    PLAYING = 2
    PAUSING = 3
    PAUSED = 4
    RESUMING = 5


# ---- errors ------------------------------------------------------------------------------------------------
class RobotError(RuntimeError):
    """Base class of every robot-side failure the controller must handle."""


class RobotClosed(RobotError):
    """The robot was closed: it takes no more syncs or commands (stop() and close() do nothing then)."""


class ProtectiveStop(RobotError):
    """The controller reports a protective (or emergency) stop; cleared only via the dashboard."""


class NotRunning(RobotError):
    """The arm cannot take motion: robot_mode is not RUNNING, or runtime_state is not PLAYING."""


class LinkLost(RobotError):
    """The data link to the robot dropped or stalled."""


class RobotTimeout(RobotError):
    """A blocking motion did not finish in time."""


class SafetyViolation(RobotError):
    """The safety filter refused a command (NaN, limit, jump, workspace)."""


class WatchdogTripped(SafetyViolation):
    """The host watchdog stopped the arm: no command came for its timeout while streaming. Raised once, by the
    next servo_j (the stream was broken); the one after is measured from the held target again."""


# ---- robot -------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RobotState:
    """One control period's view of the robot, as returned by `Robot.sync()`."""

    timestamp: float  # controller (or simulation) time, s
    q: tuple[float, ...]  # actual joint positions, rad
    qd: tuple[float, ...]  # actual joint velocities, rad/s
    target_q: tuple[float, ...]  # the controller's current joint target, rad
    tcp_pose: tuple[float, ...]  # actual TCP pose (x, y, z, rx, ry, rz), base frame
    robot_mode: int = RobotMode.RUNNING
    safety_mode: int = SafetyMode.NORMAL
    runtime_state: int = RuntimeState.PLAYING
    protective_stop: bool = False
    emergency_stop: bool = False

    @property
    def can_move(self) -> bool:
        return (
            self.robot_mode == RobotMode.RUNNING
            and self.safety_mode == SafetyMode.NORMAL
            and self.runtime_state == RuntimeState.PLAYING
            and not self.protective_stop
            and not self.emergency_stop
        )


@runtime_checkable
class Robot(Protocol):
    """A clock-driven robot. `sync()` blocks one control period and returns the state.

    Streaming: call `servo_j(q)` once per period after `sync()`. `stop()` decelerates and holds.
    Blocking `move_j` / `move_l` are built on the streaming calls (see twin.robot.trajectory / StreamingRobot).
    `clock` is the robot's time (wall time on the UR10, simulation time on the twin: twin.robot.clock), the
    one a controller paces and times out on, so it is right on both.

    Every failure of the robot is a RobotError subclass: ProtectiveStop, NotRunning, LinkLost, RobotTimeout,
    SafetyViolation (WatchdogTripped after a host watchdog trip), RobotClosed after close() (then stop() and
    close() do nothing). A malformed argument (wrong length, a servoj gain outside 100-2000) is a ValueError,
    a programming error rather than a failure of the robot.
    """

    period: float
    clock: Clock

    def sync(self) -> RobotState: ...

    def servo_j(self, q: Sequence[float], *, lookahead_time: float | None = None, gain: float | None = None) -> None:
        """Stream one joint target (call once per period after sync()). lookahead_time / gain: None keeps the
        backend's current value (initially 0.1 s / 300). Both backends run the same servoj law
        (twin.robot.servo_model), so the setpoint lags the stream identically on the twin and on the UR10."""
        ...

    def stop(self) -> None: ...

    def move_j(self, q: Sequence[float], speed: float = 1.05, accel: float = 1.4) -> RobotState: ...

    def move_l(self, pose: Sequence[float], speed: float = 0.25, accel: float = 1.2) -> RobotState: ...

    def close(self) -> None: ...


# ---- IMU ---------------------------------------------------------------------------------------------------
class ImuError(RuntimeError):
    """Base class of every IMU-side failure (its own hierarchy: an IMU is not the robot)."""


class ImuLinkLost(ImuError):
    """The IMU's port could not be opened, or was lost and could not be reopened within the retry budget."""


class ImuClosed(ImuError):
    """The IMU was closed: read() raises this, samples() ends."""


@dataclass(frozen=True)
class ImuSample:
    """One IMU sample, in the BNO055 convention (IMUPLUS: heading relative)."""

    seq: int  # device's wrapping sequence counter
    t_device: float  # device clock, s (micros()/1e6, unwrapped)
    t_host: float  # host arrival time, s (time.monotonic() or simulation time)
    quat: tuple[float, float, float, float]  # (w, x, y, z) sensor-to-world
    gyro: tuple[float, float, float]  # rad/s, sensor frame
    accel: tuple[float, float, float]  # m/s^2, sensor frame (includes gravity reaction: +g up at rest)
    calib: int = 0  # BNO055 CALIB_STAT byte


@runtime_checkable
class Imu(Protocol):
    """A source of IMU samples (serial reader, simulated IMU, replayed log).

    read() returns the oldest sample, or None when none came within `timeout`; it raises ImuLinkLost when the
    link is gone for good and ImuClosed after close(). samples() yields until close(). Every failure is an
    ImuError subclass."""

    def read(self, timeout: float | None = None) -> ImuSample | None: ...

    def samples(self) -> Iterator[ImuSample]: ...

    def close(self) -> None: ...


# ---- clock -------------------------------------------------------------------------------------------------
@runtime_checkable
class Clock(Protocol):
    """Time as the controller sees it: wall time on the robot, simulation time in the twin
    (implementations: twin.robot.clock.WallClock, SimClock). now() in seconds; sleep_until(t) returns once
    now() >= t (at once if t has passed)."""

    def now(self) -> float: ...

    def sleep_until(self, t: float) -> None: ...


# ---- the twin's simulated arm (what bridge's PyBullet backend and the RTDE emulator drive) -------------------
@runtime_checkable
class SimulatedArm(Protocol):
    """A simulated UR10 whose time advances only when stepped.

    "set" a motor target vs "reset" a state are kept apart (pybullet_industrial style).
    """

    time_step: float  # physics step, s (1 kHz by default)

    @property
    def time(self) -> float: ...

    def set_joint_targets(self, q: Sequence[float], qd_max: Sequence[float] | None = None) -> None: ...

    def reset_joints(self, q: Sequence[float]) -> None: ...

    def joint_positions(self) -> tuple[float, ...]: ...

    def joint_velocities(self) -> tuple[float, ...]: ...

    def step(self, duration: float) -> None: ...
