"""Replay: the twin driven along a run's measured joints reproduces a twin run (the replay's object is driven
only by the recorded arm, never by the controller), and a replay in another world moves differently."""
from __future__ import annotations

import math

import numpy as np

from twin.experiments.replay import ReplayConfig, replay
from twin.runs.folder import RunFolder


def test_the_replay_of_a_twin_run_reproduces_it(twin_run, tmp_path):
    res = replay(twin_run, tmp_path / "rep", ReplayConfig(seed=11))
    a, b = RunFolder(twin_run), RunFolder(res.out)
    assert res.rows == len(a.signals["t"]) and b.config["kind"] == "replay"
    assert np.array_equal(a.signals["t"], b.signals["t"])
    # the arm follows the measured joints: at each row the twin's q is the run's, to 1e-5 rad typically (the
    # servo is a first-order lag until the object's load on the joints acts: 1.4e-4 rad at worst, measured)
    dq = np.abs(np.column_stack([b.signals[f"q{i}"] - a.signals[f"q{i}"] for i in range(6)]))
    assert np.median(dq) < 1e-5 and np.max(dq) < 1e-3
    # so the object rocks as it did (the run's own truth, which the replay never reads)
    dphi = b.signals["true_phi"] - a.signals["true_phi"]
    assert math.degrees(np.sqrt(np.mean(dphi ** 2))) < 0.3
    assert np.hypot(b.signals["true_centre_x"][-1] - a.signals["true_centre_x"][-1],
                    b.signals["true_centre_y"][-1] - a.signals["true_centre_y"][-1]) < 0.005
    # the copied decisions, and the replay's own estimator on its own IMU (another seed: not the run's samples)
    assert len(b.events_of("relocation")) == len(a.events_of("relocation"))
    walk = np.array([p == "walk" for p in a.signals["phase"]])  # the run's estimator stops at the finish
    d_est = np.abs(b.signals["est_phi"] - a.signals["est_phi"])[walk]
    assert math.degrees(np.sqrt(np.nanmean(d_est ** 2))) < 1.0 and np.all(d_est[np.isfinite(d_est)] != 0.0)


def test_the_replay_tracks_the_heading_as_the_controller_does(twin_run, tmp_path):
    """The controller reads psi from the fused orientation (twin.estimation.heading), not from the estimator's
    psi_dot: the replay does the same, so with the run's own IMU seed (the replay's default) its est_psi is the
    run's (0.018 deg rms, measured), where the integral of psi_dot it used to take was 1.85 deg rms off (3.1 deg
    at worst, measured) -- the two headings differ that much on this walk."""
    from twin.experiments.replay import run_heading_source

    a = RunFolder(twin_run)
    assert run_heading_source(a) == "imu"  # the run does not say: the controller's default
    b = RunFolder(replay(twin_run, tmp_path / "rep").out)
    walk = np.array([p == "walk" for p in a.signals["phase"]])
    d = np.degrees(b.signals["est_psi"] - a.signals["est_psi"])[walk]
    assert np.all(np.isfinite(d)) and np.sqrt(np.mean(d ** 2)) < 0.2 and np.max(np.abs(d)) < 0.5
