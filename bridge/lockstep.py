"""The live path in lockstep: the rock-and-walk controller over RTDE and the emulated bench, with the emulator
ticked one period per command, so that it can be compared decision for decision with the dry run.

    res = run_lockstep(LockstepConfig(gait=load_gait("default").with_(steps=4)), "runs/lockstep")
    dry = run_dry(res.dry_run_config(), "runs/dry")   # the same world, the same start: the same decisions

What runs (one process, real sockets on a loopback address):

    controller  twin.control.controller.RockWalkController, as in bridge.dry_run and bridge.live_run
    robot       bridge.rtde.backend.RtdeRobot(lockstep=True): the safety filter, the project's servo program
                (rendered, uploaded to the script port, run by the emulator as bridge.rtde.script's logic), the
                RTDE wire both ways; its clock is the packages' timestamps
    emulator    bridge.rtde.emulator.UrEmulator(lockstep=True) on bridge.emulated_bench.EmulatedBench: the twin's
                scene (arm, object, hand, damper) as the dry run builds it, advanced one controller period per
                command; the hand lets go at `release_at` s of simulated time (the dry run's rule)
    IMU         the bench scene's own simulated BNO055 (twin.sim.scene_imu.SceneImu, the dry run's seed), read in
                this process -- the samples and their arrival times are those of the dry run. The serial link's
                own timing (arrival on the wall clock) is not part of a lockstep run; its encoding rounds the gyro
                to 1e-3 rad/s (bridge.imu_protocol), which is why the IMU does not go through it here
    log         the run folder (twin.runs.folder) with the truth columns of the bench's scene, as a dry run's (the
                truth of the period a row belongs to: EmulatedBench.record_truth)

The set-up (connecting, uploading and starting the servo program) takes a few periods of simulated time, in
which the arm holds still; `LockstepResult.t_start` is the simulated time the controller starts at, and
`dry_run_config()` gives the dry run that holds as long first (DryRunConfig.hold_before) and releases the object
at the same time. Both then run the same physics on the same commands, so the controller's decisions -- the
zero-velocity events, the relocations and their targets, the phase changes -- are the same
(tests/bridge/test_lockstep.py compares the two events.jsonl).
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from twin.model.gait import GaitConfig

RATES = {125: "3.15", 500: "5.11"}  # controller version for each rate (CB3, e-Series)


@dataclass(frozen=True)
class LockstepConfig:
    gait: GaitConfig = field(default_factory=GaitConfig)
    rate: int = 125  # Hz: 125 (CB3) or 500 (e-Series)
    seed: int = 0  # the simulated IMU's
    release_at: float = 1.0  # s of simulated time at which the hand lets go (the dry run's release_after)
    host: str = "127.0.0.1"
    stall_timeout: float = 10.0  # s of wall clock without a package before the link counts as lost (a loaded
    # machine may take long over a period; the simulation's time does not depend on it)
    max_time: float | None = None  # s of simulated time; default as the dry run's

    def __post_init__(self):
        if self.rate not in RATES:
            raise ValueError(f"rate must be 125 or 500 Hz, got {self.rate!r}")


@dataclass
class LockstepResult:
    out: Path
    controller: Any  # twin.control.controller.ControllerResult
    summary: dict
    t_start: float  # simulated time at which the controller started (after the set-up)
    config: LockstepConfig
    emulator_ticks: int
    wall_s: float

    def dry_run_config(self, **changes):
        """The dry run of the same settings, aligned: it holds the arm until t_start, releases at release_at."""
        from bridge.dry_run import DryRunConfig

        c = self.config
        return DryRunConfig(gait=c.gait, rate=c.rate, seed=c.seed, release_after=c.release_at,
                            hold_before=self.t_start, max_time=c.max_time, **changes)


class _PeriodTruthLog:
    """The controller's RunLog with the truth columns of the period each row belongs to (its t: the package's
    timestamp), as bridge.dry_run.TruthLog adds them -- read from the bench's record, not from the scene now,
    which the emulator may already have advanced by the period the row's command asked for."""

    def __init__(self, writer, bench):
        self.writer, self.bench = writer, bench

    def signal(self, row: dict) -> None:
        row.update(self.bench.truth_at(row["t"]))
        self.writer.signal(row)

    def event(self, kind: str, t: float, **data) -> None:
        self.writer.event(kind, t, **data)


def run_lockstep(cfg: LockstepConfig, out: str | Path) -> LockstepResult:
    """Run the controller over RTDE + the lockstep emulator (see the module docstring) into the run folder `out`."""
    from bridge.dry_run import default_start, twin_controller_config, twin_safety
    from bridge.emulated_bench import EmulatedBench
    from bridge.rtde.backend import RtdeRobot
    from bridge.rtde.emulator import UrEmulator
    from bridge.rtde.script import RockwalkScriptProtocol
    from twin.control.controller import RockWalkController
    from twin.runs.folder import RunWriter
    from twin.runs.summary import summarize
    from twin.sim.imu import SimImu
    from twin.sim.scene_config import SceneConfig

    gait = cfg.gait
    if gait.start != "hand" or gait.kind == "paper":
        raise ValueError("run_lockstep: a regulated gait with a hand start (the emulated bench's)")
    scene_cfg = dataclasses.replace(SceneConfig(), ab=gait.ab)
    ccfg = twin_controller_config(gait, scene_cfg)
    safety = twin_safety(ccfg, scene_cfg)
    start_xy = default_start(gait)
    period = 1.0 / cfg.rate
    wall0 = time.perf_counter()
    bench = EmulatedBench(gait, scene_config=scene_cfg, start_xy=start_xy, hand=True, sink=None, seed=cfg.seed,
                          release_after=0.0, release_at=cfg.release_at)
    emu = robot = writer = None
    try:
        imu = bench.scene.attach_imu(SimImu(bench.imu_config))
        emu = UrEmulator(bench, host=cfg.host, rtde_port=0, dashboard_port=0, script_port=0,
                         controller_version=RATES[cfg.rate], protocols=[RockwalkScriptProtocol], lockstep=True)
        bench.attach(emu)
        robot = RtdeRobot(cfg.host, safety=safety, rtde_port=emu.ports["rtde"], script_port=emu.ports["script"],
                          stall_timeout=cfg.stall_timeout, lookahead_time=gait.lookahead_time, gain=gait.servo_gain,
                          lockstep=True)
        if abs(robot.period - period) > 1e-12:
            raise RuntimeError(f"the emulator runs at {1 / robot.period:g} Hz, not {cfg.rate} Hz")
        t_start = robot.clock.now()
        for _ in imu.samples():  # what came during the set-up (bridge.live_run drains it too)
            pass
        config_dict = {"kind": "lockstep", "rate_hz": cfg.rate, "seed": cfg.seed, "start_xy": list(start_xy),
                       "release_after_s": cfg.release_at, "t_start_s": t_start, "gait": dataclasses.asdict(gait),
                       "scene": dataclasses.asdict(scene_cfg), "imu": dataclasses.asdict(bench.imu_config),
                       "safety": dataclasses.asdict(safety)}
        writer = RunWriter(out, config_dict)
        bench.record_truth()
        ctl = RockWalkController(robot, imu, robot.clock, ccfg, log=_PeriodTruthLog(writer, bench))
        max_time = cfg.max_time if cfg.max_time is not None else cfg.release_at + 2.2 * gait.steps * 1.6 + 10
        try:
            ctl.run(max_time=max_time)
        finally:
            result = ctl.result
            writer.flush()
            sim_s = bench.scene.time
            summary = summarize(writer.path, result, gait, prediction=None, wall_s=time.perf_counter() - wall0,
                                sim_s=sim_s, start_xy=start_xy, preset=scene_cfg.preset)
            writer.close(summary)
            writer = None
    finally:
        if robot is not None:
            robot.close()
        if emu is not None:
            emu.close()
        bench.close()
    return LockstepResult(out=Path(out), controller=result, summary=summary, t_start=t_start, config=cfg,
                          emulator_ticks=emu.ticks, wall_s=time.perf_counter() - wall0)


__all__ = ["LockstepConfig", "LockstepResult", "run_lockstep"]
