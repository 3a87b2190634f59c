"""calibrate recovers a reality gap put into a "real" run on purpose (the independent reference: the world file
the run was made in, which the calibration never reads): the damper within 10 %, the IMU's extra latency within
3 ms, and the replayed prediction's displacement error at least halved."""
from __future__ import annotations

import math

from bridge.dry_run import DryRunConfig, run_dry
from twin.experiments.calibrate import CalibrateConfig, calibrate
from twin.model.gait import GaitConfig
from twin.sim.world import WorldConfig

DAMPING = 0.12  # N m s/rad, against the twin's 0.070
LATENCY = 0.015  # s of IMU latency beyond the twin's


def test_calibrate_recovers_the_damper_and_the_latency(tmp_path):
    world = WorldConfig(name="gap").with_(**{"losses.damping": DAMPING, "imu.latency_extra": LATENCY})
    run = tmp_path / "real"
    run_dry(DryRunConfig(gait=GaitConfig(steps=5), predict=False, seed=9, world=world), run, progress=False,
            plots=False)
    res = calibrate(run, CalibrateConfig(params=("damping", "latency"), max_evals=20))
    d, lat = res.params["damping"], res.params["latency"]
    assert abs(d["value"] - DAMPING) < 0.1 * DAMPING, d
    assert abs(lat["value"] - LATENCY) < 0.003, lat
    assert 0 < d["sd"] < 0.05 and 0 < lat["sd"] < 0.01
    assert res.source == "est"  # fitted on what a live run has; the truth only checks it
    before, after = res.error_before["true"]["final_position_diff_m"], res.error_after["true"]["final_position_diff_m"]
    assert after <= 0.5 * before, (before, after)
    assert math.isfinite(res.cost_after) and res.cost_after < 0.5 * res.cost_before
    assert res.world.losses.damping == d["value"] and res.world.imu.latency_extra == lat["value"]
