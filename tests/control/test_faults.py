"""Supervision in the twin: each fault the controller must survive, injected into the world of a dry run
(bridge.dry_run.World), with the controller seeing it only through its sensors and its robot."""
from __future__ import annotations


import numpy as np

from bridge.dry_run import DryRunConfig, Faults, run_dry
from twin.model.gait import GaitConfig, MoveConfig
from twin.runs.folder import RunFolder

GAIT = GaitConfig(steps=20)


def _run(tmp_path, faults: Faults, name: str, **kw):
    cfg = DryRunConfig(gait=kw.pop("gait", GAIT), faults=faults, predict=False, **kw)
    res = run_dry(cfg, tmp_path / name, progress=False, plots=False)
    return res, RunFolder(tmp_path / name)


def _complete(run: RunFolder):
    assert run.summary is not None and run.summary["steps"] >= 0
    assert len(run.signals["t"]) > 10
    assert run.events_of("start")


def _joint_speed(run: RunFolder) -> tuple[np.ndarray, np.ndarray]:
    s = run.signals
    t = s["t"]
    q = np.column_stack([s[f"q{i}"] for i in range(6)])
    return t[1:], np.max(np.abs(np.diff(q, axis=0)), axis=1) / np.diff(t)


def test_imu_stops_mid_gait_arm_stopped_within_100_ms(tmp_path):
    """The IMU link dies in the middle of a relocation made as fast as the speed caps allow (the worst case: a
    0.3 s move is stretched until its fastest joint is at 85 % of its cap): the controller sees the silence after
    imu_timeout and stops the arm; every joint is at rest (slower than 0.01 rad/s, under 2 % of the peak joint
    speed) within 100 ms of the last sample."""
    fast = GaitConfig(steps=20, move=MoveConfig(duration=0.3))
    probe, _ = _run(tmp_path, Faults(), "probe", gait=fast.with_(steps=3))
    rel = probe.controller.relocations[1]
    t_fail = rel["t_start"] + 0.45 * rel["duration"]  # mid-move
    res, run = _run(tmp_path, Faults(imu_stop=t_fail), "imu", gait=fast)
    assert res.controller.stopped_because == "imu_silent"
    _complete(run)
    t, v = _joint_speed(run)
    peak = float(np.max(v[t < t_fail]))
    assert peak > 0.3  # moving as fast as the caps allow this move (tool0 at its TCP cap) when the link died
    last_sample = max(e for e in [t_fail])  # samples stop at t_fail (t_host >= t_fail are never delivered)
    at_rest = t[(t > last_sample) & (v < 0.01)]
    assert at_rest.size, "the arm never came to rest"
    assert at_rest[0] - last_sample <= 0.100, f"at rest {1e3 * (at_rest[0] - last_sample):.0f} ms after the last sample"
    fault = run.events_of("fault")[0]
    assert fault["why"] == "imu_silent" and fault["t"] - last_sample <= 0.05 + 0.0085


def test_knocked_over_aborts_and_holds_the_apex(tmp_path):
    """An impulse knocks the object sideways between two relocations: the tilt leaves the safe range, the
    controller aborts (fall), the arm comes to rest and stays there."""
    res, run = _run(tmp_path, Faults(knock=6.0, knock_impulse=2.5), "knock")
    assert res.controller.stopped_because == "fall", res.controller.message
    _complete(run)
    t, v = _joint_speed(run)
    t_fault = run.events_of("fault")[0]["t"]
    assert np.all(v[t > t_fault + 0.4] < 1e-3)  # held still after the ramp


def test_robot_error_is_a_clean_abort_with_the_log_kept(tmp_path):
    """The robot protective-stops mid-walk: the controller ends with robot_error, the run folder is complete
    and the fault is in the events with the backend's message."""
    res, run = _run(tmp_path, Faults(protective_stop=5.0), "pstop")
    assert res.controller.stopped_because == "robot_error"
    assert "ProtectiveStop" in res.controller.message
    _complete(run)
    assert run.summary["stopped_because"] == "robot_error"
    assert any(e["why"] == "robot_error" for e in run.events_of("fault"))


def test_walk_into_the_pedestal_stops_before_the_object_reaches_it(tmp_path):
    """A walk whose object would run into the robot's pedestal (the twin's box under the base; its disk trails
    the apex and reaches a rim radius to the side): the controller stops walking with the apex held at the zero
    before the swing that would come within the workcell's margin, every swing it made planned outside it. The
    same walk with no pedestal in the scene (and none in the workcell) walks on: it was the pedestal that stopped
    it, not the reach. (The pre-motion check, with the prediction, refuses it before any motion:
    tests/bridge/test_preflight.py.)"""
    gait = GaitConfig(steps=10)
    res, run = _run(tmp_path, Faults(), "pedestal", gait=gait, start_xy=(0.3, -0.40))
    _complete(run)
    assert res.summary["stopped_because"] == "workspace"
    (fault,) = run.events_of("fault")
    assert "pedestal" in fault["message"]
    rel = run.events_of("relocation")
    assert 2 <= len(rel) < gait.steps
    from twin.control.config import Workcell

    margin = Workcell().pedestal_margin  # the twin's workcell keeps the default (bridge.dry_run.twin_workcell)
    assert all(r["pedestal_clearance"] >= margin for r in rel)
    # held up to the stop: the amplitude within 1.5 deg of the command after the first steps
    arrivals = np.degrees(res.controller.arrivals[2:])
    assert np.all(np.abs(arrivals - np.degrees(gait.rock)) < 1.5)
    import dataclasses

    from twin.sim.scene_config import SceneConfig

    free, run_free = _run(tmp_path, Faults(), "no-pedestal", gait=gait, start_xy=(0.3, -0.40),
                          scene=dataclasses.replace(SceneConfig(), pedestal=False))
    assert free.summary["stopped_because"] == "steps"
    assert all(r["pedestal_clearance"] is None for r in run_free.events_of("relocation"))  # inf: null in JSON
