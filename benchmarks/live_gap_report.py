"""The report of a 20-step emulated *live* run with a reality gap against its dry run (docs/compare/live/).

    PYTHONPATH=. python benchmarks/live_gap_report.py [--steps 20] [--world twin/presets/worlds/gap_live.toml]
                                                      [--out docs/compare/live] [--work DIR]

What it runs, as an operator would on one machine: the emulator in its own process, the live run over real
sockets in real time (bridge.live_run.run_live, what `rockwalk run` calls; its shadow twin on), then the
comparison:

    rockwalk emulate-ur --scene --hand --imu-tcp 0 --controller-version 3.15 --steps 20 --world WORLD --truth T
    rockwalk run --robot HOST --imu URL --steps 20 --dry-run-first --relaxed-watchdogs --imu-timeout 0.3 --yes
                 --out WORK/live
    rockwalk compare WORK/live WORK/live/dry-run --source est --out OUT

The emulator's world is the "real" one (the world file's reality gap: twin/presets/worlds/gap_live.toml); the
live run's `--dry-run-first` is the twin's own dry run of the identical settings (no world), so the report shows
where the twin was wrong about the "real" object. Source "est": a live run has no truth, only the estimator's angles and the commanded apex.
Relaxed watchdogs and a 0.3 s IMU silence limit: a rehearsal on a shared, loaded 2-core machine (bridge.live_run;
the run's config.toml records both). 125 Hz (a CB3 controller).

Then the report is rendered by headless Chromium (`chromium --headless --screenshot`): the screenshot
(OUT/screenshot.png, copied to docs/figures/compare_live_report.png for the README) is checked not to be blank,
and Chromium's DOM of the page to hold every figure of the report (its <img> tags, data URIs). Prints the
report's overall figures and the load average.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import _loopback  # noqa: E402


def rockwalk(*args: str, **kw) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "scripts.rockwalk", *args], cwd=str(REPO), env=env, text=True,
                          capture_output=True, **kw)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--world", default=str(REPO / "twin/presets/worlds/gap_live.toml"))
    ap.add_argument("--out", default=str(REPO / "docs/compare/live"))
    ap.add_argument("--figure", default=str(REPO / "docs/figures/compare_live_report.png"),
                    help="where the screenshot is copied for the README ('' : nowhere)")
    ap.add_argument("--work", default=None, help="keep the run folders here (default: a temporary folder)")
    ap.add_argument("--hold-grace", type=float, default=0.5,
                    help="s the RTDE backend keeps a held target alive while the controller starts (bridge.live_run, "
                         "0.5 as `rockwalk run`). A world whose AB differs from the gait's (gap_demo.toml) starts the "
                         "bench's arm off the host's start pose: the live run approaches it first, and on a loaded "
                         "machine the controller's start after that took 1.25-2.5 s, past the grace and the relaxed "
                         "0.5 s host watchdog, which tripped (measured at load averages 18-25)")
    ap.add_argument("--imu-timeout", type=float, default=0.3,
                    help="s of IMU silence that stops the arm (`rockwalk run --imu-timeout`; the bench's 0.03, the "
                         "rehearsal tests' 0.15): 0.15 s stopped a 20-step run here at a load average of 20 (0.183 s "
                         "of silence, measured)")
    ap.add_argument("--render-only", action="store_true", help="only render OUT/report.html and check it")
    a = ap.parse_args()
    out = Path(a.out)
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores", flush=True)
    if not a.render_only:
        work_tmp = None
        if a.work:
            work = Path(a.work)
            work.mkdir(parents=True, exist_ok=True)
        else:
            work_tmp = tempfile.TemporaryDirectory(prefix="live-gap-")
            work = Path(work_tmp.name)
        from bridge.emulated_bench import EmulatorProcess
        from bridge.live_run import LiveRunConfig, run_live
        from twin.model.gait import load_gait

        live = work / "live"
        if live.exists():
            shutil.rmtree(live)
        host = _loopback.free_host(11)
        w0 = time.monotonic()
        with EmulatorProcess(host, "--hand", "--imu-tcp", "0", "--controller-version", "3.15", "--steps",
                             str(a.steps), "--world", str(a.world), "--truth", str(work / "truth.csv"),
                             workdir=work) as emu:
            cfg = LiveRunConfig(gait=load_gait("default").with_(steps=a.steps), robot=host, imu=emu.imu_url,
                                dry_run_first=True, relaxed_watchdogs=True, imu_timeout=a.imu_timeout,
                                hold_grace=a.hold_grace)
            res = run_live(cfg, live, report=lambda line: print(line, flush=True), confirm=lambda q: True,
                           plots=False)
        s = res.summary
        print(f"live run ({time.monotonic() - w0:.0f} s wall): {s['steps']} steps, stopped because "
              f"{s['stopped_because']}, A' {s['displacement_m']:.3f} m; dry run "
              f"{s['dry_run']['apex_displacement_m']:.3f} m (A'), {s['dry_run']['steps']} steps", flush=True)
        if s.get("fault") or s["steps"] < a.steps:
            print(f"the live run did not complete its {a.steps} steps: {s.get('message')}", file=sys.stderr)
            return 1
        if out.exists():
            shutil.rmtree(out)
        r = rockwalk("compare", str(live), str(live / "dry-run"), "--source", "est", "--out", str(out))
        print(r.stdout)
        if r.returncode != 0:
            print(r.stderr, file=sys.stderr)
            return 1
        # the shipped report names its runs as WORK/..., not by this machine's paths
        for f in (out / "metrics.json", out / "report.html"):
            f.write_text(f.read_text().replace(str(work), "WORK"))
        if work_tmp is not None:
            work_tmp.cleanup()
    from twin.runs.report import render_in_chromium

    chk = render_in_chromium(out / "report.html", out / "screenshot.png")
    print(f"headless Chromium rendered it: {chk['size'][0]}x{chk['size'][1]} px, {chk['img_in_dom']} figures "
          f"(of {chk['img_in_html']}) and {chk['tables_in_dom']} tables in its DOM, pixel sd {chk['pixel_sd']:.0f}")
    if a.figure:
        shutil.copyfile(out / "screenshot.png", a.figure)
    m = json.loads((out / "metrics.json").read_text())
    print(json.dumps({k: v for k, v in m["overall"].items() if not isinstance(v, (list, dict))}, indent=1))
    print(f"load average {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
