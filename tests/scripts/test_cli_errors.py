"""The `rockwalk` contract for bad input (issue 14): every subcommand, each bad input a user makes, answers with
exit 2 and ONE line on stderr that names the flag or the file, in the flag's units, and no traceback; `--debug`
shows the traceback; an unexpected exception still shows its traceback. Most cases run in-process
(rockwalk.main); a few as a user runs them (a subprocess: PyBullet's banner, a closed stdout, a port in use)."""
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from rtde_fixtures import loopback_host
from scripts import rockwalk

ROOT = Path(__file__).resolve().parents[2]
ROW1 = ["--ab", "1.35", "--hee", "1.26"]
PLAN = ["plan", *ROW1, "--rock-deg", "14", "--steps", "4"]


def _bad_toml(tmp_path) -> str:
    f = tmp_path / "plan.json"
    f.write_text('{"displacement_m": 1.189}\n')  # a JSON file given where a TOML is expected
    return str(f)


def _listening(host: str) -> socket.socket:
    s = socket.socket()
    s.bind((host, 0))
    s.listen(1)
    return s


# (argv, what the one line must contain); "{tmp}" is a fresh folder, "{bad_toml}" a file that is not TOML
CASES = [
    # plan
    (PLAN[:6] + ["-14"] + PLAN[7:], ["--rock-deg", "got -14 deg"]),
    (PLAN[:6] + ["180"] + PLAN[7:], ["--rock-deg", "180 deg", "opposite B"]),
    (PLAN[:6] + ["nan"] + PLAN[7:], ["--rock-deg", "finite"]),
    ([*PLAN, "--tol", "0"], ["--tol", "rad"]),
    ([*PLAN, "--turn-deg", "720"], ["--turn-deg", "720 deg"]),
    ([*PLAN, "--heading-deg", "1e308"], ["--heading-deg", "deg"]),
    ([*PLAN, "--head", "90"], ["unrecognized arguments: --head"]),  # no abbreviations
    (["plan", *ROW1, "--rock", "14", "--steps", "4"], ["--rock"]),
    ([*PLAN[:7], "--steps", "0"], ["--steps"]),
    ([*PLAN, "--plot", "{tmp}/nope/plan.png"], ["--plot", "does not exist"]),
    ([*PLAN, "--plot", "{tmp}/plan.jpg"], ["--plot", ".png"]),
    (["plan", "--ab", "1.35", "--hee", "1.5", "--rock-deg", "14", "--steps", "4"], ["--hee"]),
    (["plan", "--ab", "1.6", "--hee", "1.26", "--rock-deg", "14", "--steps", "4"], ["--ab", "rod"]),
    ([*PLAN, "--preset", "nope"], ["--preset"]),
    (["plan", *ROW1, "--rock-deg", "14"], ["--steps"]),
    ([*PLAN, "--goal", "0", "1"], ["--steps/--goal"]),
    # fig5
    (["fig5", "--twin", "--twin-every", "0"], ["--twin-every"]),
    (["fig5", "--twin", "--twin-damping", "1", "--n", "2"], ["--twin-damping", "critical", "less damping"]),
    (["fig5", "--twin-damping", "-1"], ["--twin-damping"]),
    (["fig5", "--min-deg", "50", "--max-deg", "20"], ["--min-deg"]),
    (["fig5", "--max-deg", "95"], ["--max-deg", "95 deg"]),
    (["fig5", "--n", "1"], ["--n"]),
    (["fig5", "--plot", "{tmp}/nope/f.png"], ["--plot"]),
    # period
    (["period", "--tilt-deg", "95"], ["--tilt-deg", "95 deg"]),
    (["period", "--tilt-deg", "21.04", "--damping", "-1"], ["--damping"]),
    (["period", "--tilt-deg", "21.04", "--cycles", "2"], ["--cycles"]),
    (["period", "--tilt-deg", "21.04", "--amplitude-deg", "30"], ["--amplitude-deg", "30 deg"]),
    (["period", "--tilt-deg", "21.04", "--ab", "1.6"], ["--ab"]),
    (["period", "--tilt-deg", "21.04", "--gui"], ["--gui", "display"]),  # DISPLAY unset by the test
    # emulate-ur
    (["emulate-ur", "--host", "8.8.8.8"], ["--host", "8.8.8.8"]),
    (["emulate-ur", "--host", "localhost"], ["--host"]),
    (["emulate-ur", "--q0-deg", "0", "0", "0", "0", "0", "9999"], ["--q0-deg", "9999 deg"]),
    (["emulate-ur", "--scene", "--scene-config", "{tmp}/missing.toml"], ["--scene-config", "missing.toml"]),
    (["emulate-ur", "--scene", "--scene-config", "{bad_toml}"], ["plan.json", "TOML"]),
    (["emulate-ur", "--rtde-port", "70000"], ["--rtde-port"]),
    (["emulate-ur", "--ready-file", "{tmp}/nope/ur.ready"], ["--ready-file"]),
    (["emulate-ur", "--scene", "--gui"], ["--gui", "display"]),
    (["emulate-ur", "--scene", "--host", "8.8.8.8"], ["--host", "8.8.8.8", "cannot bind"]),
    # run (before anything connects: the address and the IMU URL's form)
    (["run", "--robot", "127.0.0.1:30004", "--imu", "loop://"], ["--robot", "without a port"]),
    (["run", "--robot", "socket://127.0.0.1", "--imu", "loop://"], ["--robot", "not a URL"]),
    (["run", "--robot", "a robot", "--imu", "loop://"], ["--robot", "IP address or a host name"]),
    (["run", "--robot", "127.0.0.1", "--imu", "bogus://x"], ["--imu", "'bogus' not known"]),
    # imu-emulate
    (["imu-emulate", "--host", "8.8.8.8", "--tcp", "0", "--duration", "1"], ["--host", "8.8.8.8"]),
    (["imu-emulate", "--tcp", "70000"], ["--tcp"]),
    (["imu-emulate", "--rock-deg", "95"], ["--rock-deg", "95 deg"]),
    (["imu-emulate", "--rest-s", "-1"], ["--rest-s"]),
    (["imu-emulate", "--mount-rpy-deg", "0", "0", "inf"], ["--mount-rpy-deg"]),
    (["imu-emulate", "--tcp", "0", "--rock-deg", "0"], ["--rock-deg"]),
    # calibrate-mount
    (["calibrate-mount", "--imu", "socket://127.0.0.1:9", *ROW1, "--out", "{tmp}/m.toml"], ["--imu"]),
    (["calibrate-mount", "--imu", "loop://", *ROW1, "--out", "{tmp}/nope/m.toml"], ["--out", "does not exist"]),
    (["calibrate-mount", "--imu", "loop://", "--ab", "1.35", "--hee", "2", "--out", "{tmp}/m.toml"], ["--hee"]),
    (["calibrate-mount", "--imu", "loop://", *ROW1, "--out", "{tmp}/m.toml", "--rock-s", "nan"], ["--rock-s"]),
    (["calibrate-mount", "--imu", "/dev/nonexistent", *ROW1, "--out", "{tmp}/m.toml"], ["--imu", "/dev/nonexistent"]),
    # estimate
    (["estimate", "--imu", "/dev/nonexistent", "--duration", "1"], ["--imu", "/dev/nonexistent"]),
    (["estimate", "--imu", "bogus://x", "--duration", "1"], ["--imu", "'bogus' not known"]),
    (["estimate", "--imu", "loop://", "--mount", "{tmp}/mount.toml"], ["--mount", "mount file"]),
    (["estimate", "--imu", "loop://", "--mount", "{bad_toml}"], ["--mount", "plan.json", "TOML"]),
    (["estimate", "--imu", "loop://", "--jsonl", "{tmp}/nope/est.jsonl"], ["--jsonl", "does not exist"]),
    (["estimate", "--imu", "loop://", "--append"], ["--append"]),
    (["estimate", "--imu", "socket://127.0.0.1:9", "--duration", "1"], ["--imu", "refused"]),
    (["estimate", "--imu", "loop://", "--estimator-config", "{tmp}/e.toml"], ["--estimator-config"]),
    (["estimate", "--imu", "loop://", "--mount-rpy-deg", "0", "nan", "0"], ["--mount-rpy-deg"]),
    # sim
    (["sim", "--world", "{tmp}/missing.toml"], ["--world", "missing.toml", "does not exist"]),
    (["sim", "--world", "{bad_toml}"], ["--world", "plan.json", "TOML"]),
    (["sim", "--world", "{bad_world}"], ["--world", "ab_eror"]),
    (["emulate-ur", "--world", "{good_world}"], ["--world", "needs --scene"]),
    # replay / compare / calibrate / export
    (["replay", "{tmp}/nowhere"], ["RUN_DIR", "nowhere", "does not exist"]),
    (["replay", "{tmp}"], ["RUN_DIR", "not a run folder", "config.toml"]),
    (["compare", "{tmp}", "{tmp}/b"], ["RUN_A", "not a run folder"]),
    (["calibrate", "{tmp}", "--params", "damping"], ["RUN_DIR", "not a run folder"]),
    (["export", "{tmp}", "--mcap", "{tmp}/x.mcap"], ["RUN_DIR", "not a run folder"]),
    (["calibrate", "{fake_run}", "--params", "damping,stiffness"], ["--params", "stiffness", "choose from"]),
    (["calibrate", "{fake_run}", "--params", "ab,ab"], ["--params", "twice"]),
    (["export", "{fake_run}", "--mcap", "{tmp}/x.txt"], ["--mcap", ".mcap"]),
    (["replay", "{fake_run}", "--out", "{tmp}/r"], ["no measured joint trajectory"]),
    (["compare", "{fake_run}", "{fake_run}", "--out", "{tmp}/nowhere/r"], ["--out", "does not exist"]),
    # wait-ready
    (["wait-ready", "{tmp}/never.ready", "--timeout", "0.3"], ["never.ready", "--timeout"]),
    (["wait-ready", "{tmp}/x.ready", "--timeout", "0"], ["--timeout"]),
    # the dispatcher itself
    (["nope"], ["invalid choice: 'nope'"]),
    ([], ["COMMAND"]),
]


def _bad_world(tmp_path) -> str:
    f = tmp_path / "world.toml"
    f.write_text("[object]\nab_eror = 0.05\n")  # a misspelt field
    return str(f)


def _fake_run(tmp_path) -> str:
    d = tmp_path / "fake_run"  # the files of a run folder, empty: the flags after it are checked
    d.mkdir(exist_ok=True)
    for name in ("config.toml", "signals.csv", "events.jsonl"):
        (d / name).write_text("")
    return str(d)


def _expand(argv, tmp_path):
    bad, world, run = _bad_toml(tmp_path), _bad_world(tmp_path), _fake_run(tmp_path)
    return [a.replace("{tmp}", str(tmp_path)).replace("{bad_toml}", bad).replace("{bad_world}", world)
            .replace("{fake_run}", run)
            .replace("{good_world}", str(ROOT / "twin" / "presets" / "worlds" / "ab_5cm.toml")) for a in argv]


def _ids():
    return [" ".join(a)[:70] or "(no command)" for a, _ in CASES]


@pytest.mark.parametrize("argv,expect", CASES, ids=_ids())
def test_bad_input_is_one_line_naming_the_flag_exit_2(argv, expect, tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    rc = rockwalk.main(_expand(argv, tmp_path))
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert lines[0].startswith("rockwalk"), lines[0]
    for text in expect:
        assert text in lines[0], lines[0]


def test_port_in_use_names_the_port_flag(capsys):
    host = loopback_host()
    held = _listening(host)
    try:
        port = held.getsockname()[1]
        rc = rockwalk.main(["emulate-ur", "--host", host, "--rtde-port", str(port), "--dashboard-port", "0",
                            "--script-port", "0", "--seconds", "1"])
        rc2 = rockwalk.main(["imu-emulate", "--host", host, "--tcp", str(port), "--duration", "1"])
    finally:
        held.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and rc2 == 2, err
    assert len(err) == 2 and "Traceback" not in "".join(err)
    assert "--rtde-port" in err[0] and "in use" in err[0] and str(port) in err[0]
    assert "--tcp" in err[1] and str(port) in err[1]


def test_every_port_of_the_emulated_bench_in_use_names_its_flag(capsys):
    host = loopback_host()
    held = _listening(host)
    try:
        port = str(held.getsockname()[1])
        free = ["--rtde-port", "0", "--dashboard-port", "0", "--script-port", "0", "--seconds", "1"]
        cases = {"--dashboard-port": ["emulate-ur", "--host", host, *free[:2], "--dashboard-port", port, *free[4:]],
                 "--script-port": ["emulate-ur", "--host", host, *free[:4], "--script-port", port, *free[6:]],
                 "--imu-tcp": ["emulate-ur", "--scene", "--hand", "--host", host, "--imu-tcp", port, *free]}
        for flag, argv in cases.items():
            rc = rockwalk.main(argv)
            err = capsys.readouterr().err.strip().splitlines()
            assert rc == 2 and len(err) == 1 and "Traceback" not in err[0], (flag, err)
            assert err[0].startswith(f"rockwalk emulate-ur: error: {flag}") and port in err[0], err
            assert "in use" in err[0], err
    finally:
        held.close()


def test_a_robot_that_refuses_or_does_not_answer_is_one_line(capsys):
    """`rockwalk run` against an address where nothing listens (refused), and against one where something listens
    on the RTDE port but never answers (not a UR controller: the RTDE handshake times out)."""
    nobody = loopback_host()
    rc = rockwalk.main(["run", "--robot", nobody, "--imu", "loop://", "--steps", "3"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("rockwalk run: error: --robot"), err
    assert nobody in err[0] and "refused" in err[0]
    mute = loopback_host()
    held = socket.socket()
    held.bind((mute, 30004))
    held.listen(1)
    try:
        rc = rockwalk.main(["run", "--robot", mute, "--imu", "loop://", "--steps", "3"])
    finally:
        held.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("rockwalk run: error: --robot"), err
    assert mute in err[0] and "no reply" in err[0]


def test_measurement_that_cannot_be_made_says_what_to_change(capsys):
    """The free-rocking experiment with a damper that kills the swing before 3 cycles (issue 14: "only 1 full
    cycles observed" was a traceback)."""
    rc = rockwalk.main(["period", "--tilt-deg", "21.04", "--damping", "0.3", "--ideal-imu"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert "--damping" in err[0] and "less damping" in err[0] and "cycles" in err[0]


def test_debug_shows_the_traceback_of_a_known_failure(capsys):
    assert rockwalk.main(["--debug", *PLAN, "--tol", "0"]) == 2
    assert "Traceback" in capsys.readouterr().err
    assert rockwalk.main([*PLAN[:7], "--debug"]) == 2  # after the subcommand too (--steps missing)
    err = capsys.readouterr().err
    assert "Traceback" in err and err.strip().splitlines()[-1].startswith("rockwalk plan: error: --steps")


def test_an_unexpected_exception_keeps_its_traceback(monkeypatch):
    from scripts import cmd_plan

    def boom(args):
        raise KeyError("a bug")

    monkeypatch.setattr(cmd_plan, "build", boom)
    with pytest.raises(KeyError):
        rockwalk.main(PLAN)


def test_every_subcommand_refuses_abbreviations():
    parser = rockwalk.build_parser()
    assert parser.allow_abbrev is False
    subs = next(a for a in parser._actions if a.dest == "command").choices
    assert {"plan", "fig5", "period", "emulate-ur", "imu-emulate", "calibrate-mount", "estimate",
            "wait-ready"} <= set(subs)
    assert all(p.allow_abbrev is False for p in subs.values())


def test_angles_are_normalised_into_one_turn(capsys):
    assert rockwalk.main([*PLAN, "--heading-deg", "-270", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["heading_deg"] == 90.0


# ---- as a user runs them ------------------------------------------------------------------------------------
def _run(args, **kw):
    return subprocess.run([sys.executable, "-m", "scripts.rockwalk", *args], cwd=str(ROOT), capture_output=True,
                          text=True, timeout=180, env=dict(os.environ, PYTHONPATH=str(ROOT)), **kw)


def test_no_pybullet_banner_and_a_ready_line(tmp_path):
    ready = tmp_path / "ur.ready"
    r = _run(["emulate-ur", "--host", loopback_host(), "--rtde-port", "0", "--dashboard-port", "0",
              "--script-port", "0", "--seconds", "0.5", "--status-every", "0", "--ready-file", str(ready)])
    assert r.returncode == 0, r.stderr
    assert "pybullet build time" not in r.stdout + r.stderr
    assert r.stderr == ""
    ready_lines = [x for x in r.stdout.splitlines() if x.startswith("ready:")]
    assert len(ready_lines) == 1 and "rtde" in ready_lines[0]
    assert not ready.exists()  # withdrawn on exit


def test_a_closed_stdout_is_one_line_not_a_traceback():
    p = subprocess.Popen([sys.executable, "-m", "scripts.rockwalk", *PLAN[:7], "--steps", "4000", "--json"],
                         cwd=str(ROOT), env=dict(os.environ, PYTHONPATH=str(ROOT)), stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    p.stdout.read(10)  # like `| head -c 10`: read a little, then go away
    p.stdout.close()
    err = p.stderr.read()
    rc = p.wait(120)
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1, err
    assert "stdout" in lines[0] and "Traceback" not in err


def test_bad_input_from_a_shell_is_one_line(tmp_path):
    r = _run(["fig5", "--twin", "--twin-every", "0"])
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "--twin-every" in r.stderr, r.stderr
    r = _run(["estimate", "--imu", "loop://", "--mount", _bad_toml(tmp_path)])
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "plan.json" in r.stderr, r.stderr
