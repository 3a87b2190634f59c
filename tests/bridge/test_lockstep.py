"""Identity of the two paths (issue 10): the controller over the PyBullet backend (bridge.dry_run) and over RTDE +
the emulated bench (bridge.lockstep: RtdeRobot and UrEmulator in lockstep, the servo program, the safety filter,
real sockets) takes the same decisions on the same world.

Why exact equality, not a tolerance: in lockstep nothing reads the wall clock; the RTDE registers and outputs are
IEEE doubles carried unchanged; the emulator's servo program and PyBulletRobot run the same servoj law
(twin.robot.servo_model) on the same joint states; the scene, the hand, the damper and the simulated IMU (same
seed) are built and stepped the same way. The same double-precision operations in the same order give the same
bits, so any difference, however small, is a difference between the paths -- exactly what this test is for.
(The serial IMU's encoding is not in the loop: bridge.lockstep's docstring says why.)"""
from __future__ import annotations

import time

import numpy as np
import pytest

from bridge.dry_run import run_dry
from bridge.emulated_bench import EmulatedBench
from bridge.lockstep import LockstepConfig, run_lockstep
from bridge.rtde.backend import RtdeRobot
from bridge.rtde.emulator import UrEmulator
from bridge.rtde.script import RockwalkScriptProtocol
from rtde_fixtures import loopback_host
from twin.model.gait import load_gait
from twin.runs.folder import RunFolder

STEPS = 4


def test_controller_takes_the_same_decisions_through_rtde_and_through_pybullet(tmp_path):
    gait = load_gait("default").with_(steps=STEPS)
    live = run_lockstep(LockstepConfig(gait=gait, rate=125, host=loopback_host()), tmp_path / "rtde")
    dry = run_dry(live.dry_run_config(), tmp_path / "dry", progress=False, plots=False)
    assert live.summary["stopped_because"] == "steps", live.summary.get("message")
    assert dry.summary["stopped_because"] == "steps"
    a, b = RunFolder(tmp_path / "rtde"), RunFolder(tmp_path / "dry")
    kinds = [e["event"] for e in a.events]
    # a walk, not a trivially equal nothing: the release, a zero-velocity event per step, a relocation between
    assert kinds.count("zero_velocity") >= STEPS and kinds.count("relocation") == STEPS - 1 and "release" in kinds
    # every event, with every time and target in it (zero times, relocation pivots, apex targets, phases), equal
    for ea, eb in zip(a.events, b.events):
        assert ea == eb, (ea, eb)
    assert len(a.events) == len(b.events)
    # and period by period: the joints, the commanded targets, the estimate, the world's truth
    assert list(a.signals) == list(b.signals)
    assert len(a.signals["t"]) == len(b.signals["t"]) > 500
    for col in a.signals:  # (NaN where nothing is estimated yet: equal to NaN here)
        np.testing.assert_array_equal(np.asarray(a.signals[col]), np.asarray(b.signals[col]), err_msg=col)
    assert live.controller.step_zero_times == dry.controller.step_zero_times
    # the emulator advanced one period per command: the controller's periods, the set-up's, the close's
    periods = round((a.signals["t"][-1] - live.t_start) * 125)
    assert periods <= live.emulator_ticks <= periods + 20


@pytest.fixture
def lockstep_pair():
    bench = EmulatedBench(load_gait("default"), hand=True, sink=None, release_after=0.0, release_at=100.0)
    emu = UrEmulator(bench, host=loopback_host(), rtde_port=0, dashboard_port=0, script_port=0,
                     controller_version="3.15", protocols=[RockwalkScriptProtocol], lockstep=True)
    robot = RtdeRobot(emu.host, rtde_port=emu.ports["rtde"], script_port=emu.ports["script"], stall_timeout=10.0,
                      lockstep=True)
    try:
        yield bench, emu, robot
    finally:
        robot.close()
        emu.close()
        bench.close()


def test_lockstep_emulator_advances_one_period_per_command_and_waits_for_it(lockstep_pair):
    """Each sync() is exactly one period on the packages' clock, whether the host commanded (servo_j) or not (the
    registers are re-sent: one period asked for); with no command the simulation does not move, however long
    the host takes (wall time)."""
    bench, emu, robot = lockstep_pair
    t0 = robot.clock.now()
    assert t0 == bench.time and t0 > 0  # the set-up's periods
    q = robot.last_state.q
    for n in range(1, 11):
        st = robot.sync()
        assert st.timestamp == pytest.approx(t0 + n * 0.008, abs=1e-12)
        if n % 2:
            robot.servo_j(q)
    robot.stop()  # (else the program's stale-counter fault would stop the arm below: 40 ms without a command)
    robot.sync()
    ticks, t_sim = emu.ticks, bench.time
    time.sleep(0.3)  # nothing sent: no period passes
    assert emu.ticks == ticks and bench.time == t_sim
    assert robot.clock.now() == t_sim  # the controller's time is the last package's
    robot.clock.sleep_until(t_sim + 0.04)  # waiting on the packages' clock is syncing
    assert robot.clock.now() == pytest.approx(t_sim + 0.04, abs=1e-12) and emu.ticks == ticks + 5
