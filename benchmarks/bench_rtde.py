"""RTDE over loopback: packets lost, period jitter and command round trip, client vs `rockwalk emulate-ur`.

    python benchmarks/bench_rtde.py --seconds 60 [--rate 125] [--scene]

The emulator runs as its own process (the CLI, PyBullet arm; --scene: the whole twin), as a controller would.
Figures printed:
  lost       data packages missing from the stream (timestamp gaps) + packages the client queue dropped
  shortfall  packages received vs rate x wall time: the emulator restarts its clock after falling > 5 periods
             behind (an "overrun"), so its stream has no gaps but its time runs slow; a controller would not
  jitter     arrival interval at the client: p50 / p99 / max, and |interval - period| p99
  round trip the client writes input_int_register_24 = k; the emulator applies it at its next period and
             publishes it back (as output field input_int_register_24); time from send to the first package
             carrying k: p50 / p99 / max (one command every 10 periods)
  servo model twin.robot.servo_model.ServoJ, which the emulator (and PyBulletRobot) runs once per period while
             servoing: CPU time per update (6 joints, a moving target) and per stop-ramp period, in this process
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import _loopback  # noqa: E402

from bridge.rtde.client import RtdeClient  # noqa: E402


def free_host() -> str:
    return _loopback.free_host(9)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rate", type=int, choices=(125, 500), default=500)
    ap.add_argument("--scene", action="store_true", help="emulator backed by the twin scene (arm + object)")
    a = ap.parse_args(argv)
    if not a.seconds > 0:
        raise SystemExit("--seconds must be > 0")
    host = free_host()
    version = "5.11" if a.rate == 500 else "3.15"
    print(f"emulator: {'twin scene' if a.scene else 'bare arm'}, {a.rate} Hz, {a.seconds:g} s", flush=True)
    proc = subprocess.Popen(
        [sys.executable, "-m", "scripts.rockwalk", "emulate-ur", "--host", host, "--controller-version", version,
         "--status-every", "1", *(["--scene"] if a.scene else [])],
        cwd=str(REPO), env=dict(os.environ, PYTHONPATH=str(REPO)), stdout=subprocess.PIPE, text=True)
    try:
        banner = []
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            banner.append(line.rstrip())
            if line.startswith("Ctrl-C"):
                break
        print("\n".join(banner))
        period = 1.0 / a.rate
        c = RtdeClient(host, timeout=2.0, queue_size=1 << 16, stall_periods=a.rate)  # 1 s: measure, don't abort
        c.send_output_setup(["timestamp", "input_int_register_24"], a.rate)
        inp = c.send_input_setup(["input_int_register_24"])
        c.start()
        arrivals, stamps = [], []
        rtt = []
        k = 0
        sent_at: dict[int, float] = {}
        t_start = time.monotonic()
        t_end = t_start + a.seconds
        n = 0
        while time.monotonic() < t_end:
            p = c.receive()
            n += 1
            arrivals.append(p.t_host)
            stamps.append(p["timestamp"])
            echo = p["input_int_register_24"]
            if echo in sent_at:
                rtt.append(p.t_host - sent_at.pop(echo))
            if n % 10 == 0:
                k += 1
                sent_at[k] = time.monotonic()
                c.send(inp, [k])
        wall = time.monotonic() - t_start
        c.close()
    finally:
        proc.terminate()
        try:
            tail = proc.communicate(timeout=10)[0].splitlines()
        except subprocess.TimeoutExpired:
            proc.kill()
            tail = []
    status = [t for t in tail if t.startswith("t=")]
    st = np.diff(np.array(stamps))
    gaps = int(np.sum(np.round(st / period) - 1))
    iv = np.diff(np.array(arrivals)) * 1e3
    dev = np.abs(iv - period * 1e3)
    r = np.array(rtt) * 1e3
    print(f"rate {a.rate} Hz for {a.seconds:g} s over loopback ({host}): {len(stamps)} packages received")
    print(f"lost: {gaps} missing from the stream, {c.stats.dropped} dropped by the client queue")
    print(f"shortfall: {len(stamps)} received in {wall:.2f} s of wall clock, {wall * a.rate:.0f} expected at "
          f"{a.rate} Hz ({1 - len(stamps) / (wall * a.rate):.2%} short; emulator time {stamps[-1] - stamps[0]:.2f} s)")
    print(f"arrival interval ms: p50 {np.percentile(iv, 50):.3f}  p99 {np.percentile(iv, 99):.3f}  max {iv.max():.3f}"
          f"  |interval - period| p99 {np.percentile(dev, 99):.3f}")
    if status:
        print("emulator's last status:", status[-1])
    if len(r):
        print(f"command round trip ms ({len(r)} commands): p50 {np.percentile(r, 50):.3f}  p99 {np.percentile(r, 99):.3f}"
              f"  max {r.max():.3f}  ({len(sent_at)} unanswered)")
    servo_cost()
    return 0


def servo_cost(n: int = 20000) -> None:
    from twin.robot.servo_model import ServoConfig, ServoJ

    s = ServoJ(ServoConfig(period=0.002), (0.0, -1.57, 1.57, -1.57, -1.57, 0.0))
    tgt = np.array(s.q)
    t0 = time.perf_counter()
    for k in range(n):
        tgt[0] += 1e-4
        s.update(tgt)
    t_update = (time.perf_counter() - t0) / n
    t0 = time.perf_counter()
    for _ in range(n):
        s.brake(4.0)
    t_brake = (time.perf_counter() - t0) / n
    print(f"servo model: ServoJ.update {t_update * 1e6:.1f} us per period, brake {t_brake * 1e6:.1f} us "
          f"({n} calls each; the emulator's period is 2000 us at 500 Hz)")


if __name__ == "__main__":
    sys.exit(main())
