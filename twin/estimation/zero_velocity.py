"""When does the rocking velocity vanish? A model-based predictor and the authors' gyro-threshold baseline.

The controller relocates the apex at the instant phi_dot = 0 that ends a step (paper Sec. V). Detecting it after
the fact is late by the IMU's latency (sample age + filter delay + serial transport, ~15 ms) and by whatever the
detector needs; a relocation command itself takes time to land. So:

`ZeroVelocityPredictor` forecasts the next zero from the estimator's state: during the outward half-swing
(phi * phi_dot > 0, the velocity decaying towards the turning point) it integrates the exact reduced dynamics
(the estimator's tabulated RockingModel terms, with the stiffness scale and damping each estimate carries: the
adaptive estimator's current ones) forward from (phi, phi_dot) with RK4 steps
of `step` until phi_dot changes sign, and locates the root on the last step by cubic Hermite interpolation of
phi_dot (using phi_ddot at both ends). The forecast is in device time; it is mapped to the host clock through
the running minimum of t_host - t_device (the clock offset plus the fastest-path transport latency) minus the
known transport `latency` of that fastest path; the forecast starts from the instant the estimate describes,
est.t_state = t_device - the estimator's sample_delay (mean sample age + gyro filter delay), so a sample's state is
dated to the physical instant it describes. The event
fires on the first sample whose host arrival is within `lead` of the forecast zero; it carries the forecast
(host time, and phi at the zero), so a scheduler can aim the relocation at it exactly. One event per swing, armed
on the swing's outward half (phi and phi_dot of one sign, |phi_dot| > min_speed); if the velocity changes sign
before an event fired, a late event is emitted (counted).

`ThresholdTrigger` is the baseline: |gyro - bias| falls below `threshold` after having exceeded `arm` in the
swing; its event is the sample's host arrival time (what a host knows when it sees the sample). The bias comes
from the rest calibration (twin.estimation.mount), which the baseline deserves too; `tune_threshold` picks its threshold
on separate data (minimum rms timing error), so the comparison is against a tuned baseline.

This module imports no pybullet.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Iterable, Protocol, Sequence

import numpy as np

from twin.estimation.estimator import ReducedTable, RockingEstimate, RockingEstimator
from twin.robot.interfaces import ImuSample


@dataclass(frozen=True)
class ZeroVelocityConfig:
    """Predictor settings (seconds, rad/s)."""

    lead: float = 0.05  # s: fire this long before the forecast zero
    latency: float = 0.005  # s: transport latency from the device's time stamp to host arrival, fastest path (the
    #                         state's own age behind t_device is the estimator's sample_delay: est.t_state)
    horizon: float = 1.0  # s: longest forecast integrated
    step: float = 0.02  # s: RK4 step of the forecast
    min_speed: float = 0.05  # rad/s: |phi_dot| a swing must exceed to arm an event
    clock_window: float = 5.0  # s of device time for the running-minimum clock offset

    def __post_init__(self):
        for name in ("horizon", "step", "min_speed", "clock_window"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"zero-velocity {name} must be a positive number, got {v!r}")
        for name in ("lead", "latency"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"zero-velocity {name} must be a non-negative number of seconds, got {v!r}")
        if self.lead >= self.horizon:
            raise ValueError(f"zero-velocity lead ({self.lead} s) must be shorter than the horizon ({self.horizon} s)")


@dataclass(frozen=True)
class ZeroVelocityForecast:
    t_zero_device: float
    t_zero_host: float
    phi_at_zero: float


@dataclass(frozen=True)
class ZeroVelocityEvent:
    """A zero-velocity event. t_zero_host: when phi_dot = 0 happens (forecast or claimed), host clock."""

    kind: str  # "predicted" or "threshold"
    t_fire_host: float  # host arrival time of the sample that fired it
    t_zero_host: float
    phi_at_zero: float  # rad (nan for the threshold trigger)
    swing: int  # sign of phi_dot in the swing that ends
    late: bool = False

    def to_dict(self) -> dict:
        return {"event": "zero_velocity", "kind": self.kind, "t_fire_host": self.t_fire_host,
                "t_zero_host": self.t_zero_host, "phi_at_zero": None if math.isnan(self.phi_at_zero) else self.phi_at_zero,
                "swing": self.swing, "late": self.late}


class _RunningMin:
    """Minimum of (t_host - t_device) over a window of device time (monotonic deque)."""

    def __init__(self, window: float):
        self.window = window
        self._q: deque[tuple[float, float]] = deque()

    def update(self, t_dev: float, t_host: float) -> float:
        d = t_host - t_dev
        q = self._q
        while q and q[-1][1] >= d:
            q.pop()
        q.append((t_dev, d))
        while q[0][0] < t_dev - self.window:
            q.popleft()
        return q[0][1]


class ZeroVelocityPredictor:
    """Feed it every RockingEstimate; `update` returns a ZeroVelocityEvent when one fires."""

    def __init__(self, table: ReducedTable, config: ZeroVelocityConfig | None = None):
        self.table = table
        self.config = config or ZeroVelocityConfig()
        self._clock = _RunningMin(self.config.clock_window)
        self._offset = 0.0
        self._armed = 0  # sign of the swing armed, 0 = not armed
        self._done = 0  # sign of the swing whose event has fired
        self._prev: RockingEstimate | None = None
        self.last_forecast: ZeroVelocityForecast | None = None
        self.fired = 0
        self.late = 0

    @staticmethod
    def for_estimator(estimator: RockingEstimator, config: ZeroVelocityConfig | None = None) -> "ZeroVelocityPredictor":
        return ZeroVelocityPredictor(estimator.table, config)

    def time_to_zero(self, phi: float, w: float, stiffness: float = 1.0,
                     damping: float | None = None) -> tuple[float, float] | None:
        """(time until phi_dot = 0, phi there) integrating the reduced dynamics (with the stiffness scale and the
        damping given: an adaptive estimator's current ones; default the table's model); None beyond the horizon."""
        acc = self.table.accel_scalar
        k = stiffness
        c = self.table.damping if damping is None else damping
        h = self.config.step
        t = 0.0
        a = acc(phi, w, k, c)
        s = 1.0 if w > 0 else -1.0
        nmax = int(math.ceil(self.config.horizon / h))
        for _ in range(nmax):
            k1p, k1w = w, a
            k2p, k2w = w + 0.5 * h * k1w, acc(phi + 0.5 * h * k1p, w + 0.5 * h * k1w, k, c)
            k3p, k3w = w + 0.5 * h * k2w, acc(phi + 0.5 * h * k2p, w + 0.5 * h * k2w, k, c)
            k4p, k4w = w + h * k3w, acc(phi + h * k3p, w + h * k3w, k, c)
            p1 = phi + h / 6 * (k1p + 2 * k2p + 2 * k3p + k4p)
            w1 = w + h / 6 * (k1w + 2 * k2w + 2 * k3w + k4w)
            a1 = acc(p1, w1, k, c)
            if w1 * s <= 0:
                tau = _hermite_root(w, a, w1, a1, h)
                # phi at the root: cubic Hermite of phi with slopes w, w1
                ph = _hermite(phi, w, p1, w1, h, tau)
                return t + tau, ph
            phi, w, a = p1, w1, a1
            t += h
        return None

    def update(self, est: RockingEstimate) -> ZeroVelocityEvent | None:
        cfg = self.config
        self._offset = self._clock.update(est.t_device, est.t_host)
        prev, self._prev = self._prev, est
        if est.reset:
            self._armed = self._done = 0
            self.last_forecast = None
            return None
        w, phi = est.phi_dot, est.phi
        sign = 1 if w > 0 else -1
        event = None
        if self._armed and sign != self._armed:
            # the zero went by before an event fired: report it late (linear interpolation of phi_dot)
            t0 = _t_state(est)
            if prev is not None and prev.phi_dot != w:
                t0 = _t_state(prev) + (_t_state(est) - _t_state(prev)) * prev.phi_dot / (prev.phi_dot - w)
            event = ZeroVelocityEvent("predicted", est.t_host, t0 + self._offset - cfg.latency, phi, self._armed,
                                      late=True)
            self.late += 1
            self.fired += 1
            self._done, self._armed = self._armed, 0
        # a swing is armed only on its outward half (phi and phi_dot of one sign): a free rocking's zero lies at an
        # extreme, never on the inward half, so a wobble of phi_dot through 0 there (the counter-roll of a
        # relocation right after a zero) neither starts a new swing nor reports a late zero on the side just done
        fast = abs(w) > cfg.min_speed and phi * w > 0
        if self._done and sign != self._done and fast:
            self._done = 0  # a new swing has begun
        if not self._armed and not self._done and fast:
            self._armed = sign
        self.last_forecast = None
        if self._armed and phi * w > 0:
            r = self.time_to_zero(phi, w, est.stiffness, est.damping)
            if r is not None:
                tz_dev = _t_state(est) + r[0]
                tz_host = tz_dev + self._offset - cfg.latency
                self.last_forecast = ZeroVelocityForecast(tz_dev, tz_host, r[1])
                if tz_host - est.t_host <= cfg.lead and event is None:
                    event = ZeroVelocityEvent("predicted", est.t_host, tz_host, r[1], self._armed)
                    self.fired += 1
                    self._done, self._armed = self._armed, 0
        return event


def _t_state(est: RockingEstimate) -> float:
    return est.t_device if est.t_state is None else est.t_state


def _hermite(y0, d0, y1, d1, h, t):
    s = t / h
    h00 = 2 * s ** 3 - 3 * s ** 2 + 1
    h10 = s ** 3 - 2 * s ** 2 + s
    h01 = -2 * s ** 3 + 3 * s ** 2
    h11 = s ** 3 - s ** 2
    return h00 * y0 + h10 * h * d0 + h01 * y1 + h11 * h * d1


def _hermite_root(w0, a0, w1, a1, h) -> float:
    """Root in [0, h] of the cubic Hermite through (0, w0, a0) and (h, w1, a1), w0 and w1 of opposite sign
    (or w1 = 0): bisection refined by the secant, 40 iterations at most."""
    lo, hi = 0.0, h
    flo = w0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        fm = _hermite(w0, a0, w1, a1, h, mid)
        if (fm > 0) == (flo > 0) and fm != 0:
            lo, flo = mid, fm
        else:
            hi = mid
        if hi - lo < 1e-7:
            break
    return 0.5 * (lo + hi)


# ---- baseline -----------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ThresholdConfig:
    """The authors' trigger: |gyro - bias| < threshold after |gyro - bias| > arm. rad/s."""

    threshold: float = math.radians(3.0)
    arm: float = math.radians(10.0)
    bias: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self):
        for name in ("threshold", "arm"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"threshold trigger {name} must be a positive rate in rad/s, got {v!r}")
        if self.arm <= self.threshold:
            raise ValueError(f"threshold trigger arm ({self.arm}) must exceed threshold ({self.threshold})")


class ThresholdTrigger:
    def __init__(self, config: ThresholdConfig | None = None):
        self.config = config or ThresholdConfig()
        self._b = np.asarray(self.config.bias, dtype=float)
        self._armed = False
        self.fired = 0

    def update(self, sample: ImuSample) -> ZeroVelocityEvent | None:
        g = np.asarray(sample.gyro, dtype=float) - self._b
        if not np.all(np.isfinite(g)):
            return None
        n = float(math.sqrt(g @ g))
        if not self._armed:
            if n > self.config.arm:
                self._armed = True
            return None
        if n < self.config.threshold:
            self._armed = False
            self.fired += 1
            return ZeroVelocityEvent("threshold", float(sample.t_host), float(sample.t_host), math.nan, 0)
        return None


# ---- evaluation ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TimingStats:
    n: int  # true zeros evaluated
    matched: int
    missed: int
    spurious: int  # events matching no evaluated zero
    mean: float  # s, event t_zero_host - true zero
    sd: float  # s
    max_abs: float  # s
    late: int = 0

    def summary(self, name: str) -> str:
        return (f"{name}: n={self.n} matched={self.matched} missed={self.missed} spurious={self.spurious} "
                f"mean={self.mean * 1e3:+.2f} ms sd={self.sd * 1e3:.2f} ms max|e|={self.max_abs * 1e3:.2f} ms"
                + (f" late={self.late}" if self.late else ""))


def timing_stats(events: Sequence[ZeroVelocityEvent], zeros: Sequence[float], amplitudes: Sequence[float],
                 min_amplitude: float, window: float = 0.3, host_shift: float = 0.0) -> TimingStats:
    """Match each true zero (amplitude >= min_amplitude) with the nearest event within `window` s.

    Zeros are in physics time; `host_shift` maps them to the host clock (0 in the simulation)."""
    zs = [z + host_shift for z, a in zip(zeros, amplitudes) if a >= min_amplitude]
    all_z = [z + host_shift for z in zeros]
    times = np.array([e.t_zero_host for e in events])
    errs, used = [], set()
    for z in zs:
        if len(times) == 0:
            break
        i = int(np.argmin(np.abs(times - z)))
        if abs(times[i] - z) <= window and i not in used:
            used.add(i)
            errs.append(times[i] - z)
    # spurious: events not near any true zero at all
    spurious = sum(1 for t in times if not all_z or min(abs(t - z) for z in all_z) > window)
    e = np.array(errs)
    return TimingStats(n=len(zs), matched=len(errs), missed=len(zs) - len(errs), spurious=spurious,
                       mean=float(e.mean()) if len(e) else math.nan, sd=float(e.std(ddof=1)) if len(e) > 1 else math.nan,
                       max_abs=float(np.abs(e).max()) if len(e) else math.nan,
                       late=sum(1 for ev in events if ev.late))


class LabelledRun(Protocol):
    """IMU samples with the true zero-velocity instants (host clock) and |phi| there: what the evaluation helpers
    need (twin.sim.model_imu.SimulatedRun is one; a recorded run with reference zeros is another)."""

    samples: Sequence[ImuSample]
    zero_times: Sequence[float]
    zero_amplitudes: Sequence[float]


def run_predictor(run: LabelledRun, estimator: RockingEstimator, predictor: ZeroVelocityPredictor,
                  samples: Iterable[ImuSample] | None = None):
    """Feed a run's samples through estimator and predictor: (estimates, events)."""
    ests, evs = [], []
    for s in (run.samples if samples is None else samples):
        e = estimator.update(s)
        if e is None:
            continue
        ests.append(e)
        ev = predictor.update(e)
        if ev is not None:
            evs.append(ev)
    return ests, evs


def run_threshold(samples: Iterable[ImuSample], config: ThresholdConfig) -> list[ZeroVelocityEvent]:
    trig = ThresholdTrigger(config)
    return [ev for ev in (trig.update(s) for s in samples) if ev is not None]


def tune_threshold(runs: Sequence[LabelledRun], thresholds: Sequence[float], *, arm: float, bias_of=None,
                   min_amplitude: float) -> tuple[float, TimingStats]:
    """The threshold with the smallest rms timing error (all zeros matched) over `runs`; bias_of(run) gives the
    bias the trigger subtracts (e.g. the rest calibration's)."""
    best = None
    for thr in thresholds:
        if thr >= arm:
            continue
        errs = []
        ok = True
        for run in runs:
            b = tuple(bias_of(run)) if bias_of else (0.0, 0.0, 0.0)
            evs = run_threshold(run.samples, ThresholdConfig(threshold=thr, arm=arm, bias=b))
            st = timing_stats(evs, run.zero_times, run.zero_amplitudes, min_amplitude)
            if st.missed or st.spurious:
                ok = False
                break
            times = np.array([e.t_zero_host for e in evs])
            for z, a in zip(run.zero_times, run.zero_amplitudes):
                if a >= min_amplitude:
                    errs.append(times[np.argmin(np.abs(times - z))] - z)
        if not ok or not errs:
            continue
        rms = float(np.sqrt(np.mean(np.square(errs))))
        if best is None or rms < best[0]:
            e = np.array(errs)
            best = (rms, thr, TimingStats(len(e), len(e), 0, 0, float(e.mean()), float(e.std(ddof=1)),
                                          float(np.abs(e).max())))
    if best is None:
        raise ValueError("no threshold caught every zero without spurious events; widen `thresholds`")
    return best[1], best[2]


__all__ = ["LabelledRun", "ThresholdConfig", "ThresholdTrigger", "TimingStats", "ZeroVelocityConfig", "ZeroVelocityEvent",
           "ZeroVelocityForecast", "ZeroVelocityPredictor", "run_predictor", "run_threshold", "timing_stats",
           "tune_threshold"]
