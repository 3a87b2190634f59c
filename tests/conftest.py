"""Shared fixtures. Short dry runs for the compare / replay / calibrate / export tests: the twin itself, and a "real"
world that differs from it on purpose (twice the damper: twin.sim.world). Session-scoped: each made once, when used."""
from __future__ import annotations

import pytest

from bridge.dry_run import DryRunConfig, run_dry
from twin.model.gait import GaitConfig
from twin.sim.world import WorldConfig

STEPS = 6
DAMPING_REAL = 0.14  # the "real" world's damper: 2x the twin's calibrated 0.070


@pytest.fixture(scope="session")
def twin_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "twin"
    run_dry(DryRunConfig(gait=GaitConfig(steps=STEPS), predict=False, seed=3), out, progress=False, plots=False)
    return out


@pytest.fixture(scope="session")
def damped_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "damped"
    world = WorldConfig(name="damping 2x").with_(**{"losses.damping": DAMPING_REAL})
    run_dry(DryRunConfig(gait=GaitConfig(steps=STEPS), predict=False, seed=5, world=world), out, progress=False,
            plots=False)
    return out
