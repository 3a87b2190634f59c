"""Shared fixtures of the RTDE tests: a kinematic stand-in arm, loopback address allocation, the PyBullet arm.

KinematicArm is ONLY for codec/protocol-level tests (it moves each joint towards its target at its speed
cap, exactly). End-to-end tests use `pybullet_arm()`: twin.sim.arm.Ur10Arm, skipped while it does not exist.
"""
from __future__ import annotations

import itertools
import os
import socket
from typing import Sequence

import numpy as np
import pytest

from twin.model.ur10 import UR10

UR10_HOME = (0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0)

# a distinct loopback address per emulator: ur_rtde needs the standard ports, so tests must not share an address.
# Offset by the pytest-xdist worker and process id so concurrent runs on the machine rarely collide.
_base = 10 + (os.getpid() % 40) * 5
_counter = itertools.count()


def _port_free(host: str, port: int) -> bool:
    s = socket.socket()
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((host, port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def loopback_host() -> str:
    """A 127.0.x.y address whose standard UR ports (30004, 29999, 30003) are free right now."""
    for _ in range(500):
        n = next(_counter) + _base
        host = f"127.0.{(n // 250) % 250 + 2}.{n % 250 + 2}"
        if all(_port_free(host, p) for p in (30004, 29999, 30003)):
            return host
    raise RuntimeError("no free loopback address for an emulator")


class KinematicArm:
    """SimulatedArm stand-in: joints move towards their targets at most qd_max * dt per step, exactly."""

    time_step = 0.001

    def __init__(self, q0: Sequence[float] = UR10_HOME):
        self._q = np.array(q0, dtype=float)
        self._qd = np.zeros(6)
        self._target = self._q.copy()
        self._qd_max = np.array(UR10.qd_max)
        self._t = 0.0
        self.steps = 0

    @property
    def time(self) -> float:
        return self._t

    def set_joint_targets(self, q, qd_max=None) -> None:
        self._target = np.array(q, dtype=float)
        if qd_max is not None:
            self._qd_max = np.array(qd_max, dtype=float)

    def reset_joints(self, q) -> None:
        self._q = np.array(q, dtype=float)
        self._target = self._q.copy()
        self._qd[:] = 0

    def joint_positions(self):
        return tuple(float(x) for x in self._q)

    def joint_velocities(self):
        return tuple(float(x) for x in self._qd)

    def step(self, duration: float) -> None:
        n = max(1, int(round(duration / self.time_step)))
        for _ in range(n):
            dq = np.clip(self._target - self._q, -self._qd_max * self.time_step, self._qd_max * self.time_step)
            self._q = self._q + dq
            self._qd = dq / self.time_step
            self._t += self.time_step
        self.steps += n


def pybullet_arm(q0: Sequence[float] = UR10_HOME):
    """twin.sim.arm.Ur10Arm at q0 (skips the test while the module is not in the tree)."""
    arm_sim = pytest.importorskip("twin.sim.arm", reason="twin.sim.arm.Ur10Arm not in the tree yet")
    return arm_sim.Ur10Arm.standalone(q0=tuple(q0))


# ---- an emulator in a child process (ur_rtde's pybind11 calls hold the GIL while they block: an emulator in
# ---- the test's own process would starve; so ur_rtde tests talk to a child) ----------------------------------
import json
import subprocess
import sys
import threading
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


class ChildEmulator:
    """`python tests/rtde_fixtures.py --child ...` driven over its stdin/stdout (one JSON line per command)."""

    def __init__(self, arm: str = "kinematic", controller_version: str = "5.11", frequency: float | None = None,
                 host: str | None = None, timeout: float = 30.0):
        self.host = host or loopback_host()
        cmd = [sys.executable, str(Path(__file__).resolve()), "--child", "--arm", arm, "--host", self.host,
               "--controller-version", controller_version]
        if frequency is not None:
            cmd += ["--frequency", str(frequency)]
        env = dict(os.environ, PYTHONPATH=str(REPO))
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, env=env, cwd=str(REPO))
        self._lock = threading.Lock()
        self.stderr_lines: list[str] = []
        threading.Thread(target=self._drain_stderr, daemon=True).start()
        ready = self._readline(timeout)
        if not ready or not ready.startswith("READY"):
            self.close()
            raise RuntimeError(f"child emulator did not start: {ready!r}; stderr: {''.join(self.stderr_lines)[-2000:]}")
        info = json.loads(ready[len("READY"):])
        if info.get("skip"):
            self.close()
            pytest.skip(info["skip"])
        self.info = info

    def _drain_stderr(self):
        for line in self.proc.stderr:
            self.stderr_lines.append(line)

    def _readline(self, timeout: float) -> str:
        out: list[str] = []
        t = threading.Thread(target=lambda: out.append(self.proc.stdout.readline()), daemon=True)
        t.start()
        t.join(timeout)
        return out[0].strip() if out else ""

    def call(self, command: str, timeout: float = 10.0) -> dict:
        with self._lock:
            self.proc.stdin.write(command + "\n")
            self.proc.stdin.flush()
            line = self._readline(timeout)
        if not line:
            raise RuntimeError(f"child emulator: no answer to {command!r}; stderr: {''.join(self.stderr_lines)[-2000:]}")
        return json.loads(line)

    def kill(self) -> None:
        """SIGKILL: the OS closes every socket (what a crashed controller looks like)."""
        self.proc.kill()
        self.proc.wait(5)

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write("quit\n")
                self.proc.stdin.flush()
                self.proc.wait(5)
            except (OSError, subprocess.TimeoutExpired, ValueError):
                self.proc.kill()
                self.proc.wait(5)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _child_main(argv) -> int:
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("--child", action="store_true")
    ap.add_argument("--arm", choices=("kinematic", "pybullet"), default="kinematic")
    ap.add_argument("--host", required=True)
    ap.add_argument("--controller-version", default="5.11")
    ap.add_argument("--frequency", type=float, default=None)
    a = ap.parse_args(argv)
    sys.path.insert(0, str(REPO))
    import logging

    logging.basicConfig(level=getattr(logging, os.environ.get('RTDE_EMU_LOG', 'INFO')), stream=sys.stderr, format="%(name)s %(levelname)s %(message)s")
    from bridge.rtde.emulator import UrEmulator

    if a.arm == "pybullet":
        try:
            from twin.sim.arm import Ur10Arm
        except ImportError as exc:
            print("READY " + json.dumps({"skip": f"twin.sim.arm.Ur10Arm not available: {exc}"}), flush=True)
            return 0
        arm = Ur10Arm.standalone(q0=UR10_HOME)
    else:
        arm = KinematicArm()
    emu = UrEmulator(arm, host=a.host, frequency=a.frequency, controller_version=a.controller_version)
    print("READY " + json.dumps({"host": a.host, "ports": emu.ports, "frequency": emu.frequency,
                                 "arm": type(arm).__name__}), flush=True)

    def state():
        with emu._lock:
            return {"actual_q": list(emu.actual_q), "target_q": [float(x) for x in emu.motion.q],
                    "time": arm.time, "runtime_state": emu.runtime_state, "safety_mode": emu.safety_mode,
                    "robot_mode": emu.robot_mode, "ticks": emu.ticks, "overruns": emu.overruns,
                    "scripts": emu.scripts_received, "mode": emu.motion.mode.value,
                    "protocol": emu.script_protocol.name if emu.script_protocol else None,
                    "sessions": emu.clients, "max_lateness": emu.max_lateness}

    actions = {"protective_stop": emu.inject_protective_stop, "estop": emu.inject_emergency_stop,
               "release_estop": emu.release_emergency_stop, "drop": emu.drop_link, "stall": emu.stall,
               "unstall": emu.unstall}
    try:
        for line in sys.stdin:
            cmd = line.strip()
            if cmd == "quit" or not cmd:
                break
            if cmd in actions:
                actions[cmd]()
            elif cmd != "state":
                print(json.dumps({"error": f"unknown command {cmd}"}), flush=True)
                continue
            print(json.dumps(state()), flush=True)
    finally:
        emu.close()
    return 0


if __name__ == "__main__" and "--child" in sys.argv:
    sys.exit(_child_main(sys.argv[1:]))
