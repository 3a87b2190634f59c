"""twin.robot.clock: WallClock sleeps on the monotonic clock; SimClock reads or owns simulation time and never
sleeps (stepping a simulation, or jumping an owned clock)."""
import math
import time

import pytest

from twin.robot.clock import SimClock, WallClock
from twin.robot.interfaces import Clock


def test_both_are_clocks():
    assert isinstance(WallClock(), Clock) and isinstance(SimClock(), Clock)


def test_wall_clock_sleeps_until_the_time():
    c = WallClock()
    t0 = c.now()
    assert abs(t0 - time.monotonic()) < 0.05
    c.sleep_until(t0 + 0.02)
    assert c.now() >= t0 + 0.02  # never early (how late is the scheduler's business, not a unit test's)
    t1 = time.monotonic()
    c.sleep_until(t0)  # in the past: at once
    assert time.monotonic() - t1 < 0.05
    with pytest.raises(ValueError, match="finite"):
        c.sleep_until(math.nan)


def test_owned_sim_clock_jumps_and_never_goes_back():
    c = SimClock(start=2.0)
    assert c.owned and c.now() == 2.0
    t = time.monotonic()
    c.sleep_until(12.0)  # ten simulated seconds, no wall time
    assert c.now() == 12.0 and time.monotonic() - t < 0.5
    c.sleep_until(5.0)
    assert c.now() == 12.0
    c.advance(0.5)
    assert c.now() == 12.5
    with pytest.raises(ValueError, match="back"):
        c.set(1.0)
    with pytest.raises(ValueError, match="dt"):
        c.advance(-0.1)


def test_sim_clock_steps_the_simulation_until_the_time():
    sim = {"t": 0.0}

    def step():
        sim["t"] += 0.008

    c = SimClock(lambda: sim["t"], step)
    assert not c.owned
    c.sleep_until(0.1)
    assert c.steps == 13 and sim["t"] == pytest.approx(0.104)  # the first step at or past 0.1
    c.sleep_until(0.2 - 0.004)
    assert sim["t"] == pytest.approx(0.2)
    c.sleep_until(0.2 + 1e-12)  # within TIME_EPS of now: no extra step for rounding
    assert c.steps == 25
    with pytest.raises(ValueError, match="simulation"):
        c.set(1.0)


def test_sim_clock_refuses_what_it_cannot_do():
    with pytest.raises(ValueError, match="time_fn"):
        SimClock(step_fn=lambda: None)
    read_only = SimClock(lambda: 1.0)
    read_only.sleep_until(0.5)  # past: fine
    with pytest.raises(ValueError, match="step_fn"):
        read_only.sleep_until(2.0)
    stuck = SimClock(lambda: 1.0, lambda: None)
    with pytest.raises(RuntimeError, match="did not move"):
        stuck.sleep_until(2.0)
