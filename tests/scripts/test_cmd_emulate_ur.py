"""`rockwalk emulate-ur` as a user runs it: a child process on a 127.0.x.y address, driven by the project's
RtdeRobot (and bad flags rejected with exit 2 before anything is bound)."""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from bridge.rtde import script as rs
from bridge.rtde.backend import RtdeRobot
from bridge.safety import SafetyConfig
from rtde_fixtures import loopback_host
from scripts import rockwalk

REPO = Path(__file__).resolve().parents[2]
# wide watchdog/stall windows: this test is about the CLI and the scene, not about timing on a loaded machine
RELAXED = dict(stall_periods=50.0, safety=SafetyConfig(watchdog_timeout=0.5),
               script_config=rs.ServoScriptConfig.for_period(0.008, watchdog_hz=2.0, stale_limit=60, max_step=0.2))


class Cli:
    def __init__(self, *flags: str, timeout: float = 60.0, sigint_ignored: bool = False):
        self.host = loopback_host()
        cmd = [sys.executable, "-m", "scripts.rockwalk", "emulate-ur", "--host", self.host, *flags]
        if sigint_ignored:  # started as a non-interactive shell starts a background job: SIGINT ignored, then exec
            cmd = [sys.executable, "-c", "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_IGN); "
                   "os.execv(sys.executable, [sys.executable, *sys.argv[1:]])", *cmd[1:]]
        self.proc = subprocess.Popen(cmd, cwd=str(REPO), env=dict(os.environ, PYTHONPATH=str(REPO)),
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self._ready = threading.Event()
        threading.Thread(target=self._read, daemon=True).start()
        if not self._ready.wait(timeout):
            self.close()
            raise RuntimeError(f"emulate-ur did not start: {self.lines}")

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())
            if line.startswith("Ctrl-C"):
                self._ready.set()
        self._ready.set()

    def close(self) -> tuple[int, str]:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        return self.proc.returncode, self.proc.stderr.read()


def test_ctrl_c_stops_it_even_when_started_with_sigint_ignored():
    """A process started with SIGINT ignored (a script's `rockwalk ... &`) still stops on SIGINT: the command
    restores Python's KeyboardInterrupt (scripts.rockwalk._interruptible); before, it ran on until killed."""
    cli = Cli(sigint_ignored=True)
    rc, err = cli.close()  # SIGINT, then at most 10 s before a SIGKILL
    assert rc == 0, err[-2000:]
    assert "stopping" in cli.lines


def test_scene_emulator_serves_the_project_servo_program():
    cli = Cli("--scene", "--controller-version", "3.15", "--status-every", "0.5")
    try:
        banner = "\n".join(cli.lines)
        assert "twin scene: arm + object" in banner and "rockwalk_servo" in banner and "125 Hz" in banner
        with RtdeRobot(cli.host, **RELAXED) as r:
            st = r.sync()
            q0 = np.array(st.q)
            # the joints hold the object at rest (IK), not the bare arm's default posture
            assert np.max(np.abs(q0 - np.radians([0, -90, 90, -90, -90, 0]))) > 0.3
            goal = q0 + np.array([0.03, 0.0, 0.0, 0.0, 0.0, 0.0])  # ~2 cm of apex motion: the object rocks
            st = r.move_j(goal, speed=0.2, accel=1.0)
            assert np.max(np.abs(np.array(st.q) - goal)) <= r.settle_position_tol
            assert r.faults_seen == []
        time.sleep(1.2)  # a few status lines with the object's rocking angle
        phis = [float(l.split("phi_deg=")[1]) for l in cli.lines if "phi_deg=" in l]
        assert phis and all(math.isfinite(v) and abs(v) < 30 for v in phis)
    finally:
        rc, err = cli.close()
    assert rc == 0, err[-2000:]
    assert "stopping" in cli.lines


@pytest.mark.parametrize("flags,message", [
    (["--gui"], "--gui needs --scene"),
    (["--scene", "--q0-deg", "0", "0", "0", "0", "0", "0"], "--q0-deg does not apply"),
    (["--apex-height", "1.2"], "--apex-height needs --scene"),
    (["--scene", "--apex-height", "-1"], "--apex-height must be"),
    (["--scene", "--apex-height", "1.4"], "below the grip distance"),
    (["--host", "localhost"], "--host must be an IP address"),
    (["--seconds", "0"], "--seconds must be > 0"),
])
def test_bad_flags_exit_2_with_the_flag_named(flags, message, capsys):
    host = [] if "--host" in flags else ["--host", "127.0.0.1"]
    rc = rockwalk.main(["emulate-ur", *host, *flags])
    err = capsys.readouterr().err
    assert rc == 2 and message in err, err
