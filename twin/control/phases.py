"""What the controller's state machine is in, why it stopped, what it returns, and where it logs: the phases
(HOLD / SWING_UP / WALK / FINISH / ABORT / DONE), the stop reasons (and which of them are faults), the
ControllerResult a run returns, and the RunLog protocol (twin.runs.RunWriter keeps one; NullLog keeps nothing).
Split out of twin.control.controller so that the loop reads as the loop. No imports beyond the standard library.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any, Protocol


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


class NullLog:
    """A RunLog that keeps nothing."""

    def signal(self, row: dict) -> None:
        pass

    def event(self, kind: str, t: float, **data: Any) -> None:
        pass


@dataclass
class ControllerResult:
    stopped_because: str = ""
    fault: bool = False
    message: str = ""
    steps: int = 0  # zeros that ended a step while walking
    swing_up_steps: int = 0
    t_release: float | None = None  # host time the walk began (release / swing-up start)
    t_end: float | None = None
    arrivals: list[float] = field(default_factory=list)  # rad, |phi| at each step-ending zero (estimated)
    amplitudes: list[float] = field(default_factory=list)  # rad, each side's extreme while walking (estimated)
    step_zero_times: list[float] = field(default_factory=list)  # host time of each step-ending zero
    relocations: list[dict] = field(default_factory=list)
    apex_waypoints: list[list[float]] = field(default_factory=list)  # world apex held during each step
    contacts: list[list[float]] = field(default_factory=list)  # world contact estimate at each zero
    cost_per_period_s: list[float] = field(default_factory=list)
    estimator_stats: Any = None  # twin.estimation.estimator.EstimatorStats (live counters)


__all__ = ["FAULTS", "ControllerResult", "NullLog", "Phase", "RunLog", "StopReason"]
