"""The two clocks of twin.robot.interfaces.Clock: wall time for live runs, simulation time for the twin.

A controller is given `robot.clock` and paces itself with `now()` / `sleep_until(t)`; the backends time their
own pacing and host watchdog on the same clock, so "50 ms without a command" or "wait 2 s" mean the same on
the UR10 and on the twin.

* `WallClock`: time.monotonic(); sleep_until(t) sleeps (time.sleep) until then. bridge.rtde.backend.RtdeRobot
  uses one (the UR10 runs on wall time), and bridge.pybullet_backend.PyBulletRobot paces `realtime=True` runs
  with one.
* `SimClock`: simulation time, which passes only when the simulation steps; nothing sleeps.
  - `SimClock(time_fn, step_fn)`: now() reads `time_fn()`; sleep_until(t) calls `step_fn()` (one step of the
    simulation, which must move `time_fn()` forward) until now() >= t. PyBulletRobot's clock reads the arm's
    time and steps with its own sync(): sleeping on the twin is syncing period by period, so the servo's
    setpoint and the host watchdog go on meanwhile, as on the UR10 while its host sleeps.
  - `SimClock(start=t0)`: a clock its owner advances (`advance(dt)`, `set(t)`); sleep_until(t) moves it to t
    at once (a simulated wait costs no wall time).
  Simulation time never runs backwards (ValueError).

Pure: standard library only.
"""
from __future__ import annotations

import math
import time
from typing import Callable

#: a step that ends within this of the requested time counts as reaching it (periods are not exact in binary)
TIME_EPS = 1e-9


def _finite(name: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{name} must be a finite time in seconds, got {v!r}")
    return float(v)


class WallClock:
    """Wall time for live runs: now() is time.monotonic(), sleep_until(t) sleeps until then."""

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        t = _finite("t", t)
        while True:
            delay = t - time.monotonic()
            if delay <= 0:
                return
            time.sleep(delay)

    def __repr__(self) -> str:
        return "WallClock()"


class SimClock:
    """Simulation time (see the module docstring): read from `time_fn` and stepped by `step_fn`, or kept here
    and advanced by its owner."""

    def __init__(
        self,
        time_fn: Callable[[], float] | None = None,
        step_fn: Callable[[], object] | None = None,
        *,
        start: float = 0.0,
    ):
        if time_fn is not None and not callable(time_fn):
            raise ValueError(f"time_fn must be callable, got {time_fn!r}")
        if step_fn is not None and not callable(step_fn):
            raise ValueError(f"step_fn must be callable, got {step_fn!r}")
        if step_fn is not None and time_fn is None:
            raise ValueError("step_fn needs time_fn: the steps move the time that time_fn reads")
        self._time_fn = time_fn
        self._step_fn = step_fn
        self._t = _finite("start", start)
        self.steps = 0  # step_fn calls made by sleep_until

    @property
    def owned(self) -> bool:
        """True when the time is kept here (advanced by advance() / set()), not read from a simulation."""
        return self._time_fn is None

    def now(self) -> float:
        return float(self._time_fn()) if self._time_fn is not None else self._t

    def set(self, t: float) -> None:
        """Move an owned clock to t (not backwards)."""
        t = _finite("t", t)
        if not self.owned:
            raise ValueError("this SimClock reads its time from the simulation; step the simulation instead")
        if t < self._t:
            raise ValueError(f"simulation time cannot go back (now {self._t} s, asked {t} s)")
        self._t = t

    def advance(self, dt: float) -> None:
        """Move an owned clock forward by dt >= 0 seconds."""
        dt = _finite("dt", dt)
        if dt < 0:
            raise ValueError(f"dt must be >= 0 s, got {dt!r}")
        self.set(self._t + dt)

    def sleep_until(self, t: float) -> None:
        """Return once now() >= t: an owned clock jumps there; a simulation clock steps until it gets there."""
        t = _finite("t", t)
        if self.owned:
            if t > self._t:
                self._t = t
            return
        if self._step_fn is None:
            if self.now() < t - TIME_EPS:
                raise ValueError(f"this SimClock only reads the simulation's time ({self.now()} s): it cannot wait "
                                 f"until {t} s (give it a step_fn)")
            return
        while (now := self.now()) < t - TIME_EPS:
            self._step_fn()
            self.steps += 1
            if self.now() <= now:
                raise RuntimeError(f"step_fn did not move the simulation's time forward (stuck at {now} s)")

    def __repr__(self) -> str:
        return f"SimClock(now={self.now()!r}, {'owned' if self.owned else 'simulation'})"


__all__ = ["SimClock", "WallClock", "TIME_EPS"]
