"""The sweep on a real Dask cluster (an embedded LocalCluster of two single-threaded worker processes, each
run in its own process with its own PyBullet client): every run of a small grid recorded once, a hung run
recorded and retried (and retried again when the sweep resumes), and `rockwalk sweep` killed half way and restarted doing only the remaining runs.

The runs are tiny (2 steps of the default gait, ~5-10 s each) so the file stays within a minute or two.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

from bridge.sweep.design import specs, sweep_from_dict
from bridge.sweep.engine import Engine
from bridge.sweep.store import ATTEMPTS, RESULTS, ResultStore, read_results

ROOT = Path(__file__).resolve().parents[2]
GRID = """
[sweep]
gait = "default"
steps = 2
timeout = 300.0
retries = 1

[parameters]
"move.timing" = [0.0, 0.1]

[perturbations]
seed = [0, 1]
"""


@pytest.fixture(scope="module")
def engine():
    with Engine(workers=2) as e:
        yield e


def test_two_local_workers_record_every_run_of_a_grid_once(engine, tmp_path):
    assert engine.workers == 2
    cfg = sweep_from_dict({"sweep": {"gait": "default", "steps": 2, "timeout": 300.0},
                           "parameters": {"move.timing": [0.0, 0.1]},
                           "perturbations": {"seed": [0, 1], "damping_scale": [1.0, 1.2]}})
    runs = specs(cfg)
    assert len(runs) == 8
    with ResultStore(tmp_path / "sw", {"kind": "sweep"}, runs, list(cfg.parameters)) as store:
        counts = engine.run_all(store, runs, timeout=cfg.timeout, retries=cfg.retries, progress=False)
    rows = read_results(tmp_path / "sw")
    assert Counter(r["run_id"] for r in rows) == Counter(s.run_id for s in runs)  # each once, none missing
    assert counts["done"] == 8 and counts["failed"] == 0
    assert all(r["status"] == "ok" and r["steps"] == 2 and r["fell"] is False for r in rows), rows
    # the runs were separate processes, on both workers of the cluster at once
    assert len({r["worker"] for r in rows}) == 8
    by = {r["run_id"]: r for r in rows}
    # the IMU seed and the damper perturbation reach the twin: same point, other case, other walk
    assert by["p0000-c00"]["displacement_m"] != by["p0000-c03"]["displacement_m"]
    attempts = [json.loads(ln) for ln in (tmp_path / "sw" / ATTEMPTS).read_text().splitlines()]
    assert Counter(a["run_id"] for a in attempts) == Counter(s.run_id for s in runs)


def test_a_hung_run_is_killed_recorded_and_retried(engine, tmp_path):
    cfg = sweep_from_dict({"sweep": {"gait": "default", "steps": 2, "timeout": 1.0, "retries": 1},
                           "parameters": {"move.timing": [0.0, 0.1]}})
    runs = specs(cfg)
    with ResultStore(tmp_path / "sw", {"kind": "sweep"}, runs, list(cfg.parameters)) as store:
        counts = engine.run_all(store, runs, timeout=cfg.timeout, retries=cfg.retries, progress=False)
    rows = read_results(tmp_path / "sw")
    assert counts["failed"] == 2
    assert sorted(r["run_id"] for r in rows) == sorted(s.run_id for s in runs)
    assert all(r["status"] == "hung" and r["attempts"] == 2 for r in rows)
    attempts = [json.loads(ln) for ln in (tmp_path / "sw" / ATTEMPTS).read_text().splitlines()]
    assert Counter(a["run_id"] for a in attempts) == {s.run_id: 2 for s in runs}
    # resumed (with time enough): the hung runs are pending again, retried, and their rows replaced
    with ResultStore(tmp_path / "sw", {"kind": "sweep"}, runs, list(cfg.parameters)) as store:
        todo = store.pending()
        assert sorted(s.run_id for s in todo) == sorted(s.run_id for s in runs)
        counts = engine.run_all(store, todo, timeout=300.0, retries=cfg.retries, progress=False)
    assert counts["done"] == 2 and counts["failed"] == 0
    rows = read_results(tmp_path / "sw")
    assert Counter(r["run_id"] for r in rows) == Counter(s.run_id for s in runs)  # one row each, not two
    assert all(r["status"] == "ok" and r["attempts"] == 3 and r["steps"] == 2 for r in rows), rows
    attempts = [json.loads(ln) for ln in (tmp_path / "sw" / ATTEMPTS).read_text().splitlines()]
    for s in runs:
        mine = [a for a in attempts if a["run_id"] == s.run_id]
        assert [a["attempt"] for a in mine] == [1, 2, 3]
        assert [a["status"] for a in mine] == ["hung", "hung", "ok"]


def _sweep(grid: Path, out: Path, workers: int) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "scripts.rockwalk", "sweep", str(grid), "--out", str(out),
                             "--workers", str(workers), "--quiet", "--no-plots", "--json"], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def test_sweep_killed_half_way_resumes_with_only_the_remaining_runs(tmp_path):
    grid = tmp_path / "grid.toml"
    grid.write_text(GRID)
    out = tmp_path / "out"
    proc = _sweep(grid, out, 1)
    deadline = time.monotonic() + 240
    try:
        while time.monotonic() < deadline:
            if (out / RESULTS).exists() and len(read_results(out)) >= 2:
                break
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.2)
        else:
            pytest.fail("the sweep recorded no 2 runs in 240 s")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the whole sweep at once: command, cluster, the run in flight
        proc.communicate()
    before = {r["run_id"] for r in read_results(out)}
    assert 2 <= len(before) < 4
    proc = _sweep(grid, out, 2)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    report = json.loads(stdout)
    assert report["runs"] == 4 and report["recorded"] == 4 and report["ok"] == 4 and not report["interrupted"]
    rows = read_results(out)
    assert Counter(r["run_id"] for r in rows) == {f"p{p:04d}-c{c:02d}": 1 for p in (0, 1) for c in (0, 1)}
    attempts = [json.loads(ln) for ln in (out / ATTEMPTS).read_text().splitlines()]
    done = Counter(a["run_id"] for a in attempts if a["status"] == "ok")
    assert all(done[r] == 1 for r in before)  # the runs done before the kill were not run again
    assert sum(done.values()) == 4
