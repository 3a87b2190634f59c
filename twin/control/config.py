"""The controller's configuration: the gait (twin.model.gait.GaitConfig) plus where the robot stands, how the
end-effector holds the apex, supervision limits and the start procedures. Frozen; TOML via twin.config.

Frames. The controller commands the arm in the robot's base frame and reasons about the object in the world
(floor) frame: z up, the floor at z = 0. `Workcell` says where the base stands in that frame (a pedestal height
and a yaw), and where the apex is on the tool: the centre of the cage's hole, `tcp_offset` in tool0's frame.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from twin.config import finite_tuple
from twin.model.gait import GaitConfig

ARMS = ("ur10", "ur10e")


def _pos(name: str, v, lo: float = 0.0, hi: float = math.inf) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo < v <= hi:
        raise ValueError(f"controller {name} must be a number in ({lo}, {hi}], got {v!r}")
    return float(v)


@dataclass(frozen=True)
class Workcell:
    """The robot base in the world and the apex on the tool."""

    base_position: tuple[float, float, float] = (0.0, -0.9, 1.0)  # m, robot base origin in the world
    base_yaw: float = math.pi / 2  # rad about +z
    tcp_offset: tuple[float, float, float] = (0.0, 0.0, 0.2)  # m, hole centre (the apex) in tool0's frame
    floor_height: float = 0.0  # m, the plane the rim rolls on (the twin: its 1 mm edge rounding)
    arm: str = "ur10"  # "ur10" (CB3) or "ur10e"
    reach: float = 1.20  # m, largest distance from the shoulder the apex may be asked to go to (UR10: ~1.3)
    cage_clearance: float = 0.0255  # m, (hole - rod diameter) / 2: 6 cm hole, 0.9 cm rod (docs/sources.md s2)
    # s, how far the arm's joints trail the servo setpoint (its joint servo); the stream is fed ahead by the
    # servoj lag plus this. The twin's arm: about 10 ms (measured); a UR10's own tracking, to be measured there
    arm_lag: float = 0.01
    #: m, the half extents along world x and y of what the arm stands on (a box centred under the base, from the
    #: floor up: the twin's pedestal, SceneConfig.pedestal_half_size); None: nothing on the floor to keep clear of
    pedestal_half_size: tuple[float, float] | None = (0.15, 0.15)
    #: m, the nearest the object (rim and rod) may be planned to come to that box (twin.control.workspace):
    #: a walk that would come nearer stops (the controller, at the zero before) or is refused (before any motion).
    #: In the twin a 100-step walk's rim ran into the pedestal's corner unnoticed and the rocking collapsed
    pedestal_margin: float = 0.03

    def __post_init__(self):
        object.__setattr__(self, "base_position", finite_tuple(self.base_position, 3, "workcell base_position"))
        object.__setattr__(self, "tcp_offset", finite_tuple(self.tcp_offset, 3, "workcell tcp_offset"))
        if not math.isfinite(self.base_yaw):
            raise ValueError(f"workcell base_yaw must be finite, got {self.base_yaw!r}")
        if not math.isfinite(self.floor_height):
            raise ValueError(f"workcell floor_height must be finite, got {self.floor_height!r}")
        if self.arm not in ARMS:
            raise ValueError(f"workcell arm must be one of {ARMS}, got {self.arm!r}")
        _pos("workcell reach (m)", self.reach, 0.0, 1.4)
        if not (math.isfinite(self.cage_clearance) and 0.0 <= self.cage_clearance < 0.2):
            raise ValueError(f"workcell cage_clearance must be in [0, 0.2) m, got {self.cage_clearance!r}")
        if not (math.isfinite(self.arm_lag) and 0.0 <= self.arm_lag < 0.5):
            raise ValueError(f"workcell arm_lag must be in [0, 0.5) s, got {self.arm_lag!r}")
        if self.pedestal_half_size is not None:
            hs = finite_tuple(self.pedestal_half_size, 2, "workcell pedestal_half_size")
            if min(hs) <= 0:
                raise ValueError(f"workcell pedestal_half_size must be two positive half extents (m) or absent, "
                                 f"got {self.pedestal_half_size!r}")
            object.__setattr__(self, "pedestal_half_size", hs)
        if not (isinstance(self.pedestal_margin, (int, float)) and not isinstance(self.pedestal_margin, bool)
                and math.isfinite(self.pedestal_margin) and 0.0 <= self.pedestal_margin < 1.0):
            raise ValueError(f"workcell pedestal_margin must be in [0, 1) m, got {self.pedestal_margin!r}")

    def world_from_base(self) -> np.ndarray:
        c, s = math.cos(self.base_yaw), math.sin(self.base_yaw)
        t = np.eye(4)
        t[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
        t[:3, 3] = self.base_position
        return t


@dataclass(frozen=True)
class SupervisorConfig:
    """When to stop. Seconds, radians, metres."""

    #: s without an IMU sample (5 of the BNO055's 10 ms samples): stop the arm. The issue's limit; 30 ms stopped
    #: emulated live runs on gaps of 30-40 ms that the 2-core machine makes in a 100 Hz TCP stream
    imu_timeout: float = 0.05
    tilt_margin: float = math.radians(12.0)  # |theta - equilibrium tilt| beyond this: the object falls
    phi_max: float = math.radians(40.0)  # |phi| beyond this: the object falls
    stall_periods: float = 2.0  # no zero within this many free-rocking periods: stall
    collapse_fraction: float = 0.4  # amplitude below this fraction of the commanded one, twice: collapse
    release_speed: float = math.radians(4.0)  # hand start: |phi_dot| above this means the hand let go
    release_timeout: float = 120.0  # s waiting for the release
    settle_time: float = 0.6  # s the controller keeps the link alive after a stop (the arm ramps down)
    #: rad/s^2, the deceleration of a fault stop (the backends' SafetyConfig.stop_decel, which the controller's
    #: deployments set to this): the walk's fastest joint (about 0.65 rad/s, at the speed caps) ramps to rest in
    #: 33 ms, so with an IMU silence detected after imu_timeout (+ one period) the arm is at rest within 100 ms
    #: (tests/control/test_faults.py); ur_rtde accepts joint accelerations up to 40 rad/s^2 (docs/sources.md s7)
    stop_decel: float = 20.0
    after_move: float = 0.3  # s after a relocation before the tilt is checked again

    def __post_init__(self):
        _pos("imu_timeout (s)", self.imu_timeout, 0.0, 1.0)
        _pos("tilt_margin (rad)", self.tilt_margin, 0.0, math.pi / 2)
        _pos("phi_max (rad)", self.phi_max, 0.0, math.pi)
        _pos("stall_periods", self.stall_periods, 0.5, 20.0)
        _pos("collapse_fraction", self.collapse_fraction, 0.0, 1.0)
        _pos("release_speed (rad/s)", self.release_speed, 0.0, 5.0)
        _pos("release_timeout (s)", self.release_timeout, 0.0, 3600.0)
        _pos("settle_time (s)", self.settle_time, 0.0, 10.0)
        _pos("after_move (s)", self.after_move, 0.0, 5.0)
        _pos("stop_decel (rad/s^2)", self.stop_decel, 0.0, 40.0)


@dataclass(frozen=True)
class SwingUpConfig:
    """Start from rest (phi = 0): wait `rest` s for the estimator to settle, then kick the object into rocking
    with one relocation of `kick` rad; the regulator pumps it up from there (its deadbeat feedforward asks for
    large relocations while the amplitude is small)."""

    rest: float = 1.0  # s
    kick: float = math.radians(14.0)  # rad
    max_rocks: int = 12  # zeros allowed to reach 80 % of the commanded amplitude

    def __post_init__(self):
        _pos("swing_up rest (s)", self.rest, 0.0, 60.0)
        _pos("swing_up kick (rad)", self.kick, 0.0, math.radians(30))
        if isinstance(self.max_rocks, bool) or not isinstance(self.max_rocks, int) or self.max_rocks < 1:
            raise ValueError(f"swing_up max_rocks must be a whole number >= 1, got {self.max_rocks!r}")


@dataclass(frozen=True)
class ControllerConfig:
    gait: GaitConfig = field(default_factory=GaitConfig)
    workcell: Workcell = field(default_factory=Workcell)
    supervisor: SupervisorConfig = field(default_factory=SupervisorConfig)
    swing_up: SwingUpConfig = field(default_factory=SwingUpConfig)
    preset: str = "cad_1p04kg"  # the object model (twin.model.geometry preset)
    damping: float = 0.07  # N m s/rad, the model's damper (the estimator's and the step map's)
    #: where the tracked heading psi comes from: "imu" (the fused orientation's base-normal azimuth, referenced
    #: to the start pose: twin.estimation.heading) or "rate" (the estimator's psi_dot integrated, which drifts
    #: with the rate model's errors: about 1.3 deg/s in a turning dry run)
    heading_source: str = "imu"
    #: follow the caged point along the rod: at each step's zero (object at rest, arm still) the distance AB
    #: that makes the model's tilt the measured one (the fused orientation) is found, low-passed by this factor,
    #: and the contact, the lean and the fall check's equilibrium tilt use it (0: keep the gait's ab). The cage
    #: is a hole with 25.5 mm of clearance; the rod slides through it during a walk (a 40-step dry run: 45 mm,
    #: the tilt 6 deg lower) and a model that keeps ab puts the pivot of every relocation off the contact.
    track_ab: float = 0.5
    track_ab_range: float = 0.15  # m, how far from the gait's ab the tracked one may go
    #: where a relocation's joint path is planned (twin.control.relocation.JointPathPlanner: ~35 IK solutions,
    #: 12 ms of CPU on the 2-core machine of 2026-12, up to 50 ms of wall time under load): "inline" in the period
    #: of the zero (deterministic in periods: the dry run, the lockstep comparison), or "background" in a worker
    #: thread while the periods go on holding the arm, the move adopted in the first period after it is ready (a
    #: live robot: at 500 Hz an inline plan left the servo stream without a command for 6-25 periods). The move
    #: starts at the same time either way unless the plan is not ready by then.
    planning: str = "inline"

    def __post_init__(self):
        if self.planning not in ("inline", "background"):
            raise ValueError(f"controller planning must be 'inline' or 'background', got {self.planning!r}")
        if not (isinstance(self.track_ab, (int, float)) and 0.0 <= self.track_ab <= 1.0):
            raise ValueError(f"controller track_ab must be in [0, 1], got {self.track_ab!r}")
        _pos("track_ab_range (m)", self.track_ab_range, 0.0, 0.5)
        if self.heading_source not in ("imu", "rate"):
            raise ValueError(f"controller heading_source must be 'imu' or 'rate', got {self.heading_source!r}")
        if not (isinstance(self.damping, (int, float)) and math.isfinite(self.damping) and self.damping >= 0):
            raise ValueError(f"controller damping must be >= 0 N m s/rad, got {self.damping!r}")


__all__ = ["ControllerConfig", "SupervisorConfig", "SwingUpConfig", "Workcell"]


def stream_lead(gait: GaitConfig, workcell: Workcell) -> float:
    """How far ahead of the arm the controller feeds the servo stream, s: the servoj law's lag (lookahead +
    1 / gain) plus the arm's own tracking lag. One source for the controller and the replay of its runs."""
    return gait.lookahead_time + 1.0 / gait.servo_gain + workcell.arm_lag
