"""calibrate recovers a reality gap put into a "real" run on purpose (the independent reference: the world the
run was made in, which the calibration never reads) from what a live run has (the estimator's angles): the damper
within 10 % with the replayed displacement error at least halved, the IMU's extra latency within 3 ms. Lean: one
parameter each (the three together on 12-step runs: README, Sim against real)."""
from __future__ import annotations

from bridge.dry_run import DryRunConfig, run_dry
from conftest import DAMPING_REAL
from twin.experiments.calibrate import CalibrateConfig, calibrate
from twin.model.gait import GaitConfig
from twin.sim.world import WorldConfig

LATENCY = 0.02  # s of IMU latency beyond the twin's


def test_calibrate_recovers_the_damper(damped_run):
    res = calibrate(damped_run, CalibrateConfig(params=("damping",), max_evals=12, xatol=0.15))
    d = res.params["damping"]
    assert res.source == "est" and d["start"] == 0.070
    assert abs(d["value"] - DAMPING_REAL) < 0.1 * DAMPING_REAL, d
    assert 0 < d["sd"] < 0.02
    # the replayed prediction's displacement, against the run's truth (which the fit never saw)
    before, after = res.error_before["true"]["final_position_diff_m"], res.error_after["true"]["final_position_diff_m"]
    assert after <= 0.5 * before, (before, after)
    assert res.cost_after < 0.5 * res.cost_before
    assert res.world.losses.damping == d["value"]


def test_calibrate_recovers_the_imu_latency(tmp_path):
    world = WorldConfig(name="slow IMU").with_(**{"imu.latency_extra": LATENCY})
    run = tmp_path / "real"
    run_dry(DryRunConfig(gait=GaitConfig(steps=4), predict=False, seed=9, world=world), run, progress=False,
            plots=False)
    res = calibrate(run, CalibrateConfig(params=("latency",)))
    lat = res.params["latency"]
    assert abs(lat["value"] - LATENCY) < 0.003, lat
    assert 0 < lat["sd"] < 0.005
    # the run's estimate lags its replay's by about the latency before (compare's whole-walk correlation of the
    # estimates: -19.6 ms for 20 ms, measured), by most of it less after (0.6 ms)
    before, after = res.error_before["est"]["lag_ms"], res.error_after["est"]["lag_ms"]
    assert before < -15.0 and abs(after) < 0.3 * abs(before), (before, after)
    assert res.world.imu.latency_extra == lat["value"] and res.evals <= 4
