"""The live run rehearsed on one machine (issue 10): `rockwalk emulate-ur --scene --hand` in its own process (the
twin as the bench: a UR10 over RTDE on 127.0.x.y, the scene's simulated BNO055 as $RWIMU over TCP or a pty) and
bridge.live_run.run_live / `rockwalk run` as the client, over real sockets, in real time. A short walk end to end,
and the safety paths: a dropped RTDE link, the IMU link lost, a protective stop, Ctrl-C, a host frozen (1 s with the
relaxed watchdogs, 200 ms with the real ones); refusals before any motion (no arming flag for a non-loopback robot, a robot that refuses, an IMU URL that does not open).

Lean: 125 Hz (a CB3 controller), 4 steps. The walk itself (within 10 % of the dry run over 20 steps, 125 and 500
Hz, loop timing) is measured by benchmarks/bench_live.py, not here."""
from __future__ import annotations

import dataclasses
import json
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

from bridge.emulated_bench import EmulatorProcess, truth_walk
from bridge.live_run import LiveRunConfig, LiveRunRefused, run_live
from rtde_fixtures import loopback_host
from scripts import rockwalk
from twin.model.gait import load_gait
from twin.robot.interfaces import ImuError
from twin.runs.folder import RunFolder

REPO = Path(__file__).resolve().parents[2]
STEPS = 4  # even: the release and the last step zero are turning points on the same side (no zigzag)
CB3 = ("--controller-version", "3.15")  # 125 Hz
# A shared, loaded 2-core test machine (load averages of 10+ seen) deschedules the client and the emulator for
# tens of ms: the servo program's stale fault (40 ms) and the host watchdog (50 ms) then stop the arm -- correctly,
# and tested in tests/bridge/rtde/ --, and the emulator's 100 Hz IMU stream arrives in bursts. The walks below are
# about the live path and its faults, so they run with LiveRunConfig.relaxed_watchdogs (recorded in config.toml)
# and an IMU silence limit of 0.15 s, except the IMU-loss test, which keeps the real bench's 0.03 s.
RELAXED_IMU = 0.15
RUN_FILES = ("config.toml", "signals.csv", "events.jsonl", "summary.json")


def _gait(steps: int = STEPS):
    return load_gait("default").with_(steps=steps)


def _cfg(emu, steps: int = STEPS, imu_timeout: float | None = RELAXED_IMU) -> LiveRunConfig:
    return LiveRunConfig(gait=_gait(steps), robot=emu.host, imu=emu.imu_url, imu_timeout=imu_timeout,
                         relaxed_watchdogs=True)


def _emulator(tmp_path, *flags, steps: int = STEPS, truth: bool = False) -> EmulatorProcess:
    extra = ["--truth", str(tmp_path / "truth.csv")] if truth else []
    return EmulatorProcess(loopback_host(), "--hand", "--imu-tcp", "0", *CB3, "--steps", str(steps), *extra, *flags,
                           workdir=tmp_path)


def _complete(out: Path) -> RunFolder:
    for name in RUN_FILES:
        assert (out / name).exists(), f"{name} missing from the run folder"
    run = RunFolder(out)
    assert run.summary is not None
    return run


def _when_event(out: Path, kind: str, action, timeout: float = 60.0) -> threading.Thread:
    """Call action() (in a thread) once the run folder's events.jsonl holds an event of `kind`."""

    def watch():
        deadline = time.monotonic() + timeout
        f = out / "events.jsonl"
        while time.monotonic() < deadline:
            if f.exists() and f'"event": "{kind}"' in f.read_text():
                action()
                return
            time.sleep(0.01)

    th = threading.Thread(target=watch, daemon=True)
    th.start()
    return th


def _joint_speed(run: RunFolder) -> tuple[np.ndarray, np.ndarray]:
    sig = run.signals
    t = np.asarray(sig["t"], dtype=float)
    q = np.column_stack([np.asarray(sig[f"q{i}"], dtype=float) for i in range(6)])
    qd = np.max(np.abs(np.diff(q, axis=0)), axis=1) / np.maximum(np.diff(t), 1e-6)
    return t[1:], qd


def _fault(run: RunFolder) -> dict:
    faults = run.events_of("fault")
    assert faults, f"no fault event: {[e['event'] for e in run.events]}"
    return faults[0]


# ---- the walk ------------------------------------------------------------------------------------------------
def test_short_emulated_live_run_walks_and_writes_the_run_folder(tmp_path):
    """4 steps, hand start, 125 Hz over TCP: the controller walks the emulator's object forward and the run folder
    is the dry run's; the emulator's own world (its truth file) shows the object walked and did not fall."""
    out = tmp_path / "run"
    with _emulator(tmp_path, truth=True) as emu:
        res = run_live(_cfg(emu), out, report=lambda line: None, confirm=None, plots=False)
    s = res.summary
    assert s["stopped_because"] == "steps", s.get("message")
    assert s["steps"] == STEPS
    run = _complete(out)
    assert run.config["kind"] == "live-run" and run.config["rate_hz"] == 125.0
    kinds = [e["event"] for e in run.events]
    for k in ("checks", "start", "release", "zero_velocity", "relocation"):
        assert k in kinds
    assert len(run.events_of("relocation")) == STEPS - 1  # the last step ends the walk (as in the dry run)
    assert res.checks["controller_version"].startswith("3.15") and res.checks["rate_hz"] == 125.0
    assert 90.0 <= res.checks["imu"]["rate_hz"] <= 110.0
    # the emulator's world: the disk centre walked forward (release to the last step zero, the dry run's
    # definition), at least a quarter of what the 3D model predicts for these 4 steps (0.127 m; the dry run: 0.105
    # m) and not much more, forward (+x, heading 0), never near a fall. How close the walk comes to the dry run's
    # on a loaded machine is measured over 20 steps by benchmarks/bench_live.py, not asserted here: 4 steps from
    # a hand start vary with the host's scheduling (a relocation started late is a shorter step)
    truth = truth_walk(tmp_path / "truth.csv", res.controller, res.link_timing)
    pred = s["predicted_displacement_m"]
    assert 0.25 * pred < truth["displacement_m"] < 1.2 * pred, (truth["displacement_m"], pred)
    assert math.cos(truth["direction"]) > 0.0  # forward (+x); over 4 steps from a hand start the dry run's own
    # direction is -57 deg off the heading (the first steps' transient), so no tighter bound here
    assert truth["phi_max_walk_deg"] < 30.0
    # the controller's own figure (A' from the arm's hole, zigzag-free: the apex held at step zeros 1 and 3) is the
    # world's apex foot at those zeros within the cage's play: the ring holds the rod anywhere within its
    # clearance (25.5 mm in the twin) and the controller places the apex in it from the statics
    r = res.controller
    d = np.genfromtxt(tmp_path / "truth.csv", delimiter=",", names=True)
    ta, tb = res.link_timing.to_controller([r.step_zero_times[0], r.step_zero_times[2]])
    ia, ib = int(np.argmin(np.abs(d["t"] - ta))), int(np.argmin(np.abs(d["t"] - tb)))
    true_step = np.array([d["apex_x"][ib] - d["apex_x"][ia], d["apex_y"][ib] - d["apex_y"][ia]])
    ctl_step = np.subtract(r.apex_waypoints[2][:2], r.apex_waypoints[0][:2])
    assert s["displacement_m"] == pytest.approx(float(np.hypot(*ctl_step)))
    clearance = run.config["workcell"]["cage_clearance"]
    assert np.linalg.norm(ctl_step - true_step) < clearance, (ctl_step, true_step, clearance)
    timing = s["robot_link"]["timing"]
    assert timing["packages"] > 100 and timing["arrival_ms"]["p50"] == pytest.approx(8.0, abs=1.0)


# ---- refusals before any motion ---------------------------------------------------------------------------------
def test_non_loopback_robot_without_arm_is_refused_before_connecting(capsys):
    rc = rockwalk.main(["run", "--robot", "192.0.2.10", "--imu", "socket://127.0.0.1:9", "--steps", "3"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert "--arm" in err[0] and "192.0.2.10" in err[0] and "Traceback" not in err[0]
    rc = rockwalk.main(["run", "--robot", "192.0.2.10", "--arm", "--relaxed-watchdogs", "--imu", "socket://127.0.0.1:9"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--relaxed-watchdogs" in err[0] and "loopback" in err[0]


def test_robot_that_refuses_the_connection_is_one_line(capsys):
    host = loopback_host()  # nothing listens there
    rc = rockwalk.main(["run", "--robot", host, "--imu", "socket://127.0.0.1:9", "--steps", "3"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("rockwalk run: error: --robot")
    assert host in err[0]


def test_imu_url_that_does_not_open_is_refused_and_nothing_moves(tmp_path, capsys):
    with _emulator(tmp_path) as emu:
        dead = f"socket://{emu.host}:9"  # closed port on the emulator's address
        with pytest.raises(ImuError):
            run_live(LiveRunConfig(gait=_gait(), robot=emu.host, imu=dead), tmp_path / "a", report=lambda line: None)
        rc = rockwalk.main(["run", "--robot", emu.host, "--imu", dead, "--steps", "3", "--out", str(tmp_path / "b")])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1 and err[0].startswith("rockwalk run: error: --imu"), err
        # a gait that declares more speed than the safety filter allows is refused after the checks, before motion
        with pytest.raises(LiveRunRefused, match="--speed-fraction"):
            run_live(LiveRunConfig(gait=load_gait("brisk").with_(steps=3), robot=emu.host, imu=emu.imu_url),
                     tmp_path / "c", report=lambda line: None)
        assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
        assert "the hand released" not in emu.log()


# ---- faults over the wire ------------------------------------------------------------------------------------
def test_emulator_killed_mid_gait_stops_the_run_with_its_folder_complete(tmp_path):
    out = tmp_path / "run"
    killed = {}
    with _emulator(tmp_path, steps=20) as emu:
        def kill():
            emu.kill()  # SIGKILL, then waits for the process to be gone (its sockets closed by the kernel)
            killed["t"] = time.monotonic()

        watcher = _when_event(out, "relocation", kill)
        res = run_live(_cfg(emu, 20), out, report=lambda line: None, plots=False)
        watcher.join(15)
    assert "t" in killed, res.summary.get("message")
    s = res.summary
    assert s["stopped_because"] == "robot_error" and s["fault"], s
    assert "RTDE" in s["message"] or "link" in s["message"].lower()
    assert "recover" in s and "start `rockwalk run` again" in s["recover"]
    run = _complete(out)
    fault = _fault(run)
    # the link's loss is seen at once (the socket closes with the process): within two 8 ms periods of the
    # process being gone (or before: the client may see the reset before this thread sees the process reaped)
    assert fault["t"] - killed["t"] < 2 * 0.008, fault["t"] - killed["t"]


def test_imu_link_lost_stops_the_arm_within_100_ms(tmp_path):
    """The emulator's IMU stream stops mid-gait (dashboard `emulator imu stop`): the controller stops the arm on
    the bench's silence limit (0.03 s), and the arm (as the robot reports it) is at rest within 100 ms of the last
    sample."""
    # the bench must keep real time until the stream is stopped: with the real 0.03 s limit, a gap of its own in
    # the emulator's stream (seen on this 2-core machine about one run in three, 80 ms) stops the walk first --
    # correctly, but then the stop under test never happens. Such a run is repeated (at most three in all)
    for attempt in range(3):
        out = tmp_path / f"run{attempt}"
        sent = {}
        with _emulator(tmp_path, steps=20) as emu:
            def imu_stop(emu=emu, sent=sent):
                sent["t"] = time.monotonic()
                sent["reply"] = emu.dashboard("emulator imu stop")

            watcher = _when_event(out, "relocation", imu_stop)
            res = run_live(_cfg(emu, 20, imu_timeout=None), out, report=lambda line: None, plots=False)
            watcher.join(15)
        s = res.summary
        if not (s["stopped_because"] == "imu_silent" and "reply" not in sent):
            break
    assert sent.get("reply") == "emulator: IMU stream off", s.get("message")
    assert s["stopped_because"] == "imu_silent", s.get("message")
    run = _complete(out)
    fault = _fault(run)
    assert fault["t"] > sent["t"], "the IMU fell silent before the stream was stopped (a loaded machine?)"
    silent = float(fault["message"].split("silent for ")[1].split(" s")[0])
    last_sample = fault["t"] - silent
    t, qd = _joint_speed(run)
    after = (t > fault["t"]) & (qd < 0.01)
    assert after.any()
    t_rest = t[after][0]
    assert t_rest - last_sample < 0.100, (t_rest - last_sample, silent)
    assert np.all(qd[t > t_rest + 0.05] < 0.02)  # and it stays there


def test_protective_stop_mid_gait_is_a_clean_abort_with_recovery_advice(tmp_path):
    out = tmp_path / "run"
    with _emulator(tmp_path, steps=20) as emu:
        _when_event(out, "relocation", lambda: emu.dashboard("emulator protective stop"))
        res = run_live(_cfg(emu, 20), out, report=lambda line: None, plots=False)
    s = res.summary
    assert s["stopped_because"] == "robot_error" and "protective" in s["message"].lower(), s.get("message")
    assert "unlock protective stop" in s["recover"]
    _complete(out)


def test_sigint_stops_the_arm_and_keeps_the_run_folder(tmp_path):
    """`rockwalk run` as a user runs it, Ctrl-C (SIGINT) mid-gait: the arm stopped, exit 1, the run folder
    complete (summary.json says interrupted)."""
    out = tmp_path / "run"
    with _emulator(tmp_path, steps=20) as emu:
        cmd = [sys.executable, "-m", "scripts.rockwalk", "run", "--robot", emu.host, "--imu", emu.imu_url,
               "--steps", "20", "--imu-timeout", str(RELAXED_IMU), "--relaxed-watchdogs", "--out", str(out), "--quiet", "--no-plots"]
        proc = subprocess.Popen(cmd, cwd=str(REPO), env=dict(os.environ, PYTHONPATH=str(REPO)),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        _when_event(out, "relocation", lambda: proc.send_signal(signal.SIGINT), timeout=90)
        try:
            stdout, stderr = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
    # a run that stopped before its first relocation (a loaded machine: IMU silent, stall) is never sent the signal
    assert proc.returncode == 1, (summary.get("stopped_because"), summary.get("message"), stdout, stderr)
    assert "Traceback" not in stderr
    run = _complete(out)
    assert run.summary["stopped_because"] == "interrupted"
    assert "interrupted" in stdout
    t, qd = _joint_speed(run)
    stop = _fault(run)["t"] if run.events_of("fault") else None
    t_stop = stop if stop is not None else next(e["t"] for e in run.events if e["event"] == "phase"
                                                and e.get("phase") in ("finish", "abort"))
    assert np.all(qd[t > t_stop + 0.2] < 0.02)  # the arm at rest after the stop ramp


def test_stalled_host_is_stopped_by_the_controller_side(tmp_path):
    """`rockwalk run` frozen mid-gait (SIGSTOP for 1 s, then SIGCONT): the host sends nothing, so the program on the
    controller stops the arm on its own -- its stale-counter fault (here relaxed to 0.4 s) or its RTDE watchdog
    (2 Hz) ending the program --, and the host, once it runs again, reads that fault, stops, and keeps its run
    folder (exit 1)."""
    out = tmp_path / "run"
    with _emulator(tmp_path, steps=20) as emu:
        cmd = [sys.executable, "-m", "scripts.rockwalk", "run", "--robot", emu.host, "--imu", emu.imu_url,
               "--steps", "20", "--imu-timeout", str(RELAXED_IMU), "--relaxed-watchdogs", "--out", str(out),
               "--quiet", "--no-plots", "--json"]
        proc = subprocess.Popen(cmd, cwd=str(REPO), env=dict(os.environ, PYTHONPATH=str(REPO)),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

        def freeze():
            proc.send_signal(signal.SIGSTOP)
            time.sleep(1.0)
            proc.send_signal(signal.SIGCONT)

        watcher = _when_event(out, "relocation", freeze, timeout=90)
        try:
            stdout, stderr = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
        watcher.join(10)
        time.sleep(0.2)
        emulator_log = emu.log()
    assert proc.returncode == 1, (stdout[-500:], stderr[-2000:])
    s = json.loads(stdout.strip().splitlines()[-1])
    assert s["stopped_because"] == "robot_error", s["message"]
    # the controller's own account: the program stopped the arm while the host was frozen -- its text messages to
    # the host, when the host read them before it gave up the link, and the emulator's log (its RTDE watchdog,
    # which ends the program half a second into the freeze). The host's first words on waking vary: the stale
    # fault read back, the program no longer PLAYING, or its own stall window over the frozen second
    said = " | ".join(s["robot_link"]["controller_messages"])
    assert ("command counter stale, stopped" in said or "RTDE watchdog" in said
            or "RTDE watchdog" in emulator_log), (said, s["message"], emulator_log[-2000:])
    _complete(out)


def test_host_stalled_for_200_ms_is_stopped_by_the_controller_side_with_the_real_watchdogs(tmp_path):
    """`rockwalk run` with the bench's real limits (the servo program's stale-counter fault after 40 ms, its RTDE
    watchdog after 100 ms, the host watchdog 50 ms -- only the IMU silence limit relaxed to 0.15 s) frozen for
    200 ms mid-walk (SIGSTOP, SIGCONT): the host's own watchdog is frozen with it, so the program on the
    controller stops the arm (its stale-counter fault: it says so to the host), and the host, on waking, reads
    the controller's account from the packages waiting in its socket -- not a stall of its own -- and stops
    with its run folder (exit 1).

    Precondition: the walk must reach the freeze without a fault of its own. With the real 40-50 ms limits a
    loaded 2-core machine stops some runs first (correctly: tests/bridge/rtde/ test those trips); such a run is
    repeated, at most three in all, and if none gets there the test is skipped, saying why."""
    for attempt in range(3):
        out = tmp_path / f"run{attempt}"
        frozen = {}
        with _emulator(tmp_path, steps=20) as emu:
            cmd = [sys.executable, "-m", "scripts.rockwalk", "run", "--robot", emu.host, "--imu", emu.imu_url,
                   "--steps", "20", "--imu-timeout", str(RELAXED_IMU), "--out", str(out), "--quiet", "--no-plots",
                   "--json"]
            proc = subprocess.Popen(cmd, cwd=str(REPO), env=dict(os.environ, PYTHONPATH=str(REPO)),
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

            def freeze(proc=proc, frozen=frozen):
                frozen["t0"] = time.monotonic()
                proc.send_signal(signal.SIGSTOP)
                time.sleep(0.2)
                proc.send_signal(signal.SIGCONT)
                frozen["t1"] = time.monotonic()

            watcher = _when_event(out, "release", freeze, timeout=90)
            try:
                stdout, stderr = proc.communicate(timeout=120)
            finally:
                if proc.poll() is None:
                    proc.kill()
            watcher.join(10)
        lines = stdout.strip().splitlines()
        s = json.loads(lines[-1]) if lines else {}
        run = RunFolder(out) if (out / "events.jsonl").exists() else None
        faults = run.events_of("fault") if run is not None else []
        # the freeze came first: it was applied, and no fault was logged before it (the events' t is the host's
        # time.monotonic, the same clock as frozen["t0"])
        if "t0" in frozen and not any(f["t"] < frozen["t0"] for f in faults):
            break
    else:
        pytest.skip(f"three runs stopped before the freeze on this machine (load {os.getloadavg()[0]:.1f}): "
                    f"last {s.get('stopped_because')}: {s.get('message')}")
    assert proc.returncode == 1, (stdout[-500:], stderr[-2000:])
    assert frozen["t1"] - frozen["t0"] >= 0.2
    assert s["stopped_because"] == "robot_error", s["message"]
    said = " | ".join(s["robot_link"]["controller_messages"])
    assert "command counter stale, stopped" in said, (said, s["message"])  # the program stopped the arm
    assert "stalled" not in s["message"], s["message"]  # the host read the controller's account on waking
    assert run.config["relaxed_watchdogs"] is False
    _complete(out)
    print(f"attempt {attempt + 1}: the host said {s['message']!r}; the controller said {said!r}")


def test_dashboard_commands_of_the_emulated_bench(tmp_path):
    with _emulator(tmp_path, "--release-after", "0") as emu:
        assert emu.dashboard("emulator imu stop") == "emulator: IMU stream off"
        assert emu.dashboard("emulator imu start") == "emulator: IMU stream on"
        assert emu.dashboard("emulator release") == "emulator: releasing the object"
        time.sleep(0.3)
        assert emu.dashboard("emulator release").startswith("emulator: nothing to release")
        assert emu.dashboard("robotmode") == "Robotmode: RUNNING"


def test_link_timing_counts_commands_that_missed_their_period():
    """bridge.rtde.backend.LinkTiming on a scripted stream (8 ms periods): the command answering package n is on
    time if package n+1 carries it in LAST_COUNTER; host -> controller times interpolate the packages'."""
    from bridge.rtde.backend import LinkTiming

    lt = LinkTiming()
    counter, t = 0, 100.0
    seen = 0
    # packages 0..5; the answers to packages 2 and 3 come late (after the next period's package was made)
    for n in range(6):
        lt.on_package(t + 0.008 * n, 5.0 + 0.008 * n, seen, servoing=True)
        counter += 1
        lt.on_servo(t + 0.008 * n + 0.001, counter)
        seen = counter if n not in (2, 3) else counter - 1  # what the program will have read by package n+1
    f = lt.figures()
    assert f["packages"] == 6 and lt.late == 2 and lt.on_time == 3 and lt.late_run == 2
    assert f["arrival_ms"]["p50"] == pytest.approx(8.0) and f["response_ms"]["max"] == pytest.approx(1.0)
    assert lt.to_controller([100.004])[0] == pytest.approx(5.004)
    assert lt.to_controller([100.1])[0] == pytest.approx(5.04 + (100.1 - 100.04))  # beyond: the host's pace


# ---- the shadow twin (issue 12: twin.experiments.shadow, on by default) ----------------------------------------
def _shadow_rows(out: Path) -> dict:
    d = np.genfromtxt(out / "shadow.csv", delimiter=",", names=True)
    return {k: np.atleast_1d(d[k]) for k in d.dtype.names}


def test_shadow_twin_follows_the_emulated_object(tmp_path):
    """A live run against the emulator with the shadow on (the default): shadow.csv holds a row for every row of
    signals.csv, and the shadow's object -- driven only by the measured joints, started from the estimated lean,
    released where the estimate says -- rocks as the emulator's world did (its truth file, which neither the
    controller nor the shadow reads): within a small fraction of the rocking itself."""
    from twin.experiments.shadow import FILE_COLUMNS

    out = tmp_path / "run"
    with _emulator(tmp_path, truth=True) as emu:
        res = run_live(_cfg(emu), out, report=lambda line: None, confirm=None, plots=False)
    s = res.summary
    assert s["stopped_because"] == "steps", s.get("message")
    run = _complete(out)
    assert run.config["shadow"] is True
    sh = s["shadow"]
    assert sh["state"] == "on" and sh["off"] is None and sh["error"] is None, sh
    assert not run.events_of("shadow_off")
    rows = _shadow_rows(out)
    assert tuple(rows) == FILE_COLUMNS
    t_sig = np.asarray(run.signals["t"], dtype=float)
    assert np.array_equal(rows["t"], t_sig) and sh["rows"] == len(t_sig)
    # the lags judged (outside the catch-ups: the twin made, the release placed) stayed within the limit; the
    # catch-ups' own lags may be longer, which is what the grace is for
    assert sh["judged_lag_ms"]["max"] <= 1e3 * sh["lag_limit_s"]
    assert sh["judged_lag_ms"]["max"] <= sh["lag_ms"]["max"]
    # started from the estimate: the held lean the estimator read (the hand holds the object at the gait's 14 deg)
    assert abs(sh["phi0_deg"] - 14.0) < 1.5, sh["phi0_deg"]
    # the shadow's rocking angle against the emulator's, on the emulator's clock (the RTDE packages' timestamps)
    truth = np.genfromtxt(tmp_path / "truth.csv", delimiter=",", names=True)
    walk = (rows["t"] >= res.controller.t_release) & (rows["t"] <= res.controller.step_zero_times[-1])
    t_emu = res.link_timing.to_controller(rows["t"][walk])
    phi_true = np.interp(t_emu, truth["t"], truth["phi"])
    err = np.degrees(np.sqrt(np.mean((rows["shadow_phi"][walk] - phi_true) ** 2)))
    swing = np.degrees(np.sqrt(np.mean(phi_true ** 2)))
    assert swing > 5.0, swing
    # its simulated IMU is a BNO055's: unit quaternions, gravity's reaction on the accelerometer
    qn = np.sqrt(sum(rows[f"shadow_imu_q{c}"][walk] ** 2 for c in "wxyz"))
    g = np.sqrt(sum(rows[f"shadow_imu_a{c}"][walk] ** 2 for c in "xyz"))
    assert np.all(np.abs(qn - 1.0) < 1e-3) and 8.0 < np.median(g) < 11.5
    # and it follows the emulated object to within a quarter of the swing (rms; the shadow is not corrected by the
    # measurements). Measured: 2.50 deg rms against a 9.54 deg swing (26 %) while its release, placed from the
    # estimate, was 80-100 ms late (about 10 deg of phase); 1.25-1.36 deg against 9.2-9.3 (13-15 %) since the
    # release is extrapolated back by the time the object takes to leave the held angle by the rule's 0.3 deg
    assert err < 0.25 * swing, (err, swing)


def test_shadow_twin_that_falls_behind_switches_itself_off(tmp_path):
    """A lag limit no process can meet (0.1 ms): the shadow switches itself off at its first judged row, says so
    in events.jsonl and summary.json, and the walk goes on to its steps regardless. Its lag is not judged during a
    catch-up's grace (at most CATCH_UP_GRACE = 5 s after the release is placed, less once its queue is empty): on a
    loaded machine a 2-step walk (about 3 s) could end inside it, so the walk is 5 steps (about 7.5 s)."""
    from twin.experiments.shadow import CATCH_UP_GRACE

    out = tmp_path / "run"
    steps = 5
    assert steps * 1.5 > CATCH_UP_GRACE + 1.0
    with _emulator(tmp_path, steps=steps) as emu:
        cfg = dataclasses.replace(_cfg(emu, steps=steps), shadow_lag_limit=1e-4)
        res = run_live(cfg, out, report=lambda line: None, confirm=None, plots=False)
    s = res.summary
    assert s["stopped_because"] == "steps", s.get("message")
    run = _complete(out)
    off = run.events_of("shadow_off")
    assert len(off) == 1 and off[0]["lag_s"] > 1e-4 and off[0]["lag_limit_s"] == 1e-4
    assert s["shadow"]["state"] == "switched off" and s["shadow"]["off"]["t"] == off[0]["t"]
    rows = _shadow_rows(out)
    assert 1 <= len(rows["t"]) < len(run.signals["t"]) and rows["t"][-1] <= float(f"{off[0]['t']:.10g}")


def test_no_shadow_runs_without_it(tmp_path):
    out = tmp_path / "run"
    with _emulator(tmp_path, steps=2) as emu:
        cfg = dataclasses.replace(_cfg(emu, steps=2), shadow=False)
        res = run_live(cfg, out, report=lambda line: None, confirm=None, plots=False)
    assert res.summary["stopped_because"] == "steps"
    assert not (out / "shadow.csv").exists() and "shadow" not in res.summary
    assert RunFolder(out).config["shadow"] is False
