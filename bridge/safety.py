"""The safety filter in front of every joint command (twin and real UR10 alike).

`SafetyFilter.filter(q, state)` returns the joint target that may be sent this period, or raises:

* NotRunning / ProtectiveStop  -- the robot is not RUNNING + NORMAL + PLAYING (nothing is sent);
* SafetyViolation              -- NaN/inf, wrong length, joint limit (with margin), workspace (tool below the
                                  floor plane or beyond the radius), per-period jump, TCP speed, no finite
                                  reference for the jump (neither the robot's target_q nor q).

Policy (why reject, not clamp): a filter that quietly sends a different target than the one asked for moves the
arm somewhere the planner did not intend; with an object caged in the tool, a per-joint clamp also bends the TCP
path off its line. So every violation is rejected with a message naming the limit, and the backends stop the arm
when the filter raises during a stream. The one documented exception is `jump_policy = "scale"`: a too-large
per-period step is shortened *along the same joint-space direction* until the fastest joint is at its cap, and
further until tool0 moves at no more than `tcp_speed_max` (the command lags but stays on the commanded path: a host
that missed a period catches up at the caps instead of aborting the walk); each such period is counted once in
`SafetyFilter.scaled`, and the shortened target is checked against every other limit like any other. The default is
"reject".

Limits by default are the UR10's, read from their one source, twin.model.ur10.UR10 (docs/sources.md s5): joint
positions q_min..q_max (+-2 pi, the elbow +-pi as the arm's URDF) and speed caps a fraction (default 0.25) of the
joint speed maxima qd_max (120 deg/s base and shoulder, 180 deg/s the others). The per-period jump limit is
cap x period (+ a relative tolerance of 1e-9 for rounding).

`HostWatchdog`: the host side of "stop when commands stop": armed by the first command, expired when no command
came for `watchdog_timeout` (50 ms) of the backend's clock (robot.clock); it stops the arm then, and the next
command raises WatchdogTripped (a SafetyViolation) once. Both backends use this one trip.

`check_address_armed(host, armed)`: a non-loopback robot address needs an explicit arming flag.
"""
from __future__ import annotations

import ipaddress
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from twin.config import load_toml
from twin.model import ur10_fast
from twin.model.ur10 import UR10
from twin.robot.interfaces import (
    NotRunning,
    ProtectiveStop,
    RobotMode,
    RobotState,
    RuntimeState,
    SafetyMode,
    SafetyViolation,
    WatchdogTripped,
)

JUMP_POLICIES = ("reject", "scale")


@dataclass(frozen=True)
class SafetyConfig:
    """Limits of the safety filter. Lengths in metres (robot base frame), angles in radians, times in seconds."""

    joint_min: tuple[float, ...] = UR10.q_min  # the arm's position limits
    joint_max: tuple[float, ...] = UR10.q_max
    joint_margin: float = 0.05  # targets must stay this far inside [joint_min, joint_max]
    joint_speed_max: tuple[float, ...] = UR10.qd_max  # hardware maxima
    speed_fraction: float = 0.25  # the caps are this fraction of joint_speed_max
    tcp_speed_max: float = 0.5  # m/s, between consecutive commands
    floor_z: float = 0.0  # the floor plane's height in the base frame (negative on a pedestal)
    floor_clearance: float = 0.05  # the TCP must stay this far above floor_z
    z_max: float = 2.0  # the TCP must stay below this height (base frame)
    workspace_radius: float = 1.5  # the TCP must stay within this distance of the base origin (cell radius)
    jump_policy: str = "reject"  # "reject" or "scale" (see the module docstring)
    watchdog_timeout: float = 0.05  # s without a command before the host stops the arm
    stop_decel: float = 4.0  # rad/s^2, deceleration used by stop()

    def __post_init__(self):
        for name in ("joint_min", "joint_max", "joint_speed_max"):
            v = getattr(self, name)
            if len(v) != 6 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v):
                raise ValueError(f"{name} must be 6 finite numbers, got {v!r}")
        if any(v <= 0 for v in self.joint_speed_max):
            raise ValueError(f"joint_speed_max must be positive, got {self.joint_speed_max!r}")
        for name in ("speed_fraction",):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 < v <= 1):
                raise ValueError(f"{name} must be in (0, 1], got {v!r}")
        for name in ("tcp_speed_max", "workspace_radius", "watchdog_timeout", "stop_decel"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive, got {v!r}")
        for name in ("joint_margin", "floor_clearance"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be >= 0, got {v!r}")
        if any(lo + 2 * self.joint_margin >= hi for lo, hi in zip(self.joint_min, self.joint_max)):
            raise ValueError("joint_min + 2 joint_margin must be below joint_max for every joint")
        if not (math.isfinite(self.floor_z) and math.isfinite(self.z_max) and self.floor_z + self.floor_clearance < self.z_max):
            raise ValueError("floor_z + floor_clearance must be below z_max")
        if self.jump_policy not in JUMP_POLICIES:
            raise ValueError(f"jump_policy must be one of {JUMP_POLICIES}, got {self.jump_policy!r}")

    @property
    def speed_caps(self) -> np.ndarray:
        """Per-joint speed caps, rad/s."""
        return self.speed_fraction * np.asarray(self.joint_speed_max, dtype=float)

    @property
    def q_low(self) -> np.ndarray:
        return np.asarray(self.joint_min, dtype=float) + self.joint_margin

    @property
    def q_high(self) -> np.ndarray:
        return np.asarray(self.joint_max, dtype=float) - self.joint_margin

    @staticmethod
    def from_toml(path: str | Path, table: str | None = "safety") -> "SafetyConfig":
        """Load from a TOML file's [safety] table (or the whole file with table=None)."""
        return load_toml(SafetyConfig, path, table=table)


class HostWatchdog:
    """Expires `timeout` seconds after the last `feed()`, on whatever clock the caller passes in.

    The trip, written once for both backends (bridge.pybullet_backend, bridge.rtde.backend):

        servo_j:  watchdog.raise_if_tripped(); ...; watchdog.feed(clock.now())
        periodic: if streaming: watchdog.poll(clock.now(), stop_the_arm)

    poll() stops the arm (the backend's `stop` callable), counts the trip in `trips` and latches it; the next
    servo_j raises WatchdogTripped once (the stream was broken), the one after goes through.
    """

    def __init__(self, timeout: float):
        if not (math.isfinite(timeout) and timeout > 0):
            raise ValueError(f"watchdog timeout must be positive, got {timeout!r}")
        self.timeout = float(timeout)
        self.last: float | None = None
        self.trips = 0
        self.tripped = False  # latched by poll(), cleared by raise_if_tripped()

    def feed(self, now: float) -> None:
        self.last = float(now)

    def disarm(self) -> None:
        self.last = None

    @property
    def armed(self) -> bool:
        return self.last is not None

    def expired(self, now: float) -> bool:
        """True once, when armed and `timeout` has passed since the last feed (then it disarms itself)."""
        if self.last is None or now - self.last <= self.timeout + 1e-12:
            return False
        self.last = None
        self.trips += 1
        return True

    def poll(self, now: float, stop: Callable[[], object]) -> bool:
        """If expired at `now`: call `stop()` (stop the arm), latch the trip for the next command; True then."""
        if not self.expired(now):
            return False
        self.tripped = True
        stop()
        return True

    def raise_if_tripped(self) -> None:
        """Raise WatchdogTripped once after a trip (the next command after it goes through)."""
        if self.tripped:
            self.tripped = False
            raise WatchdogTripped(
                f"host watchdog: no command for more than {self.timeout} s, the arm was stopped; restart the "
                f"stream from the current state"
            )


def check_state(state: RobotState) -> None:
    """Raise unless the robot may take motion: RUNNING, NORMAL, PLAYING, no stop bits."""
    if state.protective_stop or state.safety_mode == SafetyMode.PROTECTIVE_STOP:
        raise ProtectiveStop(f"protective stop (safety_mode {_name(SafetyMode, state.safety_mode)}): clear it via the dashboard")
    if state.emergency_stop or state.safety_mode in (SafetyMode.SYSTEM_EMERGENCY_STOP, SafetyMode.ROBOT_EMERGENCY_STOP):
        raise ProtectiveStop(f"emergency stop (safety_mode {_name(SafetyMode, state.safety_mode)})")
    if state.safety_mode != SafetyMode.NORMAL:
        raise NotRunning(f"safety_mode is {_name(SafetyMode, state.safety_mode)}, not NORMAL")
    if state.robot_mode != RobotMode.RUNNING:
        raise NotRunning(f"robot_mode is {_name(RobotMode, state.robot_mode)}, not RUNNING")
    if state.runtime_state != RuntimeState.PLAYING:
        raise NotRunning(f"runtime_state is {_name(RuntimeState, state.runtime_state)}, not PLAYING (control script not running)")


def _name(enum_cls, v) -> str:
    try:
        return f"{enum_cls(v).name} ({int(v)})"
    except ValueError:
        return repr(v)


class SafetyFilter:
    """Checks (and under jump_policy "scale" shortens) each joint command; keeps the last accepted one.

    fk(q) -> 4x4 TCP transform in the base frame (default: twin.model.ur10_fast.fk, = twin.model.ur10.fk to
    1e-12 in plain floats). `period` is the command period.
    """

    def __init__(self, config: SafetyConfig | None = None, period: float = 0.008, fk: Callable | None = None):
        self.config = config or SafetyConfig()
        if not (math.isfinite(period) and period > 0):
            raise ValueError(f"period must be positive, got {period!r}")
        self.period = float(period)
        self._fk = fk
        self.last: np.ndarray | None = None  # last accepted command
        self._last_p: np.ndarray | None = None
        self.accepted = 0
        self.rejected = 0
        self.scaled = 0
        self.watchdog = HostWatchdog(self.config.watchdog_timeout)
        self._bounds_key: tuple | None = None  # (config, period) the cached bounds were computed for
        self._bounds: tuple | None = None  # (q_low, q_high, max_step) as arrays

    def _limits(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q_low, q_high, max_step) of the current config and period, computed once for them (every command
        checks them: the config's properties build new arrays at each call)."""
        key = self._bounds_key
        if key is None or key[0] is not self.config or key[1] != self.period:
            c = self.config
            self._bounds = (c.q_low, c.q_high, c.speed_caps * self.period)
            self._bounds_key = (c, self.period)
        return self._bounds

    @property
    def fk(self) -> Callable:
        if self._fk is None:
            self._fk = ur10_fast.fk
        return self._fk

    @property
    def max_step(self) -> np.ndarray:
        """Largest per-period joint change, rad."""
        return self.config.speed_caps * self.period

    def reset(self) -> None:
        """Forget the last command (after a stop): the next jump is measured from the robot's target_q."""
        self.last = None
        self._last_p = None
        self.watchdog.disarm()

    def _reject(self, msg: str):
        self.rejected += 1
        raise SafetyViolation(msg)

    def check_target(self, q: Sequence[float]) -> np.ndarray:
        """Static checks only (finite, joint limits, workspace): for the goal of a move before it starts."""
        qa = self._finite(q)
        self._check_limits(qa)
        self._check_workspace(self._tcp(qa))
        return qa

    def _finite(self, q) -> np.ndarray:
        try:
            qa = np.asarray(q, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            self._reject(f"joint command is not numeric: {q!r}")
        if qa.shape != (6,):
            self._reject(f"joint command must have 6 values, got {qa.size}")
        if not np.all(np.isfinite(qa)):
            self._reject(f"joint command is not finite (NaN/inf): {qa.tolist()}")
        return qa

    def _check_limits(self, qa: np.ndarray) -> None:
        lo, hi, _ = self._limits()
        bad = np.nonzero((qa < lo) | (qa > hi))[0]
        if bad.size:
            j = int(bad[0])
            self._reject(
                f"joint limit: joint {j} target {qa[j]:.4f} rad outside [{lo[j]:.4f}, {hi[j]:.4f}] "
                f"(limits with margin {self.config.joint_margin} rad)"
            )

    def _tcp(self, qa: np.ndarray) -> np.ndarray:
        if self._fk is None or self._fk is ur10_fast.fk:  # the position only: the same numbers as fk's
            return np.array(ur10_fast.fk_rows(qa)[1])
        t = np.asarray(self.fk(qa), dtype=float)
        return t[:3, 3]

    def _check_workspace(self, p: np.ndarray) -> None:
        c = self.config
        z_min = c.floor_z + c.floor_clearance
        if not np.all(np.isfinite(p)):
            self._reject("workspace: TCP position is not finite")
        if p[2] < z_min:
            self._reject(f"workspace: TCP z {p[2]:.4f} m below the floor limit {z_min:.4f} m (floor_z + floor_clearance)")
        if p[2] > c.z_max:
            self._reject(f"workspace: TCP z {p[2]:.4f} m above z_max {c.z_max:.4f} m")
        r = float(np.linalg.norm(p))
        if r > c.workspace_radius:
            self._reject(f"workspace: TCP {r:.4f} m from the base, beyond workspace_radius {c.workspace_radius:.4f} m")

    def filter(self, q: Sequence[float], state: RobotState) -> tuple[float, ...]:
        """The command to send this period (a tuple of 6), or raise (see the module docstring)."""
        check_state(state)
        qa = self._finite(q)
        self._check_limits(qa)
        ref = self.last if self.last is not None else np.asarray(state.target_q, dtype=float)
        if ref.shape != (6,) or not np.all(np.isfinite(ref)):
            ref = np.asarray(state.q, dtype=float)
        if ref.shape != (6,) or not np.all(np.isfinite(ref)):
            # without a reference the jump and TCP-speed checks would compare against NaN and pass everything
            self._reject(f"jump: no finite reference position (the robot's target_q and q are not 6 finite "
                         f"numbers: q = {np.ravel(ref).tolist()})")
        step = qa - ref
        lim = self._limits()[2]
        ratio = float(np.max(np.abs(step) / lim))
        if ratio > 1.0 + 1e-9:
            if self.config.jump_policy == "scale":
                qa = ref + step / ratio * (1.0 - 1e-12)
                self.scaled += 1
                self._check_limits(qa)
            else:
                j = int(np.argmax(np.abs(step) / lim))
                self._reject(
                    f"jump: joint {j} would move {abs(step[j]):.5f} rad in one period, limit {lim[j]:.5f} rad "
                    f"(speed cap {self.config.speed_caps[j]:.3f} rad/s x period {self.period} s)"
                )
        p = self._tcp(qa)
        p_ref = self._last_p if self.last is not None and self._last_p is not None else self._tcp(ref)
        v = float(np.linalg.norm(p - p_ref)) / self.period
        cap = self.config.tcp_speed_max
        if v > cap * (1.0 + 1e-9) and self.config.jump_policy == "scale":
            # the same shortening along the joint-space step until tool0 moves at its cap: tool0's displacement is
            # nearly linear in a period's step, so a few proportional corrections land on the cap from below
            step, f = qa - ref, 1.0
            for _ in range(TCP_SCALE_ITERATIONS):
                f *= cap / v * (1.0 - 1e-9)
                qs = ref + f * step
                ps = self._tcp(qs)
                v = float(np.linalg.norm(ps - p_ref)) / self.period
                if v <= cap * (1.0 + 1e-9):
                    break
            if v <= cap * (1.0 + 1e-9):
                qa, p = qs, ps
                if ratio <= 1.0 + 1e-9:  # a period scaled by either cap counts once
                    self.scaled += 1
                self._check_limits(qa)
        self._check_workspace(p)
        if v > cap * (1.0 + 1e-9):
            self._reject(f"TCP speed: {v:.4f} m/s exceeds tcp_speed_max {cap:.4f} m/s")
        self.last = qa
        self._last_p = p
        self.accepted += 1
        return tuple(float(x) for x in qa)


#: proportional corrections of a "scale" step to tool0's speed cap (2-3 suffice for the UR10's periods)
TCP_SCALE_ITERATIONS = 8

_LOOPBACK_NAMES = {"localhost", "localhost.localdomain", "ip6-localhost"}


class NotArmed(SafetyViolation, ValueError):
    """A non-loopback robot address was given without the arming flag (also a ValueError: bad input)."""


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and the name localhost. No name lookup is made."""
    h = str(host).strip().strip("[]")
    if h.lower() in _LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def check_address_armed(host: str, armed: bool) -> None:
    """Refuse a robot address that is not loopback unless `armed` is True (no connection is attempted)."""
    if not isinstance(host, str) or not host.strip():
        raise ValueError(f"host must be a non-empty address, got {host!r}")
    if not is_loopback(host) and armed is not True:
        raise NotArmed(
            f"host {host!r} is not a loopback address: connecting to a real robot moves it; pass armed=True "
            f"(command line: --armed) after checking the cell is clear"
        )


__all__ = [
    "SafetyConfig",
    "SafetyFilter",
    "HostWatchdog",
    "NotArmed",
    "check_state",
    "check_address_armed",
    "is_loopback",
]
