"""bridge.rtde.protocols: the register-protocol base class and the controller's RTDE input watchdog (pure)."""
import subprocess
import sys
from pathlib import Path

import pytest

from bridge.rtde import protocols
from bridge.rtde.protocols import RegisterProtocol, RtdeWatchdog, RtdeWatchdogs, WatchdogAction

REPO = Path(__file__).resolve().parents[3]


def test_real_robot_path_never_imports_the_emulator():
    code = ("import sys, bridge.rtde.backend, bridge.rtde.script, bridge.rtde.protocols; "
            "bad = [m for m in ('bridge.rtde.emulator', 'pybullet') if m in sys.modules]; "
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], cwd=str(REPO), env={"PYTHONPATH": str(REPO)},
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr


def test_emulator_re_exports_the_base_class():
    from bridge.rtde import emulator, script

    assert emulator.RegisterProtocol is RegisterProtocol
    assert issubclass(script.RockwalkScriptProtocol, protocols.RegisterProtocol)
    assert issubclass(emulator.UrRtdeControlProtocol, protocols.RegisterProtocol)


# ---- RtdeWatchdog: rtde_set_watchdog's timing, in controller periods ----------------------------------------
@pytest.mark.parametrize("hz,period,periods_to_trip", [(20.0, 0.008, 7), (20.0, 0.002, 26), (125.0, 0.008, 2),
                                                        (10.0, 0.002, 51)])
def test_watchdog_trips_at_the_first_period_beyond_its_window(hz, period, periods_to_trip):
    wd = RtdeWatchdog("input_int_register_25", hz, "stop")
    n = 0
    while not wd.period(False, period):
        n += 1
        assert n < 10_000
    # tripped in period n+1: n periods (n * period <= 1/hz) were still inside the window
    assert n + 1 == periods_to_trip
    assert n * period <= 1.0 / hz + 1e-12 < (n + 1) * period


def test_watchdog_update_restarts_the_window_whatever_the_value():
    wd = RtdeWatchdog("input_int_register_25", 20.0, "stop")
    for _ in range(1000):  # an update every 6 periods of 8 ms (48 ms < 50 ms): never trips
        for k in range(6):
            assert not wd.period(k == 5, 0.008)
    assert wd.trips == 0
    for _ in range(6):
        assert not wd.period(False, 0.008)
    assert wd.period(False, 0.008) and wd.trips == 1


def test_watchdog_arguments():
    assert RtdeWatchdog("input_int_register_0", 10, "STOP").action == "stop"  # URScript takes any case
    assert RtdeWatchdog("input_int_register_0", 10).action == "pause"  # the manual's default
    for bad in (0, -1, float("nan"), float("inf"), True):
        with pytest.raises(ValueError, match="min_frequency"):
            RtdeWatchdog("input_int_register_0", bad, "stop")
    with pytest.raises(ValueError, match="action"):
        RtdeWatchdog("input_int_register_0", 10, "halt")
    with pytest.raises(ValueError, match="variable_name"):
        RtdeWatchdog("", 10, "stop")


# ---- RtdeWatchdogs: the controller's set of them, and the action enum --------------------------------------
def test_watchdog_action_is_an_enum_that_reads_as_urscript_text():
    assert RtdeWatchdog("input_int_register_0", 10, "Pause").action is WatchdogAction.PAUSE
    assert WatchdogAction.STOP == "stop" and WatchdogAction("ignore") is WatchdogAction.IGNORE
    assert protocols.WATCHDOG_ACTIONS == ("ignore", "pause", "stop")


def test_watchdog_set_replaces_removes_and_reports_the_first_action():
    wds = RtdeWatchdogs()
    assert wds.set("input_int_register_1", 0) is None and not wds.active  # 0 Hz: nothing to remove, no error
    wds.set("input_int_register_1", 100.0, "ignore")  # window 10 ms
    wds.set("input_int_register_2", 50.0, "stop")  # 20 ms
    first = wds.set("input_int_register_3", 50.0, "pause")
    replaced = wds.set("input_int_register_3", 40.0, "pause")  # the same variable: replaced
    assert wds.active["input_int_register_3"] is replaced is not first and len(wds.active) == 3
    dt = 0.008
    hits = [wds.period(frozenset({"input_int_register_2"}), dt, now=k * dt) for k in range(1, 4)]
    # register 1 (ignore) trips in period 2 (16 ms > 10 ms): recorded, no action; 2 is kept alive; 3 (25 ms)
    # trips in period 4
    assert hits == [None, None, None]
    assert list(wds.trips) == [(2 * dt, "input_int_register_1", "ignore")]
    assert wds.period(frozenset({"input_int_register_2"}), dt, now=4 * dt) is replaced
    assert wds.trips[-1] == (4 * dt, "input_int_register_3", WatchdogAction.PAUSE)
    # the pause leaves every watchdog in place; resuming restarts the windows
    wds.reset()
    assert all(wd.missed == 0 for wd in wds.active.values())
    # a silent period for all: register 2's "stop" (20 ms) trips in its third silent period
    out = [wds.period(frozenset(), dt, now=(4 + k) * dt) for k in range(1, 4)]
    assert out[:2] == [None, None] and out[2] is wds.active["input_int_register_2"]
    assert wds.set("input_int_register_2", 0) is None and "input_int_register_2" not in wds.active
    wds.clear()  # the program stopped
    assert not wds.active and len(wds.trips) >= 3  # the record stays
