"""An emulated live run on one machine, measured: `rockwalk emulate-ur --scene --hand` in its own process (the
twin as the bench: the UR10 over RTDE on 127.0.x.y, the scene's simulated BNO055 streamed as $RWIMU over TCP or a
pty), and `rockwalk run`'s library (bridge.live_run.run_live) in this one, over real sockets, in real time.

    PYTHONPATH=. python benchmarks/bench_live.py --rate 125 --steps 20 [--gait G] [--start-xy X Y] [--pty] [--busy 2]
        [--dry-run-first]

Figures printed:
  walk        steps, why it stopped, A' displacement as the controller tracks it (the arm's hole), speed, the
              estimated amplitude (mean +- sd after step 3) against the commanded one
  truth       what the emulator's world did (its --truth file): the apex foot's true displacement, the largest
              |phi| (no fall: below the supervisor's 40 deg)
  dry run     (--dry-run-first) the same settings in the twin (bridge.dry_run), its figures, and live / dry
  events      per relocation: its start against the zero it was planned for (t_start - t_zero, ms), how early
              the zero was predicted (t_zero - detection, ms), and the zero's estimated time (est_phi_dot's sign
              change in signals.csv) against the planned t_zero
  loop        the controller loop's period as the host sees it (signals' t intervals), its compute per period,
              the servo stream (bridge.rtde.backend.LinkTiming: package arrival interval, package -> servo_j
              response, commands that missed their period), p50 / p99 / max
  --busy N    N processes spinning on the CPU during the run (the machine's own load comes on top: load average
              printed)
  --table     once per rate (125, 500 Hz) and busy load (0, 2 processes), each run in its own process with the
              other flags given, then one table of the loop timing: compute per period, servo_j lateness
              (package -> command), package interval, missed commands

    PYTHONPATH=. python benchmarks/bench_live.py --table --steps 20 --relaxed-watchdogs --imu-timeout 0.15
  --emulator-cost   the emulated bench's CPU time per controller period at 125 and 500 Hz, ticked unpaced (what
              keeping real time needs of a core)
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import _loopback  # noqa: E402

from bridge.emulated_bench import EmulatorProcess, truth_walk  # noqa: E402
from bridge.live_run import LiveRunConfig, run_live  # noqa: E402
from twin.control.config import SupervisorConfig  # noqa: E402
from twin.model.gait import load_gait  # noqa: E402
from twin.runs.folder import RunFolder  # noqa: E402


def free_host() -> str:
    return _loopback.free_host(8)


def pct(a, scale=1.0) -> str:
    a = np.asarray(a, dtype=float) * scale
    if a.size == 0:
        return "n/a"
    return f"p50 {np.percentile(a, 50):.2f}, p99 {np.percentile(a, 99):.2f}, max {a.max():.2f}"


def event_timing(run: RunFolder, truth_csv: Path, link_timing) -> dict:
    """Per relocation: its start against the zero it was planned for, how early that zero was predicted, and the
    planned zero against the true one -- the dry run's definition (twin.runs.summary.free_swing_timing: the
    vertex of a parabola through the true phi over the 0.2 s before the forecast), on the emulator's truth, the
    host times mapped onto the emulator's clock through the RTDE timestamps."""
    from twin.runs.summary import free_swing_timing

    ev = run.events
    d = np.genfromtxt(truth_csv, delimiter=",", names=True)
    zeros = {round(e["t_zero"], 6): e for e in ev if e.get("event") == "zero_velocity"}
    rel = [e for e in ev if e.get("event") == "relocation"]
    start_lag = [e["t_start"] - e["t_zero"] for e in rel]
    lead = [e["t_zero"] - zeros[round(e["t_zero"], 6)]["t"] for e in rel if round(e["t_zero"], 6) in zeros]
    tz = link_timing.to_controller([e["t_zero"] for e in rel])
    err = free_swing_timing(d["t"], d["phi"], list(tz))
    return {"relocations": len(rel), "start_minus_zero_ms": np.array(start_lag) * 1e3,
            "prediction_lead_ms": np.array(lead) * 1e3, "zero_minus_true_ms": err[np.isfinite(err)] * 1e3}


def table(argv: list[str], busy_levels=(0, 2), rates=(125, 500)) -> int:
    """--table: this benchmark once per rate and busy load (each in its own process, `argv`'s other flags passed
    on), then the loop-timing figures of all of them in one table."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-live-table-") as tmp:
        for rate in rates:
            for busy in busy_levels:
                js = Path(tmp) / f"r{rate}_b{busy}.json"
                cmd = [sys.executable, __file__, *argv, "--rate", str(rate), "--busy", str(busy), "--json", str(js)]
                print(f"--- {rate} Hz, {busy} busy processes: {' '.join(cmd[1:])}", flush=True)
                load0 = os.getloadavg()[0]
                cpu0 = os.times()
                subprocess.run(cmd, cwd=str(REPO))
                cpu1 = os.times()
                fig = json.loads(js.read_text()) if js.exists() else None
                rows.append((rate, busy, load0, fig, (cpu1.children_user + cpu1.children_system)
                             - (cpu0.children_user + cpu0.children_system)))
    print("\nloop timing over real TCP (ms; p50 / p99 / max); load average before each run")
    print(f"{'rate':>5} {'busy':>4} {'load':>5} {'stopped because':>16} {'steps':>5} {'compute per period':>22} "
          f"{'servo_j lateness':>22} {'package interval':>22} {'missed':>7} {'run':>4}")

    def cell(d):
        return "n/a" if not d else f"{d['p50']:.2f} / {d['p99']:.1f} / {d['max']:.0f}"

    for rate, busy, load, fig, _cpu in rows:
        if fig is None:
            print(f"{rate:>5} {busy:>4} {load:>5.1f} {'(no figures)':>16}")
            continue
        t = fig["robot_link"]["timing"]
        print(f"{rate:>5} {busy:>4} {load:>5.1f} {fig['stopped_because']:>16} {fig['steps']:>5} "
              f"{cell(fig['compute_ms']):>22} {cell(t['response_ms']):>22} {cell(t['arrival_ms']):>22} "
              f"{100 * (t['late_fraction'] or 0):>6.2f}% {t['late_run']:>4}")
    print("compute per period: the controller's own work in a period (ControllerResult.cost_per_period_s); servo_j "
          "lateness: from the package's arrival to the servo_j answering it being sent (LinkTiming.response); "
          "missed: commands that came after the program's next period had read the registers (LinkTiming.late)")
    return 0


class _NullSink:
    """An IMU line sink that takes every line (bridge.imu_stream's sink interface): the formatting is measured, not
    a socket."""

    def on_start(self):
        pass

    def wait(self, timeout):
        return True

    def write_line(self, line):
        return True

    def close(self):
        pass


def emulator_cost(rates=(125, 500), seconds: float = 4.0) -> int:
    """--emulator-cost: the emulated bench's CPU per controller period, ticked as fast as it goes (no client,
    the arm held, the object released and rocking, the IMU formatted as $RWIMU lines): what real time needs."""
    from bridge.emulated_bench import EmulatedBench
    from bridge.rtde.emulator import UrEmulator

    print(f"emulated bench (twin scene + simulated BNO055 + RTDE outputs), ticked without pacing; load average "
          f"{os.getloadavg()[0]:.2f}, {os.cpu_count()} cores")
    for rate in rates:
        bench = EmulatedBench(load_gait("default"), sink=_NullSink(), release_at=0.0)
        emu = UrEmulator(bench, host="127.0.0.1", rtde_port=0, dashboard_port=0, script_port=0,
                         controller_version="5.11" if rate == 500 else "3.15", start=False, realtime=False)
        try:
            n = int(seconds * rate)
            c0, w0 = time.process_time(), time.perf_counter()
            for _ in range(n):
                emu.tick()
            cpu, wall = time.process_time() - c0, time.perf_counter() - w0
        finally:
            emu.close()
            bench.close()
        per = cpu / n
        print(f"  {rate} Hz: {n} periods ({seconds:g} s simulated), CPU {1e3 * per:.3f} ms per period = "
              f"{100 * per * rate:.1f} % of a core for real time (wall {1e3 * wall / n:.3f} ms per period)")
    return 0


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--table" in argv:
        return table([a for a in argv if a != "--table"])
    if "--emulator-cost" in argv:
        return emulator_cost()
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rate", type=int, choices=(125, 500), default=125)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--gait", default="default")
    ap.add_argument("--speed-fraction", type=float, default=None,
                    help="the safety filter's joint caps (rockwalk run's flag; default its 0.25): a gait declaring more "
                         "is refused")
    ap.add_argument("--tcp-speed-max", type=float, default=None, help="the safety filter's TCP cap, m/s (default 0.5)")
    ap.add_argument("--start-xy", type=float, nargs=2, default=None, metavar=("X", "Y"),
                    help="A' at the start (world, m; default: the dry run's)")
    ap.add_argument("--pty", action="store_true", help="the IMU over a pty (default: socket:// over TCP)")
    ap.add_argument("--busy", type=int, default=0, help="spinning processes during the run")
    ap.add_argument("--imu-timeout", type=float, default=None, help=f"s (default the supervisor's {SupervisorConfig().imu_timeout:g})")
    ap.add_argument("--dry-run-first", action="store_true")
    ap.add_argument("--relaxed-watchdogs", action="store_true",
                    help="bridge.live_run.LiveRunConfig.relaxed_watchdogs (a loaded machine)")
    ap.add_argument("--no-shadow", action="store_true",
                    help="no shadow twin beside the run (rockwalk run --no-shadow): its process shares the 2 cores")
    ap.add_argument("--out", default=None, help="run folder (default: a temporary one, removed)")
    ap.add_argument("--json", default=None, metavar="FILE", help="also write the figures as JSON")
    ap.add_argument("--table", action="store_true", help="125 and 500 Hz, 0 and 2 busy processes: one table")
    ap.add_argument("--emulator-cost", action="store_true", help="the emulated bench's CPU per period, unpaced")
    a = ap.parse_args(argv)
    host = free_host()
    version = "5.11" if a.rate == 500 else "3.15"
    tmp = tempfile.TemporaryDirectory(prefix="bench-live-")
    work = Path(tmp.name)
    out = Path(a.out) if a.out else work / "run"
    truth = work / "truth.csv"
    imu_flags = ["--imu-pty"] if a.pty else ["--imu-tcp", "0"]
    print(f"emulated live run: {a.gait} gait, {a.steps} steps, {a.rate} Hz (controller {version}), IMU over "
          f"{'a pty' if a.pty else 'TCP'}, {host}; {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}"
          f", {a.busy} busy processes; IMU silence limit {a.imu_timeout or SupervisorConfig().imu_timeout:g} s, "
          f"{'relaxed' if a.relaxed_watchdogs else 'the real'} watchdogs", flush=True)
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(a.busy)]
    emu = None
    try:
        start = ["--start-xy", *(f"{x:g}" for x in a.start_xy)] if a.start_xy else []
        emu = EmulatorProcess(host, "--hand", *imu_flags, "--controller-version", version, "--gait", a.gait,
                              "--steps", str(a.steps), "--truth", str(truth), *start, workdir=work)
        gait = load_gait(a.gait).with_(steps=a.steps)
        cfg = LiveRunConfig(gait=gait, robot=host, imu=emu.imu_url, imu_timeout=a.imu_timeout,
                            dry_run_first=a.dry_run_first, relaxed_watchdogs=a.relaxed_watchdogs,
                            start_xy=tuple(a.start_xy) if a.start_xy else None, speed_fraction=a.speed_fraction,
                            tcp_speed_max=a.tcp_speed_max, shadow=not a.no_shadow)
        t0 = time.monotonic()
        res = run_live(cfg, out, report=lambda line: print("  | " + line, flush=True), confirm=lambda q: True,
                       plots=False)
        wall = time.monotonic() - t0
    finally:
        if emu is not None:
            emu.close()
        for p in busy:
            p.kill()
            p.wait()
    load = os.getloadavg()[0]
    s = res.summary
    run = RunFolder(out)
    if "t" not in run.signals or res.controller is None:
        print(f"walk: none: stopped because {s.get('stopped_because')} ({s.get('message')})")
        tmp.cleanup()
        return 1
    tr = truth_walk(truth, res.controller, res.link_timing)
    et = event_timing(run, truth, res.link_timing)
    sig = run.signals
    ts = np.asarray(sig["t"], dtype=float)
    cost = np.asarray(res.controller.cost_per_period_s)
    lt = s["robot_link"]["timing"]
    th, st = np.asarray(res.link_timing.t_host), np.asarray(res.link_timing.stamp)
    clock_ratio = float((st[-1] - st[0]) / (th[-1] - th[0])) if len(th) > 1 else math.nan
    fig = {"rate_hz": a.rate, "steps": s["steps"], "stopped_because": s["stopped_because"],
           "apex_displacement_m": s["displacement_m"], "duration_s": s["duration_s"], "speed_cm_s": s["speed_cm_s"],
           "amplitude_deg_mean": s["amplitude_deg_mean"], "amplitude_deg_sd": s["amplitude_deg_sd"],
           "commanded_deg": math.degrees(gait.rock), "truth": tr, "wall_s": wall, "load_after": load,
           "imu_link": s["imu_link"], "robot_link": s["robot_link"], "emulator_clock_ratio": clock_ratio,
           "loop_interval_ms": {"p50": float(np.percentile(np.diff(ts) * 1e3, 50)),
                                "p99": float(np.percentile(np.diff(ts) * 1e3, 99)),
                                "max": float(np.max(np.diff(ts) * 1e3))},
           "compute_ms": {"p50": float(np.percentile(cost * 1e3, 50)), "p99": float(np.percentile(cost * 1e3, 99)),
                          "max": float(cost.max() * 1e3)}}
    print(f"walk: {s['steps']} steps, stopped because {s['stopped_because']}"
          + (f" ({s.get('message')})" if s.get("fault") else ""))
    print(f"  A' (controller, zigzag-free) {s['displacement_m']:.3f} m over {s['apex_span_s']:.1f} s = {s['speed_cm_s']:.2f} cm/s; "
          f"amplitude {s['amplitude_deg_mean']:.2f} +- {s['amplitude_deg_sd']:.2f} deg (estimated; commanded "
          f"{math.degrees(gait.rock):.1f})")
    print(f"truth (emulator's world, its clock): disk centre moved {tr['displacement_m']:.3f} m from the release to "
          f"the last step zero in {tr.get('duration_s', 0):.1f} s ({tr.get('speed_cm_s', 0):.2f} cm/s); largest |phi| "
          f"{tr['phi_max_deg']:.1f} deg ({'no fall' if tr['phi_max_deg'] < 40 else 'FELL'})")
    dry = s.get("dry_run")
    if dry:
        fig["dry_run"] = dry
        r_apex = s["displacement_m"] / dry["apex_displacement_m"] if dry["apex_displacement_m"] else math.nan
        r_true = tr["displacement_m"] / dry["displacement_m"] if dry["displacement_m"] else math.nan
        r_speed = tr.get("speed_cm_s", math.nan) / dry["speed_cm_s"] if dry["speed_cm_s"] else math.nan
        r_host_speed = s["speed_cm_s"] / dry["apex_speed_cm_s"] if dry.get("apex_speed_cm_s") else math.nan
        fig["live_over_dry"] = {"apex_displacement": r_apex, "true_displacement": r_true, "true_speed": r_speed,
                                "host_speed": r_host_speed}
        print(f"dry run (same settings): {dry['steps']} steps, true {dry['displacement_m']:.3f} m in "
              f"{dry['duration_s']:.1f} s ({dry['speed_cm_s']:.2f} cm/s), A' {dry['apex_displacement_m']:.3f} m "
              f"({dry['apex_speed_cm_s']:.2f} cm/s), amplitude "
              f"{dry['amplitude_deg_mean']:.2f} +- {dry['amplitude_deg_sd']:.2f} deg (true)")
        print(f"  live / dry: true displacement {r_true:.3f}, true speed (emulator's clock) {r_speed:.3f}; the controller's "
              f"A' figure {r_apex:.3f}, its speed (host's clock) {r_host_speed:.3f}")
    print(f"events: {et['relocations']} relocations; start - planned zero (ms) {pct(et['start_minus_zero_ms'])}; "
          f"zero predicted ahead by (ms) {pct(et['prediction_lead_ms'])}; planned zero - true zero (ms) mean "
          f"{np.mean(et['zero_minus_true_ms']):.1f}, sd {np.std(et['zero_minus_true_ms']):.1f}, "
          f"{pct(np.abs(et['zero_minus_true_ms']))} (abs)")
    fig["events"] = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in et.items()}
    print(f"loop: period seen by the host (ms) {pct(np.diff(ts), 1e3)}; compute per period (ms) {pct(cost, 1e3)}")
    def ms(d):
        return "n/a" if d is None else f"p50 {d['p50']:.2f}, p99 {d['p99']:.2f}, max {d['max']:.2f}"

    print(f"  servo stream: {lt['packages']} packages; arrival interval (ms) {ms(lt['arrival_ms'])}; package -> "
          f"servo_j (ms) {ms(lt['response_ms'])}; commands that missed their period: {lt['late']} "
          f"({100 * (lt['late_fraction'] or 0):.2f} %), at most {lt['late_run']} in a row; safety filter scaled "
          f"{s['robot_link']['scaled']}")
    print(f"  the emulator's clock ran at {clock_ratio:.3f} of the host's while servoing (1: real time; below: it "
          f"fell behind and restarted its clock, a loaded machine)")
    il = s["imu_link"]
    print(f"  IMU: {il['samples']} samples, {il['bad']} bad, {il['dropped']} dropped; wall {wall:.1f} s, load "
          f"average after {load:.2f}")
    if a.json:
        Path(a.json).write_text(json.dumps(fig, indent=1, default=float))
    tmp.cleanup()
    return 0 if s["stopped_because"] in ("steps", "goal") else 1


if __name__ == "__main__":
    raise SystemExit(main())
