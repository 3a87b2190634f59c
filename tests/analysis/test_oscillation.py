"""twin.analysis.oscillation against known signals: a sine's period, a damped cosine's decay, a fitted offset."""
from __future__ import annotations

import math

import numpy as np
import pytest

from twin.analysis import oscillation
from twin.errors import MeasurementError


def test_period_from_signal_on_a_known_sine():
    t = np.arange(0.0, 10.0, 0.01)
    x = 0.05 * np.sin(2 * math.pi * t / 2.345 + 0.3)
    period, cycles = oscillation.period_from_signal(t, x)
    assert period == pytest.approx(2.345, rel=1e-4) and cycles >= 3
    ext = oscillation.extremes(0.05 * np.exp(-0.2 * t) * np.cos(2 * math.pi * t / 2.0))
    np.testing.assert_allclose(ext[2:5] / ext[1:4], math.exp(-0.2 * 1.0), rtol=2e-3)  # peaks after the first
    with pytest.raises(MeasurementError, match="cycles"):
        oscillation.period_from_signal(t[:300], x[:300])


def test_damped_fit_recovers_period_decay_and_offset():
    t = np.arange(0.0, 12.0, 0.01)
    rng = np.random.default_rng(3)
    x = 0.05 * np.exp(-0.27 * t) * np.cos(2 * math.pi * t / 2.62 + 0.4) + 0.01 + 0.0004 * t
    fit = oscillation.fit_damped_oscillation(t, x + rng.normal(0, 2e-4, t.size), 2.5)
    assert fit["period"] == pytest.approx(2.62, rel=2e-3)
    assert fit["decay_per_rock"] == pytest.approx(math.exp(-0.27 * 1.31), rel=5e-3)
    assert fit["offset"] == pytest.approx(0.01, abs=3e-4)
