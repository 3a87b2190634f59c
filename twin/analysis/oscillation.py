"""Oscillation analysis of a sampled signal (pure numpy/scipy): zero crossings, the mean period over full cycles,
a damped-oscillation fit with offset and drift, and the extremes of each half-cycle (swing)."""
from __future__ import annotations

import math

import numpy as np

from twin.errors import MeasurementError


def crossings(t: np.ndarray, x: np.ndarray, upward: bool = True) -> np.ndarray:
    """Interpolated times where x crosses 0 (upward or downward)."""
    if upward:
        idx = np.nonzero((x[:-1] < 0) & (x[1:] >= 0))[0]
    else:
        idx = np.nonzero((x[:-1] > 0) & (x[1:] <= 0))[0]
    return t[idx] - x[idx] * (t[idx + 1] - t[idx]) / (x[idx + 1] - x[idx])


def period_from_signal(t, x, min_cycles: int = 3) -> tuple[float, int]:
    """Mean period of an oscillation around 0 from its upward zero crossings: (period, cycles used).

    Raises twin.errors.MeasurementError (a ValueError) when fewer than `min_cycles` full cycles are seen."""
    t, x = np.asarray(t, dtype=float), np.asarray(x, dtype=float)
    up = crossings(t, x, True)
    if len(up) < min_cycles + 1:
        raise MeasurementError(f"only {max(len(up) - 1, 0)} full cycles observed (need {min_cycles})")
    return float((up[-1] - up[0]) / (len(up) - 1)), len(up) - 1


def fit_damped_oscillation(t, x, period_guess: float) -> dict:
    """Least-squares fit of x(t) = exp(-sigma t) (a cos(w t) + b sin(w t)) + c0 + c1 t.

    The offset and the slow drift absorb a simulated (or real) IMU's fused-orientation offset, so the period
    and the decay come from the whole record rather than from zero crossings of a shifted, noisy signal.
    Returns period (2 pi / w, the damped period), sigma, decay_per_rock = exp(-sigma period / 2), the rms
    residual and the fitted offset."""
    from scipy.optimize import least_squares

    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    t0 = t[0]
    tt = t - t0

    def model(p):
        a, b, w, sg, c0, c1 = p
        return np.exp(-sg * tt) * (a * np.cos(w * tt) + b * np.sin(w * tt)) + c0 + c1 * tt

    amp = 0.5 * (x.max() - x.min())
    p0 = [x[0] - np.median(x), 0.0, 2 * math.pi / period_guess, 0.1, float(np.median(x)), 0.0]
    res = least_squares(lambda p: model(p) - x, p0, x_scale=[amp, amp, 1.0, 0.1, amp, amp / tt[-1]])
    a, b, w, sg, c0, c1 = res.x
    period = 2 * math.pi / abs(w)
    return {"period": period, "sigma": float(sg), "decay_per_rock": math.exp(-sg * period / 2),
            "rms_residual": float(np.sqrt(np.mean(res.fun**2))), "offset": float(c0)}


def extremes(x) -> np.ndarray:
    """max |x| of each half-cycle: between successive zero crossings (the first from the start). Robust to the
    quantisation plateaus of a sampled signal."""
    x = np.asarray(x, dtype=float)
    s = np.signbit(x)
    cuts = np.nonzero(s[1:] != s[:-1])[0] + 1
    segs = np.split(np.abs(x), cuts)
    return np.array([seg.max() for seg in segs[:-1] if len(seg)])  # the last one may be unfinished


__all__ = ["period_from_signal", "fit_damped_oscillation", "extremes", "crossings"]
