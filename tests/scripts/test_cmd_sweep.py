"""`rockwalk sweep` and `rockwalk optimise` refuse bad input with one line naming the flag or the file (exit 2),
before any cluster is made. The commands' runs: tests/bridge/test_sweep_engine.py."""
from __future__ import annotations

import pytest

from scripts import rockwalk

GOOD = """[sweep]
gait = "default"
steps = 2
[parameters]
rock = [0.2443]
"""


@pytest.mark.parametrize("argv, expect", [
    (["sweep", "{tmp}/nope.toml"], ["GRID.toml", "does not exist"]),
    (["sweep", "{tmp}/notoml.toml"], ["notoml.toml", "not a valid TOML"]),
    (["sweep", "{tmp}/badkey.toml"], ["badkey.toml", "parameter 'rockk'", "no field"]),
    (["sweep", "{tmp}/badcase.toml"], ["badcase.toml", "mass_scale"]),
    (["sweep", "{tmp}/good.toml", "--address", "nohost"], ["--address", "HOST:PORT"]),
    (["sweep", "{tmp}/good.toml", "--plot-x", "hee"], ["--plot-x", "'hee' is not a parameter"]),
    (["sweep", "{tmp}/good.toml", "--out", "{tmp}/nope/out"], ["--out", "does not exist"]),
    (["sweep", "{tmp}/good.toml", "--workers", "0"], ["--workers"]),
    (["optimise", "--budget", "2", "--cases", "3"], ["--budget", "3 cases"]),
    (["optimise", "--space", "{tmp}/badkey.toml"], ["--space", "[space]"]),
    (["optimise", "--space", "{tmp}/space_bad.toml"], ["--space", "rockk"]),
    (["optimise", "--out", "{tmp}/nope/out"], ["--out", "does not exist"]),
    (["optimise", "--quantile", "2"], ["--quantile", "[0, 1]"]),
    (["optimise", "--gait", "nope"], ["nope"]),
])
def test_bad_input_is_one_line_exit_2(argv, expect, tmp_path, capsys):
    (tmp_path / "notoml.toml").write_text('{"a": 1}\n')
    (tmp_path / "good.toml").write_text(GOOD)
    (tmp_path / "badkey.toml").write_text(GOOD.replace("rock =", "rockk ="))
    (tmp_path / "badcase.toml").write_text(GOOD + "[perturbations]\nmass_scale = [0.0]\n")
    (tmp_path / "space_bad.toml").write_text("[space]\nrockk = {lo = 0.2, hi = 0.3}\n")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert rockwalk.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    for word in expect:
        assert word in err[0], (word, err[0])
