"""twin.experiments.free_rocking (and `rockwalk period`): the twin's free-rocking period against the linearised 3D model (twin.model.dynamics)."""
from __future__ import annotations

import json
import math

import pytest

from scripts import rockwalk
from twin.experiments.free_rocking import measure_period
from twin.model.dynamics import planar_period


def test_realistic_imu_damped_twin_matches_the_damped_model():
    """Default twin (cage, calibrated damper) read through the realistic BNO055: the fitted period agrees with
    the true state's and with the damped linearised 3D model, and the fitted decay per rock with the model's
    exp(-sigma T/2) (measured at row 1: period +0.55 % vs the model, decay 0.701 vs 0.706)."""
    res = measure_period(math.acos(1.26 / 1.35), cycles=4)
    assert res["period_s"] == pytest.approx(res["state_period_s"], rel=5e-3)
    assert res["period_s"] == pytest.approx(res["model3d_damped_period_s"], rel=0.03)
    assert res["fit_decay_per_rock"] == pytest.approx(res["model3d_decay_per_rock"], abs=0.02)
    assert 0.65 < res["fit_decay_per_rock"] < 0.75  # the default damper's target: ~0.7 per rock


@pytest.mark.parametrize("holder", ["cage", "pivot"])
@pytest.mark.parametrize("tilt_deg", [15, 30, 50, 70])
def test_twin_period_matches_the_3d_model(tilt_deg, holder):
    """Loss-free, 3 deg release, >= 3 cycles: the twin's free-rocking period is within 3 % of the linearised 3D
    model (measured: cage -0.1..+1.1 %, pivot +0.15..+0.21 %; the pivot within 0.5 %), read both from the true
    state and from an ideal simulated IMU. (The realistic BNO055 model's fusion filter adds +0.4..+1.8 % to the
    apparent period over 3 cycles: a property of that sensor model, not of the twin.) The rod never leaves the
    cage."""
    res = measure_period(math.radians(tilt_deg), damping=0.0, holder=holder, cycles=3, ideal_imu=True)
    assert res["cycles"] >= 3
    tol = 0.03 if holder == "cage" else 0.005
    assert res["state_period_s"] == pytest.approx(res["model3d_period_s"], rel=tol)
    assert res["period_s"] == pytest.approx(res["model3d_period_s"], rel=tol)
    assert res["period_s"] == pytest.approx(res["state_period_s"], rel=2e-3)  # the ideal IMU reads the state
    assert res["max_rod_offset_m"] <= res["cage_clearance_m"] + 5e-4  # capsule penetration < 0.5 mm
    assert res["planar_model_period_s"] == pytest.approx(planar_period(math.radians(tilt_deg)))


def test_cli_json_and_bad_input(capsys):
    assert rockwalk.main(["period", "--tilt-deg", "40", "--pivot", "--cycles", "3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("period_s", "planar_model_period_s", "model3d_period_s", "tilt_deg", "ab_m"):
        assert key in out
    assert out["tilt_deg"] == pytest.approx(40.0)
    assert rockwalk.main(["period", "--tilt-deg", "95"]) == 2
    assert "tilt-deg" in capsys.readouterr().err
    assert rockwalk.main(["period", "--tilt-deg", "30", "--amplitude-deg", "50"]) == 2
    assert "amplitude-deg" in capsys.readouterr().err
    assert rockwalk.main(["period", "--tilt-deg", "30", "--ab", "2.0"]) == 2
    assert "ab" in capsys.readouterr().err
