"""The bench, emulated: one simulated world behind both the emulated UR10 and the IMU a live run reads.

`rockwalk emulate-ur --scene` backs the emulator (bridge.rtde.emulator.UrEmulator) with an `EmulatedBench`: the
twin's scene (twin.sim.scene.Scene: the UR10 on its pedestal, the caged object, the calibrated damper), set up as
the dry run sets it up for the same gait (bridge.dry_run: the object at rest with A' at the gait's start point,
rocked to +rock for a hand start and held there by the operator's hand, twin.sim.hand.Hand; at phi = 0 for a
swing-up), and the scene's own simulated BNO055 (twin.sim.imu.SimImu attached with Scene.attach_imu: realistic
by default) streamed in the $RWIMU line protocol (bridge.imu_protocol.format_line) over loopback TCP or a pty, as
the Arduino streams it on the bench. Robot and IMU therefore come from one world: the arm the host servos is the
arm that moves the object whose IMU it reads.

The emulator steps the bench (it is the emulator's SimulatedArm): each controller period the scene steps, the IMU
samples delivered in that period (their t_host fell in it: twin.sim.scene_imu) are formatted and handed to a
writer thread, which writes them to the sink without ever blocking the simulation. A sample leaves at the end of
the period it is due in: up to one period (2 ms at 500 Hz, 8 ms at 125 Hz) after its simulated arrival, on top
of the simulated BNO055's own latency.

The release (hand start). On the bench the person lets go once the arm holds the apex and the controller runs.
Here the hand lets go (a) `release_after` s of simulated time after the host has started servoing the arm and
holds it still (the controller's HOLD phase streams its hold target: that stream is the controller's signal), or
(b) on the dashboard command `emulator release` (with release_after = 0 only (b)), or (c) with `release_at`, at
the first period that starts at simulated time >= release_at -- the dry run's rule (bridge.dry_run.World), which
a lockstep comparison of the two paths uses (bridge.lockstep). More emulator-only dashboard
commands, for rehearsing faults: `emulator protective stop` (the controller protective-stops the arm),
`emulator imu stop` / `emulator imu start` (the IMU link goes silent / comes back). A real controller answers
them "could not understand".

`truth`: with a truth file the bench writes the object's true pose every 10 ms of simulated time (CSV: t, disk
centre x y, phi, theta, psi, apex x y z), which the live run cannot see: it lets a rehearsal be checked against
the world (true displacement, no fall).
"""
from __future__ import annotations

import collections
import dataclasses
import math
import threading
from pathlib import Path

import numpy as np

from bridge.imu_protocol import format_line
from twin.model.gait import GaitConfig
from twin.model.kinematics import euler_from_rotation
from twin.sim.hand import Hand
from twin.sim.imu import SimImu, SimImuConfig
from twin.sim.scene import Scene
from twin.sim.scene_config import SceneConfig
from twin.sim.world import apply_world

RELEASE_SPEED = 0.01  # rad/s: the arm counts as held still below this joint speed (every joint)
TRUTH_EVERY = 0.01  # s of simulated time between truth rows


class ImuLineWriter:
    """Writes $RWIMU lines to a sink (bridge.imu_stream.TcpSink or PtySink) from its own thread, so that the
    simulation never waits for a slow or absent reader. Lines queue (the newest `maxlen` kept) while the sink
    has no client."""

    def __init__(self, sink, maxlen: int = 2000):
        self.sink = sink
        self._q: collections.deque[bytes] = collections.deque(maxlen=maxlen)
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self.written = 0
        self.unsent = 0
        sink.on_start()
        self._thread = threading.Thread(target=self._run, name="imu-line-writer", daemon=True)
        self._thread.start()

    def put(self, line: bytes) -> None:
        with self._cond:
            self._q.append(line)
            self._cond.notify()

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._cond:
                if not self._q:
                    self._cond.wait(0.02)
                lines = list(self._q)
                self._q.clear()
            if not lines:
                try:
                    self.sink.wait(0.0)  # accept a client / notice one that hung up
                except OSError:
                    pass
                continue
            for line in lines:
                try:
                    ok = self.sink.write_line(line)
                except OSError:
                    ok = False
                if ok:
                    self.written += 1
                else:
                    self.unsent += 1

    def close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify()
        self._thread.join(timeout=2.0)
        self.sink.close()


class EmulatedBench:
    """The twin as the bench (see the module docstring); a twin.robot.interfaces.SimulatedArm for UrEmulator.

    `sink`: where the IMU lines go (None: no IMU stream); `hand`: hold the object at the hand-start pose (else it
    rests at phi = 0, caged); `start_xy`: A' at the start (default: bridge.dry_run.default_start(gait), as the
    dry run and `rockwalk run`); `truth`: a CSV file for the object's true pose."""

    def __init__(self, gait: GaitConfig, *, scene_config: SceneConfig | None = None, start_xy=None, hand: bool = True,
                 sink=None, imu_config: SimImuConfig | None = None, seed: int = 0, release_after: float = 1.0,
                 truth: str | Path | None = None, gui: bool = False, apex_height: float | None = None,
                 world=None, release_at: float | None = None):
        from bridge.dry_run import default_start

        if not (isinstance(release_after, (int, float)) and math.isfinite(release_after) and release_after >= 0):
            raise ValueError(f"release_after must be >= 0 s, got {release_after!r}")
        cfg = dataclasses.replace(scene_config or SceneConfig(), ab=gait.ab, gui=gui)
        # a world file (twin.sim.world): the bench's object and IMU differ from the twin the host models
        cfg, world_imu = apply_world(world, cfg, dataclasses.replace(imu_config or SimImuConfig(), seed=seed))
        self.world = world
        self.gait = gait
        self.hee = gait.hee if apex_height is None else float(apex_height)
        if not 0.0 < self.hee < gait.ab:
            raise ValueError(f"the apex height must be in (0, AB = {gait.ab:g}) m, got {self.hee:g}")
        self.start_xy = tuple(float(v) for v in start_xy) if start_xy is not None else default_start(gait)
        self.release_after = float(release_after)
        if release_at is not None and not (isinstance(release_at, (int, float)) and math.isfinite(release_at)):
            raise ValueError(f"release_at must be a finite time in s, got {release_at!r}")
        self.release_at = None if release_at is None else float(release_at)
        self.scene = scene = Scene(cfg)
        self.writer: ImuLineWriter | None = None
        self._truth_fh = None
        try:
            self.phi0 = gait.rock if hand else 0.0
            apex0 = np.array([self.start_xy[0], self.start_xy[1], self.hee + scene.rim_floor_offset])
            scene.reset_rest(apex0, self.phi0, gait.heading)
            self.hand = Hand(scene) if hand else None
            if self.hand is not None:
                self.hand.hold()
            self.imu_config = world_imu
            self.imu = scene.attach_imu(SimImu(self.imu_config)) if sink is not None else None
            if truth is not None:
                self._truth_fh = open(truth, "w")
                self._truth_fh.write("t,centre_x,centre_y,phi,theta,psi,apex_x,apex_y,apex_z\n")
            self.writer = ImuLineWriter(sink) if sink is not None else None
        except BaseException:
            self.close()
            raise
        self.sink = sink
        self._arm = scene.arm
        self.time_step = self._arm.time_step
        self.emulator = None
        self.phi = scene.euler()[2]
        self.imu_on = True
        self.imu_bad = 0  # samples the protocol cannot represent (beyond the BNO055's ranges)
        self._held_for = 0.0
        self._release_requested = False
        self.released_at: float | None = None
        self._next_truth = 0.0
        self._lock = threading.Lock()
        self._truth_rows: collections.OrderedDict | None = None  # record_truth(): time -> Scene.truth()

    # ---- wiring ------------------------------------------------------------------------------------------
    def attach(self, emulator) -> None:
        """Register the emulator-only dashboard commands and watch its servo stream (the release signal)."""
        self.emulator = emulator
        emulator.add_dashboard_command("emulator release", self._cmd_release)
        emulator.add_dashboard_command("emulator protective stop", self._cmd_protective_stop)
        emulator.add_dashboard_command("emulator imu stop", lambda: self._cmd_imu(False))
        emulator.add_dashboard_command("emulator imu start", lambda: self._cmd_imu(True))

    def _cmd_release(self) -> str:
        if self.hand is None or not self.hand.holding:
            return "emulator: nothing to release (the object is not held)"
        self._release_requested = True
        return "emulator: releasing the object"

    def _cmd_protective_stop(self) -> str:
        self.emulator.inject_protective_stop()
        return "emulator: protective stop"

    def _cmd_imu(self, on: bool) -> str:
        self.imu_on = on
        return f"emulator: IMU stream {'on' if on else 'off'}"

    @property
    def description(self) -> str:
        c = self.scene.config
        what = (f"held by the hand at phi = {math.degrees(self.phi0):.1f} deg" if self.hand is not None
                else "at rest (phi = 0)")
        return (f"twin scene: arm + object ({c.preset}, AB {c.ab} m, {c.holder}) {what}, A' at "
                f"({self.start_xy[0]:.3f}, {self.start_xy[1]:.3f}) m, apex {self.hee} m high"
                f"{', GUI' if c.gui else ''}"
                f"{'; world: ' + (self.world.name or 'differs from the twin') if self.world is not None and not self.world.is_twin else ''}")

    def record_truth(self, keep: int = 256) -> None:
        """From now on keep the scene's truth (Scene.truth()) at the end of each period, the last `keep` periods,
        for `truth_at`: a lockstep run's log reads the truth of the period a row belongs to, while the emulator
        may already be computing the next one."""
        self._truth_rows = collections.OrderedDict()
        self._truth_keep = int(keep)
        self._truth_rows[self.time] = self.scene.truth()

    def truth_at(self, t: float) -> dict:
        """The truth recorded at the end of the period that ended at simulated time t (a package's timestamp)."""
        if self._truth_rows is None:
            raise ValueError("truth_at: call record_truth() first")
        with self._lock:
            try:
                return dict(self._truth_rows[t])
            except KeyError:
                raise ValueError(f"truth_at: no period ended at t = {t!r} s among the last {self._truth_keep}") from None

    # ---- SimulatedArm --------------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self._arm.time

    def set_joint_targets(self, q, qd_max=None) -> None:
        self._arm.set_joint_targets(q, qd_max)

    def reset_joints(self, q) -> None:
        self._arm.reset_joints(q)

    def joint_positions(self):
        return self._arm.joint_positions()

    def joint_velocities(self):
        return self._arm.joint_velocities()

    def step(self, duration: float) -> None:
        self._world(duration)
        self._arm.step(duration)
        scene = self.scene
        if self.imu is not None:
            for s in self.imu.samples():
                if not self.imu_on:
                    continue
                try:
                    line = format_line(s)
                except ValueError:
                    self.imu_bad += 1
                    continue
                self.writer.put(line)
        t = scene.time
        if self._truth_fh is not None and t >= self._next_truth - 1e-9:
            self._next_truth = t + TRUTH_EVERY
            pos, rot = scene.body_pose()
            psi, theta, phi = euler_from_rotation(rot)
            apex = pos + rot @ scene.kin.apex_body
            self._truth_fh.write(f"{t:.4f},{pos[0]:.6f},{pos[1]:.6f},{phi:.6f},{theta:.6f},{psi:.6f},"
                                 f"{apex[0]:.6f},{apex[1]:.6f},{apex[2] - scene.rim_floor_offset:.6f}\n")
        self.phi = scene.euler()[2]
        if self._truth_rows is not None:
            row = scene.truth()
            with self._lock:
                self._truth_rows[self.time] = row
                while len(self._truth_rows) > self._truth_keep:
                    self._truth_rows.popitem(last=False)

    def _world(self, duration: float) -> None:
        """The hand: let go when asked, or once the host has held the arm still under servo for release_after."""
        hand = self.hand
        if hand is None or not hand.holding:
            return
        if self._release_requested:
            self._release()
            return
        if self.release_at is not None:
            if self.scene.time >= self.release_at:
                self._release()
            return
        if self.release_after <= 0 or self.emulator is None:
            return
        from bridge.rtde.motion import MotionMode

        still = max(abs(v) for v in self._arm.joint_velocities()) < RELEASE_SPEED
        if self.emulator.motion.mode is MotionMode.SERVOJ and still:
            self._held_for += duration
            if self._held_for >= self.release_after - 1e-9:
                self._release()
        else:
            self._held_for = 0.0

    def _release(self) -> None:
        self.hand.release()
        self.released_at = self.scene.time
        self._release_requested = False
        if self.emulator is not None:
            self.emulator.log.info("emulator: the hand released the object at t = %.3f s", self.released_at)

    # ---- life ----------------------------------------------------------------------------------------------
    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None
        if self._truth_fh is not None:
            self._truth_fh.close()
            self._truth_fh = None
        self.scene.close()


def truth_walk(truth_csv: str | Path, result, link_timing) -> dict:
    """What the emulator's world did during a live run (its --truth file): the disk centre's displacement from the
    release to the last step zero -- the dry run's definition (twin.runs.summary) -- with the controller's host
    times (`result`: twin.control ControllerResult) mapped onto the emulator's clock through the RTDE packages'
    timestamps (`link_timing`: bridge.rtde.backend.LinkTiming); the duration and speed on the emulator's clock;
    the largest |phi| over the file and over the walk. Angles in degrees (figures for a report)."""
    d = np.genfromtxt(truth_csv, delimiter=",", names=True)
    out = {"phi_max_deg": float(np.degrees(np.max(np.abs(d["phi"])))), "seconds": float(d["t"][-1] - d["t"][0]),
           "displacement_m": 0.0, "duration_s": 0.0, "speed_cm_s": 0.0, "phi_max_walk_deg": math.nan}
    if result.t_release is None or not result.step_zero_times:
        return out
    t0, t1 = (float(v) for v in link_timing.to_controller([result.t_release, result.step_zero_times[-1]]))
    i0, i1 = int(np.argmin(np.abs(d["t"] - t0))), int(np.argmin(np.abs(d["t"] - t1)))
    disp = float(math.hypot(d["centre_x"][i1] - d["centre_x"][i0], d["centre_y"][i1] - d["centre_y"][i0]))
    walk = (d["t"] >= t0) & (d["t"] <= t1)
    out.update(displacement_m=disp, duration_s=t1 - t0, speed_cm_s=100 * disp / (t1 - t0) if t1 > t0 else 0.0,
               direction=math.atan2(d["centre_y"][i1] - d["centre_y"][i0], d["centre_x"][i1] - d["centre_x"][i0]),
               phi_max_walk_deg=float(np.degrees(np.max(np.abs(d["phi"][walk])))) if walk.any() else math.nan)
    return out


class EmulatorProcess:
    """`rockwalk emulate-ur --scene ...` as its own process, as an operator starts it in a first terminal (the
    rehearsal's tests and benchmarks/bench_live.py): started with a ready file, its ports and IMU URL read from
    it. `flags` are the command's (e.g. "--hand", "--imu-tcp", "0", "--rate", "125", "--steps", "4"). The process
    runs in the same Python as this one (`sys.executable`), on the repository on sys.path's `repo`."""

    def __init__(self, host: str, *flags: str, repo: str | Path | None = None, timeout: float = 60.0,
                 workdir: str | Path | None = None):
        import os
        import subprocess
        import sys
        import tempfile
        import time

        self.host = host
        repo = Path(repo) if repo is not None else Path(__file__).resolve().parents[1]
        self._tmp = tempfile.TemporaryDirectory(prefix="emulate-ur-") if workdir is None else None
        wd = Path(workdir) if workdir is not None else Path(self._tmp.name)
        self.ready_file = wd / "ready.json"
        self.log_path = wd / "emulator.log"
        self._log = open(self.log_path, "w")
        cmd = [sys.executable, "-m", "scripts.rockwalk", "emulate-ur", "--scene", "--host", host,
               "--ready-file", str(self.ready_file), "--status-every", "0", *flags]
        env = dict(os.environ, PYTHONPATH=str(repo) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        self.proc = subprocess.Popen(cmd, cwd=str(repo), env=env, stdout=self._log, stderr=subprocess.STDOUT,
                                     text=True)
        deadline = time.monotonic() + timeout
        self.info = None
        while time.monotonic() < deadline:
            if self.ready_file.exists():
                import json

                try:
                    self.info = json.loads(self.ready_file.read_text())
                    break
                except ValueError:
                    pass
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        if self.info is None:
            self.close()
            raise RuntimeError(f"emulate-ur did not become ready: {self.log()}")
        self.ports = self.info["ports"]
        self.imu_url = self.info.get("imu_url")

    @property
    def pid(self) -> int:
        return self.proc.pid

    def log(self) -> str:
        self._log.flush()
        return self.log_path.read_text()

    def dashboard(self, line: str, timeout: float = 5.0) -> str:
        """Send one dashboard command, return the reply line (after the welcome banner)."""
        import socket

        with socket.create_connection((self.host, self.ports["dashboard"]), timeout=timeout) as s:
            f = s.makefile("rw", encoding="utf-8", newline="\n")
            f.readline()  # the banner
            f.write(line + "\n")
            f.flush()
            return f.readline().strip()

    def kill(self) -> None:
        """SIGKILL: the controller vanishes (a power cut, a crashed controller)."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)

    def close(self) -> int:
        import signal
        import subprocess

        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._log.close()
        if self._tmp is not None:
            self._tmp.cleanup()
        return self.proc.returncode

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


__all__ = ["EmulatedBench", "EmulatorProcess", "ImuLineWriter", "truth_walk"]
