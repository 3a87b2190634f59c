"""The dry run end to end in the twin: the controller walks the object, and the run folder says so.

The walks here are short (16 steps, 25 s of simulated time) so the suite stays fast; the 40- and 100-step walks
of the README are measured by benchmarks/bench_gait.py.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from bridge.dry_run import DryRunConfig, run_dry
from twin.model.gait import GaitConfig
from twin.runs.folder import RunFolder

ROOT = Path(__file__).resolve().parents[2]
SUMMARY_KEYS = ("displacement_m", "duration_s", "speed_cm_s", "steps", "fell", "stopped_because",
                "amplitude_deg_mean", "amplitude_deg_sd", "predicted_displacement_m", "ideal_displacement_m",
                "heading_error_deg")


@pytest.fixture(scope="module")
def row1(tmp_path_factory):
    out = tmp_path_factory.mktemp("row1") / "run"
    res = run_dry(DryRunConfig(gait=GaitConfig(steps=16)), out, progress=False)
    return res, RunFolder(out)


def test_row1_walk_holds_the_amplitude(row1):
    """Table I row 1, hand start, the default gait with real (never teleported) moves: no fall, every step
    made, the amplitude (each half-swing's true extreme) within 1 deg of the commanded 14 deg on average with a
    spread under 1 deg, and the relocations aimed at the true zeros."""
    res, run = row1
    s = res.summary
    assert s["stopped_because"] == "steps" and s["steps"] == 16 and not s["fell"]
    assert abs(s["amplitude_deg_mean"] - 14.0) < 1.0 and s["amplitude_deg_sd"] < 1.0, s["amplitudes_deg"]
    assert s["displacement_m"] > 0.15
    assert abs(s["zero_timing_ms_mean"]) < 15 and s["zero_timing_ms_sd"] < 15


def test_row1_walk_matches_the_prediction(row1):
    """The issue's target: the walk within 10 % of the 3D model's prediction of the same controller. It was a
    known gap (-10.7 % here, -12.8 % over 40 steps; now -7.6 % here: 0.2403 m walked, 0.2601 m predicted) until the adaptive estimator's phi_ddot noise went from 0.05 to
    0.01 (its zero-velocity timing scatter halved: the relocations start nearer the true zeros); the 40-step row 1
    is now -9.9 % (README table). Other Table I settings are still -11.6 to -11.9 % (docs/gait.md, limits)."""
    s = row1[0].summary
    print(f"walked {s['displacement_m']:.4f} m, predicted {s['predicted_displacement_m']:.4f} m")
    assert s["displacement_m"] == pytest.approx(s["predicted_displacement_m"], rel=0.10)


def test_run_folder_is_complete(row1):
    res, run = row1
    for name in ("config.toml", "signals.csv", "events.jsonl", "summary.json", "rocking.png", "walk.png",
                 "steps.png"):
        assert (run.path / name).stat().st_size > 0, name
    cfg = tomllib.loads((run.path / "config.toml").read_text())
    assert cfg["gait"]["steps"] == 16 and cfg["kind"] == "dry-run" and "scene" in cfg and "imu" in cfg
    for key in SUMMARY_KEYS:
        assert key in run.summary, key
    sig = run.signals
    for col in ("t", "q0", "target_q5", "tcp_x", "tcp_rz", "apex_cmd_x", "true_phi", "est_phi", "true_theta",
                "est_theta", "true_psi", "est_psi", "amplitude", "phase"):
        assert col in sig, col
    t = sig["t"]
    assert np.all(np.diff(t) > 0) and abs(np.median(np.diff(t)) - 0.008) < 1e-9  # one row per control period
    rel = run.events_of("relocation")
    assert len(rel) == 15  # the 16th step ends the walk
    assert all({"apex_start", "apex_end", "delta", "t_zero", "contact"} <= set(r) for r in rel)
    assert len(run.events_of("zero_velocity")) >= 16
    assert run.events_of("release") and run.events_of("finish")


def test_swing_up_from_rest_reaches_the_amplitude_then_walks(tmp_path):
    res = run_dry(DryRunConfig(gait=GaitConfig(steps=8, start="swing-up"), predict=False), tmp_path / "swing",
                  progress=False, plots=False)
    s = res.summary
    assert s["stopped_because"] == "steps" and not s["fell"]
    assert 1 <= s["swing_up_steps"] <= 4
    amps = s["amplitudes_deg"]
    assert max(amps) > 12.0 and abs(np.mean(amps[-4:]) - 14.0) < 1.5


def test_walk_to_a_goal_stops_there(tmp_path):
    start = (-0.25, 0.0)
    goal = (-0.05, 0.06)
    res = run_dry(DryRunConfig(gait=GaitConfig(goal=goal, steps=60), start_xy=start, predict=False),
                  tmp_path / "goal", progress=False, plots=False)
    assert res.controller.stopped_because == "goal", res.controller.message
    last = np.array(res.controller.apex_waypoints[-1][:2])
    assert np.linalg.norm(last - np.array(goal)) <= 0.05 + 1e-9


def test_an_unreachable_goal_is_refused_before_any_motion(tmp_path):
    with pytest.raises(ValueError, match="--goal 3 0: out of the arm's reach"):
        run_dry(DryRunConfig(gait=GaitConfig(goal=(3.0, 0.0))), tmp_path / "far", progress=False)
    assert not (tmp_path / "far").exists()


def test_sigterm_leaves_a_complete_run_folder(tmp_path):
    """`rockwalk sim` stopped by SIGTERM mid-walk: the arm is stopped, the folder is complete, the summary says
    why."""
    out = tmp_path / "term"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "scripts.rockwalk", "sim", "--steps", "40", "--out", str(out),
                             "--no-predict", "--no-plots", "--quiet"], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:  # until the walk has begun (a relocation logged)
        ev = out / "events.jsonl"
        if ev.exists() and '"relocation"' in ev.read_text():
            break
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    run = RunFolder(out)
    assert run.summary is not None, stderr
    assert run.summary["stopped_because"] == "interrupted"
    assert run.events_of("fault")[-1]["why"] == "interrupted"
    assert len(run.signals["t"]) > 100
