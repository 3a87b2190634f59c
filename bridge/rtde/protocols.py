"""What an emulated UR-side script plugs into, and the controller's RTDE input watchdog: light, no sockets.

`RegisterProtocol` is the base class of an emulated script (bridge.rtde.emulator.UrEmulator plays the script a
client uploads on port 30003 through one). It lives here, not in the emulator, so the real-robot path
(bridge.rtde.backend, bridge.rtde.script) never imports the emulator.

`RtdeWatchdog` is the controller's `rtde_set_watchdog(variable_name, min_frequency, action)` (URScript manual):
when the watched RTDE input is not *updated* -- a data package containing it arrives, whatever its value -- at
least once every 1/min_frequency s, the action is taken: "stop" stops the program, "pause" pauses it, "ignore"
does nothing. All watchdogs are removed when the program stops. It counts controller periods, so it is exact in
controller time and deterministic in tests. `RtdeWatchdogs` is the controller's set of them (one per input,
the trips recorded), run by the emulator once per period while a program plays.
"""
from __future__ import annotations

import collections
import enum
import math
from typing import TYPE_CHECKING, Any, Mapping

if TYPE_CHECKING:  # only for annotations: importing this module never imports the emulator
    from bridge.rtde.emulator import UrEmulator


class WatchdogAction(enum.StrEnum):
    """rtde_set_watchdog's action. A str enum because URScript names it with a string ("stop"): a member
    compares equal to that string, and the URScript text round-trips through `WatchdogAction(text)`."""

    IGNORE = "ignore"
    PAUSE = "pause"
    STOP = "stop"


WATCHDOG_ACTIONS = tuple(a.value for a in WatchdogAction)  # ("ignore", "pause", "stop")


class RegisterProtocol:
    """Base class: how an uploaded script reacts to the input registers. Called with the emulator's lock held.

    Subclasses implement `matches(script)` (classmethod), `on_start()`, `on_period(inputs, updated)` and
    optionally `on_stop()`. `inputs` holds every RTDE input's current value; `updated` is the frozenset of the
    input names that at least one client data package carried since the previous period (a package updates a
    field even when it repeats the value). Use `self.emu.motion` (MotionGenerator), `self.emu.write_output(name,
    value)`, `self.emu.set_watchdog(name, min_frequency, action)` (the script's rtde_set_watchdog),
    `self.emu.script_ended(reason)` (the script returns: runtime_state STOPPED), `self.emu.log`.
    """

    name = "register protocol"

    def __init__(self, emu: "UrEmulator", script: str):
        self.emu = emu
        self.script = script

    @classmethod
    def matches(cls, script: str) -> bool:
        return False

    def on_start(self) -> None:
        pass

    def on_period(self, inputs: Mapping[str, Any], updated: frozenset[str] = frozenset()) -> None:
        pass

    def on_stop(self) -> None:
        pass


class RtdeWatchdog:
    """rtde_set_watchdog for one input variable, advanced one controller period at a time.

    `period(updated, dt)` returns True in the period the watchdog trips: the variable has not been updated for
    more than 1/min_frequency s. After a trip it re-arms (counting from the trip), so "ignore" never trips twice
    in a row without a full window passing; the emulator acts on "stop" and "pause" at the first trip.
    """

    def __init__(self, variable: str, min_frequency: float, action: str = WatchdogAction.PAUSE):
        if not isinstance(variable, str) or not variable:
            raise ValueError(f"variable_name must be an RTDE input name, got {variable!r}")
        if isinstance(min_frequency, bool) or not isinstance(min_frequency, (int, float)) \
                or not math.isfinite(min_frequency) or min_frequency <= 0:
            raise ValueError(f"min_frequency must be a finite number > 0 Hz, got {min_frequency!r}")
        action = str(action).lower()  # URScript accepts the action in any case ("STOP" in some programs)
        if action not in WATCHDOG_ACTIONS:
            raise ValueError(f"action must be one of {WATCHDOG_ACTIONS}, got {action!r}")
        self.variable = variable
        self.min_frequency = float(min_frequency)
        self.action = WatchdogAction(action)
        self.window = 1.0 / self.min_frequency  # s
        self.missed = 0  # periods since the last update (or since the watchdog was set)
        self.trips = 0

    def reset(self) -> None:
        self.missed = 0

    def period(self, updated: bool, dt: float) -> bool:
        if updated:
            self.missed = 0
            return False
        self.missed += 1
        if self.missed * dt > self.window + 1e-9:
            self.trips += 1
            self.missed = 0
            return True
        return False


class RtdeWatchdogs:
    """The controller's RTDE watchdogs: at most one per input variable, advanced together once per period.

    `period(updated, dt, now)` advances every watchdog (`updated`: the input names some client package carried
    this period) and returns the first one whose trip calls for action ("stop" or "pause"), or None; every trip,
    "ignore" included, is recorded in `trips` as (controller time, variable, action), newest last.
    """

    def __init__(self, max_trips: int = 1000):
        self.active: dict[str, RtdeWatchdog] = {}  # input name -> its watchdog
        self.trips: collections.deque[tuple[float, str, WatchdogAction]] = collections.deque(maxlen=max_trips)

    def set(self, variable: str, min_frequency: float, action: str = WatchdogAction.PAUSE) -> RtdeWatchdog | None:
        """Replace the watchdog on `variable`; min_frequency 0 removes it (returns None)."""
        if min_frequency == 0:
            self.active.pop(variable, None)
            return None
        wd = RtdeWatchdog(variable, min_frequency, action)
        self.active[variable] = wd
        return wd

    def clear(self) -> None:
        """All watchdogs removed (the program stopped)."""
        self.active.clear()

    def reset(self) -> None:
        """Every window restarted (a paused program resumed)."""
        for wd in self.active.values():
            wd.reset()

    def period(self, updated: frozenset[str], dt: float, now: float) -> RtdeWatchdog | None:
        for wd in list(self.active.values()):
            if not wd.period(wd.variable in updated, dt):
                continue
            self.trips.append((float(now), wd.variable, wd.action))
            if wd.action is not WatchdogAction.IGNORE:
                return wd
        return None


__all__ = ["RegisterProtocol", "RtdeWatchdog", "RtdeWatchdogs", "WATCHDOG_ACTIONS", "WatchdogAction"]
