"""The README's hardware-free session, run as a user runs it (issue 14): the block between the `<!-- session -->`
marker and the end of its code fence, pasted as one block into bash (here: one bash script, stricter than a paste:
it stops at the first failing line); then the IMU rest phase typed slowly, and a calibration that records a
moving object failing early with advice."""
from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def readme_session() -> str:
    lines = (ROOT / "README.md").read_text().splitlines()
    start = lines.index("<!-- session -->")
    assert lines[start + 1].startswith("```")
    end = next(i for i in range(start + 2, len(lines)) if lines[i].startswith("```"))
    return "\n".join(lines[start + 2:end]) + "\n"


def _free(host: str, port: int) -> bool:
    s = socket.socket()
    try:
        s.bind((host, port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def _shims(tmp_path: Path) -> dict:
    """`rockwalk` and `python` on PATH run this checkout with this interpreter (the package may be installed
    from another checkout)."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name, cmd in (("rockwalk", f'"{sys.executable}" -m scripts.rockwalk'), ("python", f'"{sys.executable}"')):
        f = bin_dir / name
        f.write_text(f"#!/bin/sh\nexec {cmd} \"$@\"\n")
        f.chmod(0o755)
    return dict(os.environ, PATH=f"{bin_dir}{os.pathsep}{os.environ['PATH']}", PYTHONPATH=str(ROOT),
                MPLBACKEND="Agg")


def test_readme_session_pasted_as_one_block(tmp_path):
    pytest.importorskip("rtde_receive")
    busy = [p for p in (5760, 30004, 29999, 30003) if not _free("127.0.0.1", p)]
    if busy:
        pytest.skip(f"127.0.0.1 ports {busy} are in use by another program: the README session needs them")
    work = tmp_path / "session"
    work.mkdir()
    script = "set -euo pipefail\n" + readme_session()
    r = subprocess.run(["bash", "-c", script], cwd=work, env=_shims(tmp_path), capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, f"stdout:\n{r.stdout[-3000:]}\nstderr:\n{r.stderr[-3000:]}"
    assert "pybullet build time" not in r.stdout + r.stderr
    plan = json.loads((work / "plan.json").read_text())
    assert len(plan["waypoints"]) == 41
    from twin.estimation.mount import MountConfig, load_mount, rotation_angle

    m = load_mount(work / "mount.toml")
    want = MountConfig.from_rpy(*(math.radians(x) for x in (10.0, -20.0, 35.0)))
    assert math.degrees(rotation_angle(m.matrix, want.matrix)) < 2.5  # as the calibrate-mount CLI test's bound
    recs = [json.loads(x) for x in (work / "est.jsonl").read_text().splitlines()]
    assert sum(r["type"] == "estimate" for r in recs) > 300 and any(r["type"] == "event" for r in recs)
    printed = [x for x in r.stdout.splitlines() if x.startswith("[")]  # getActualQ(), printed as a list
    assert len(printed) == 1 and len(json.loads(printed[0])) == 6, r.stdout[-2000:]
    assert sum(x.startswith("ready: ") for x in r.stdout.splitlines()) == 2  # both servers said so
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and any((work / f).exists() for f in ("imu.ready", "ur.ready")):
        time.sleep(0.1)
    assert not (work / "imu.ready").exists() and not (work / "ur.ready").exists()  # both servers stopped


def _imu_emulator(tmp_path, *flags):
    ready = tmp_path / "imu.ready"
    p = subprocess.Popen([sys.executable, "-m", "scripts.rockwalk", "imu-emulate", "--tcp", "0", "--rock-deg", "3",
                          "--ready-file", str(ready), *flags], cwd=str(ROOT),
                         env=dict(os.environ, PYTHONPATH=str(ROOT)), stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True)
    r = subprocess.run([sys.executable, "-m", "scripts.rockwalk", "wait-ready", str(ready), "--timeout", "60"],
                       cwd=str(ROOT), env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return p, json.loads(r.stdout)["url"]


def _stop(p):
    if p.poll() is None:
        p.terminate()
    p.wait(20)
    p.stderr.close()


def test_rest_starts_when_the_client_connects_so_a_slow_typist_calibrates(tmp_path, capsys):
    from scripts import rockwalk

    p, url = _imu_emulator(tmp_path, "--rest-s", "3", "--seed", "2")
    try:
        time.sleep(5.0)  # the user types slowly: longer than the whole rest phase
        rc = rockwalk.main(["calibrate-mount", "--imu", url, "--ab", "1.35", "--hee", "1.26", "--rest-s", "1.5",
                            "--rock-s", "3", "--out", str(tmp_path / "m.toml")])
    finally:
        _stop(p)
    out = capsys.readouterr()
    assert rc == 0, out.err
    assert (tmp_path / "m.toml").is_file()


def test_an_object_that_moves_during_the_rest_fails_at_once_with_advice(tmp_path, capsys):
    from scripts import rockwalk

    p, url = _imu_emulator(tmp_path, "--rest-s", "1.5", "--seed", "3")
    try:  # the rest recording (3 s) outlasts the emulator's rest (1.5 s): the object is pushed during it
        t0 = time.monotonic()
        rc = rockwalk.main(["calibrate-mount", "--imu", url, "--ab", "1.35", "--hee", "1.26", "--rest-s", "3",
                            "--motion-timeout", "30", "--out", str(tmp_path / "m.toml")])
        took = time.monotonic() - t0
    finally:
        _stop(p)
    out = capsys.readouterr()
    lines = out.err.strip().splitlines()
    assert rc == 2 and len(lines) == 1, out.err
    assert "the object moved" in lines[0] and "--rest-s" in lines[0] and "restart" in lines[0]
    assert "step 2/2" not in out.out  # refused before the rocking was asked for
    assert took < 15  # not after waiting for (and recording) the rocking: rest 3 s + connection
    assert not (tmp_path / "m.toml").exists()
