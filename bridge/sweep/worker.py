"""One run of a sweep, in its own process.

`run_isolated(spec, timeout)` (what a Dask task calls) starts `python -m bridge.sweep.worker --spec S --result R`,
a fresh interpreter with its own PyBullet client, and waits at most `timeout` seconds of wall time: a run that
takes longer is killed and reported `hung`; one whose process dies or raises is reported `failed` with the end of
its stderr; the caller (bridge.sweep.engine) records every attempt and retries. A run the stack refuses before
any motion (a ValueError: a walk out of the arm's reach, a gait the model cannot regulate) is `invalid`: a
result of the design, recorded and not retried. The child watches its parent and exits if it goes away (a
killed sweep leaves no orphaned runs behind).

`execute(spec)` runs in the calling process (the child's body, and the tests').
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from bridge.sweep.design import RunSpec

ROOT = Path(__file__).resolve().parents[2]
STATUSES = ("ok", "invalid", "failed", "hung")
#: what a run's row takes from the dry run's summary.json
SUMMARY_KEYS = ("speed_cm_s", "fell", "amplitude_deg_mean", "amplitude_deg_sd", "steps", "stopped_because",
                "displacement_m", "duration_s", "predicted_speed_cm_s", "heading_error_deg")


def amplitude_held(summary: dict, commanded: float, tolerance: float) -> bool:
    """The commanded amplitude held: the mean of the true amplitudes (after the third) within `tolerance` of it
    and their sd within `tolerance` (rad; issue 9's criterion with 1 deg)."""
    m, sd = summary.get("amplitude_deg_mean"), summary.get("amplitude_deg_sd")
    if m is None or sd is None or not (math.isfinite(m) and math.isfinite(sd)):
        return False
    tol = math.degrees(tolerance)
    return abs(m - math.degrees(commanded)) <= tol and sd <= tol


def dry_run_config(spec: RunSpec, folder: str | Path | None = None):
    """The bridge.dry_run.DryRunConfig of a spec; `folder`: where a mass perturbation's preset file goes (it must
    outlive the run)."""
    from bridge.dry_run import DryRunConfig
    from bridge.sweep.perturbation import Perturbation, world_scene
    from twin.config import from_dict
    from twin.model.gait import GaitConfig
    from twin.sim.imu import SimImuConfig
    from twin.sim.scene_config import SceneConfig

    gd = dict(spec.gait)
    if gd.get("goal") is None:
        gd.pop("goal", None)
    gait = from_dict(GaitConfig, gd, where="gait")
    scene = dataclasses.replace(SceneConfig(), **spec.scene) if spec.scene else SceneConfig()
    c = spec.case_values
    base_imu = SimImuConfig()
    imu = dataclasses.replace(base_imu, read_jitter=float(c.get("imu_read_jitter", 0.0)),
                              latency=base_imu.latency + float(c.get("imu_latency", 0.0)))
    pert = Perturbation(**{k: c[k] for k in ("damping_scale", "ab_offset", "mass_scale", "inertia_scale",
                                             "com_shift") if k in c})
    world = None if pert.neutral else world_scene(dataclasses.replace(scene, ab=gait.ab), gait.ab, pert, folder)
    return DryRunConfig(gait=gait, rate=spec.rate, scene=scene, imu=imu, seed=int(c.get("seed", 0)),
                        predict=spec.predict, world_scene=world,
                        start_xy=tuple(spec.start_xy) if spec.start_xy is not None else None)


def execute(spec: RunSpec, run_dir: str | Path | None = None) -> dict:
    """Run the spec here; the row of its result (status ok or invalid)."""
    from bridge.dry_run import run_dry

    t0 = time.perf_counter()
    row = {"status": "ok", "message": "", "worker": f"{socket.gethostname()}:{os.getpid()}"}
    with tempfile.TemporaryDirectory(prefix="rockwalk-sweep-") as tmp:
        try:
            cfg = dry_run_config(spec, tmp)
            res = run_dry(cfg, Path(run_dir) if run_dir is not None else Path(tmp) / "run", progress=False,
                          plots=False)
        except ValueError as e:
            row.update(status="invalid", message=str(e).splitlines()[0][:300])
            row["wall_s"] = time.perf_counter() - t0
            return row
    s = res.summary
    for k in SUMMARY_KEYS:
        row[k] = s.get(k)
    row["amplitude_held"] = amplitude_held(s, cfg.gait.rock, spec.amplitude_tolerance)
    row["message"] = (s.get("message") or "")[:300]
    row["wall_s"] = time.perf_counter() - t0
    return row


def _watch_parent() -> None:
    parent = os.getppid()
    if parent == 1:  # started as the worker that asked for it went away: already an orphan, nobody will read it
        os._exit(3)

    def loop():
        while True:
            time.sleep(1.0)
            if os.getppid() != parent:  # re-parented: whoever started this run is gone
                os._exit(3)

    threading.Thread(target=loop, daemon=True, name="parent-watch").start()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="one sweep run (bridge.sweep.worker)")
    ap.add_argument("--spec", required=True)
    ap.add_argument("--result", required=True)
    ap.add_argument("--run-dir", default=None)
    args = ap.parse_args(argv)
    _watch_parent()
    try:
        import pybullet  # noqa: F401  (its build banner goes to this process's stdout, which nobody reads)
    except ImportError:
        pass
    spec = RunSpec.from_dict(json.loads(Path(args.spec).read_text()))
    row = execute(spec, args.run_dir)
    tmp = Path(args.result + ".tmp")
    tmp.write_text(json.dumps(row, default=float))
    os.replace(tmp, args.result)
    return 0


def run_isolated(spec_dict: dict, timeout: float, run_dir: str | None = None) -> dict:
    """Run a spec in a child process with a wall-time limit (see the module docstring); the row, with `status`
    one of STATUSES, never raises for a failure of the run itself."""
    import resource

    t0 = time.perf_counter()
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    host = socket.gethostname()

    def cpu() -> float:  # the child's CPU time (user + system, s): this worker waits for one child at a time
        ru = resource.getrusage(resource.RUSAGE_CHILDREN)
        return (ru.ru_utime - ru0.ru_utime) + (ru.ru_stime - ru0.ru_stime)

    with tempfile.TemporaryDirectory(prefix="rockwalk-run-") as tmp:
        spec_file, result_file = Path(tmp) / "spec.json", Path(tmp) / "result.json"
        spec_file.write_text(json.dumps(spec_dict))
        cmd = [sys.executable, "-m", "bridge.sweep.worker", "--spec", str(spec_file), "--result", str(result_file)]
        if run_dir is not None:
            cmd += ["--run-dir", str(run_dir)]
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
        env.setdefault("MPLBACKEND", "Agg")
        err_file = Path(tmp) / "stderr.txt"
        with open(err_file, "w") as err:
            proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err, stdin=subprocess.DEVNULL, env=env,
                                    cwd=tmp)
            try:
                rc = proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
                return {"status": "hung", "message": f"no result within {timeout:g} s of wall time (killed)",
                        "wall_s": time.perf_counter() - t0, "cpu_s": cpu(), "worker": f"{host}:{proc.pid}"}
            except BaseException:  # the task was cancelled or the worker is closing: take the run down with it
                proc.kill()
                proc.wait()
                raise
        if rc != 0 or not result_file.exists():
            tail = err_file.read_text(errors="replace").strip().splitlines()
            last = next((ln for ln in reversed(tail) if ln.strip()), f"exit code {rc}")
            return {"status": "failed", "message": f"exit code {rc}: {last.strip()[:300]}",
                    "wall_s": time.perf_counter() - t0, "cpu_s": cpu(), "worker": f"{host}:{proc.pid}"}
        return dict(json.loads(result_file.read_text()), cpu_s=cpu())


if __name__ == "__main__":
    sys.exit(main())
