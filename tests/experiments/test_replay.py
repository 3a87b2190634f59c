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
