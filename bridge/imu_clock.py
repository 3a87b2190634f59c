"""The device-side clock of the IMU stream, seen from the host: the micros() unwrapper, the sequence-gap
tracker and two device-to-host clock estimators (the windowed minimum of t_host - t_device, and a
drift-compensated lower-envelope line). Split out of bridge.imu_protocol (which re-exports these names) so
that the line format and its checks stay one module and the clock models another. Pure Python.
"""
from __future__ import annotations

import math
from collections import deque

SEQ_MODULUS = 1 << 16  # seq is a 16-bit wrapping counter
T_US_MODULUS = 1 << 32  # micros() wraps at 2^32 us


class MicrosUnwrapper:
    """Unwraps the 32-bit micros() counter into a monotonic count of microseconds.

    A step forward of less than 2^31 us (~35.8 min) is taken as elapsed time (across a wrap if need be); a step
    backwards is taken as a device restart (the Mega resets when the port opens): the count starts again from
    the new raw value and `restarts` goes up.
    """

    def __init__(self) -> None:
        self._last: int | None = None
        self._total = 0
        self.restarts = 0
        self.wraps = 0

    def reset(self) -> None:
        self._last = None
        self._total = 0

    def update(self, t_us: int) -> int:
        if self._last is None:
            self._total = t_us
        else:
            d = (t_us - self._last) % T_US_MODULUS
            if d < T_US_MODULUS // 2:
                if t_us < self._last:
                    self.wraps += 1
                self._total += d
            else:
                self.restarts += 1
                self._total = t_us
        self._last = t_us
        return self._total


class SequenceTracker:
    """Counts samples missing between consecutive 16-bit sequence numbers.

    A gap of more than `max_gap` (default half the counter range) is taken as a device restart, not as losses.
    Gaps of 65536 samples or more (11 min of silence at 100 Hz) alias; the reader reopens long before that.
    """

    def __init__(self, max_gap: int = SEQ_MODULUS // 2) -> None:
        self.max_gap = max_gap
        self._last: int | None = None
        self.dropped = 0
        self.duplicates = 0
        self.restarts = 0

    def reset(self) -> None:
        """Forget the last seq (after a reopen: a gap across the outage is not counted as drops)."""
        self._last = None

    def update(self, seq: int) -> int:
        """Register `seq`; returns how many samples were missing just before it."""
        missing = 0
        if self._last is not None:
            d = (seq - self._last) % SEQ_MODULUS
            if d == 0:
                self.duplicates += 1
            elif d - 1 > self.max_gap:
                self.restarts += 1
            else:
                missing = d - 1
                self.dropped += missing
        self._last = seq
        return missing


class ClockOffsetEstimator:
    """Device-to-host clock offset: the minimum of (t_host - t_device) over a sliding window of device time.

    Every line reaches the host late by a transport latency that is never negative; its minimum over a few
    seconds is the latency floor, so `offset` converts device time to host time with the floor included:
    `t_host_est = t_device + offset`. Clock drift (relative rate r) biases the minimum by up to r * window:
    0.25 ms over 5 s for a 50 ppm quartz, up to 25 ms for a 0.5 % ceramic resonator (shorten the window then).
    Runs in O(1) amortised time per sample (monotonic deque).
    """

    def __init__(self, window: float = 5.0) -> None:
        if not (math.isfinite(window) and window > 0):
            raise ValueError(f"window must be a positive number of seconds, got {window!r}")
        self.window = window
        self._q: deque[tuple[float, float]] = deque()

    def reset(self) -> None:
        self._q.clear()

    @property
    def offset(self) -> float | None:
        return self._q[0][1] if self._q else None

    def update(self, t_device: float, t_host: float) -> float:
        d = t_host - t_device
        q = self._q
        while q and q[-1][1] >= d:
            q.pop()
        q.append((t_device, d))
        while q[0][0] < t_device - self.window:
            q.popleft()
        return q[0][1]

    def to_host(self, t_device: float) -> float:
        off = self.offset
        if off is None:
            raise ValueError("no clock offset yet: feed samples first")
        return t_device + off


class DriftClockEstimator:
    """Drift-compensated device-to-host clock mapping: the lower envelope of (t_device, t_host - t_device) as a line.

    Model: a line reaches the host at t_host = t_device + c + r t_device + L_min + X with X >= 0, where c is the
    clock offset, r the rate error of the device clock relative to the host's (the drift, e.g. 100 ppm for a
    crystal, up to 0.5 % for a ceramic resonator), L_min the latency floor of the fastest path and X the excess
    latency (USB/serial buffering, scheduling, bursts). So every point d = t_host - t_device lies on or above
    the floor line f(t) = c + L_min + r t, and the minimum-latency path is that line.

    Estimate: the line that lies below every point of the last `window` seconds of device time and is highest at
    the middle of their span (the linear programme of Moon, Skelly and Towsley for one-way delay, solved on the
    lower convex hull: the hull edge above the mid-point). Its slope is capped at +-`max_drift`. Why the error
    is bounded by the jitter floor, not by drift x window: the estimate h minus the true floor f is a linear
    function e(t); e(mid) >= 0 (f is a feasible line and h the highest at mid), and e(t_i) <= X_i at every
    point. With some point of small excess eps near each end of the window, |e| <= ~eps over the window,
    whatever r is. (The plain minimum, `ClockOffsetEstimator`, is off by up to r x window.)

    Points arrive in device-time order; the hull is extended in O(1) amortised per point (monotone chain); the
    window is cut and the hull rebuilt (O(n)) once the oldest point is 10 % of `window` past it, so the window
    holds between `window` and 1.1 `window` seconds of samples. A step in the
    host-minus-device offset (not drift) is absorbed within one window. A device time that goes backwards is a
    device restart: the estimator starts again (`resets` counts it).
    """

    SLACK = 0.1  # the window is cut (and the hull rebuilt) once its oldest point is 10 % past `window`

    def __init__(self, window: float = 10.0, max_drift: float = 0.01):
        if not (isinstance(window, (int, float)) and math.isfinite(window) and window > 0):
            raise ValueError(f"window must be a positive number of seconds, got {window!r}")
        if not (isinstance(max_drift, (int, float)) and math.isfinite(max_drift) and 0 <= max_drift < 1):
            raise ValueError(f"max_drift must be a relative rate in [0, 1), got {max_drift!r}")
        self.window = float(window)
        self.max_drift = float(max_drift)
        self._pts: deque[tuple[float, float]] = deque()
        self._hull: list[tuple[float, float]] = []
        self._line: tuple[float, float, float] | None = None  # (t_ref, d_ref, slope), cached until the next update
        self.resets = 0
        self.rebuilds = 0

    def reset(self) -> None:
        self._pts.clear()
        self._hull.clear()
        self._line = None

    # -- hull
    @staticmethod
    def _push(hull: list[tuple[float, float]], p: tuple[float, float]) -> None:
        if hull and p[0] == hull[-1][0]:  # same device time: only the lower point matters
            if p[1] >= hull[-1][1]:
                return
            hull.pop()
        while len(hull) >= 2:
            (ox, oy), (ax, ay) = hull[-2], hull[-1]
            if (ax - ox) * (p[1] - oy) - (ay - oy) * (p[0] - ox) <= 0.0:
                hull.pop()  # hull[-1] is on or above the chord from hull[-2] to p
            else:
                break
        hull.append(p)

    def update(self, t_device: float, t_host: float) -> None:
        """Add one sample (device time in increasing order; a step back restarts the estimator)."""
        if not (math.isfinite(t_device) and math.isfinite(t_host)):
            raise ValueError(f"t_device and t_host must be finite, got {t_device!r}, {t_host!r}")
        pts = self._pts
        if pts and t_device < pts[-1][0]:
            self.reset()
            self.resets += 1
        p = (t_device, t_host - t_device)
        pts.append(p)
        self._push(self._hull, p)
        if pts[0][0] < t_device - self.window * (1.0 + self.SLACK):
            # the oldest point (always a hull vertex) is well past the window: cut the window, rebuild the hull
            start = t_device - self.window
            while pts[0][0] < start:
                pts.popleft()
            self._hull = []
            for q in pts:
                self._push(self._hull, q)
            self.rebuilds += 1
        self._line = None

    def _fit(self) -> tuple[float, float, float]:
        if self._line is not None:
            return self._line
        hull = self._hull
        if not hull:
            raise ValueError("no clock estimate yet: feed samples first")
        t_mid = 0.5 * (self._pts[0][0] + self._pts[-1][0])
        slope = 0.0
        if len(hull) >= 2:
            # the hull edge over t_mid (hull x's are strictly increasing)
            lo, hi = 0, len(hull) - 1
            while hi - lo > 1:
                m = (lo + hi) // 2
                if hull[m][0] <= t_mid:
                    lo = m
                else:
                    hi = m
            (x0, y0), (x1, y1) = hull[lo], hull[hi]
            slope = (y1 - y0) / (x1 - x0)
        if abs(slope) > self.max_drift:
            slope = math.copysign(self.max_drift, slope)
        # the supporting line of that slope: through the vertex minimising d - slope (t - t_mid)
        d_mid = min(y - slope * (x - t_mid) for x, y in hull)
        self._line = (t_mid, d_mid, slope)
        return self._line

    # -- results
    @property
    def ready(self) -> bool:
        return bool(self._hull)

    @property
    def n(self) -> int:
        """Samples in the window."""
        return len(self._pts)

    @property
    def span(self) -> float:
        """Device time covered by the window's samples, s."""
        return self._pts[-1][0] - self._pts[0][0] if self._pts else 0.0

    @property
    def drift(self) -> float | None:
        """Relative rate of the host clock against the device clock, minus 1 (d t_host / d t_device - 1)."""
        return self._fit()[2] if self._hull else None

    @property
    def drift_ppm(self) -> float | None:
        d = self.drift
        return None if d is None else d * 1e6

    def offset_at(self, t_device: float) -> float:
        """Host minus device time over the fastest path, at device time `t_device`."""
        t_ref, d_ref, slope = self._fit()
        return d_ref + slope * (t_device - t_ref)

    @property
    def offset(self) -> float | None:
        """offset_at the newest sample's device time (None before the first sample)."""
        return self.offset_at(self._pts[-1][0]) if self._pts else None

    def device_to_host(self, t_device: float) -> float:
        """The host time at which a line stamped `t_device` would arrive over the fastest path."""
        if not math.isfinite(t_device):
            raise ValueError(f"t_device must be finite, got {t_device!r}")
        return t_device + self.offset_at(t_device)

    # the ClockOffsetEstimator name
    to_host = device_to_host


__all__ = ["ClockOffsetEstimator", "DriftClockEstimator", "MicrosUnwrapper", "SequenceTracker"]
