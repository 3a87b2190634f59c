"""Two runs side by side (`rockwalk compare RUN_A RUN_B`): aligned, step by step, with the figures that say where
they differ. A is the reference ("real", measured), B the other (a dry run, a replay, a second real run).

Source. Both runs are read through the same observables (twin.runs.metrics): the simulation's truth when both
have it ("true"), otherwise what a live run has ("est": the estimator's angles, the commanded apex, the contact
and centre from the model's kinematics). `source="auto"` picks "true" when both runs have truth columns.

Alignment. t_B = t_A + offset. "clock": offset 0 (the runs share a clock: B is A's replay, or the other way
round; "auto" picks it then). "steps": the first step zeros matched (coarse), then the offset refined by cross
correlation of phi over the first steps (within +-max_lag of the coarse offset: the runs' releases and
detections differ by a few hundred ms). Steps are matched by index (the k-th step zero of each).

Timing. The step timing difference of step k is the shift that best aligns B's phi with A's in a window of
+-`window` around A's k-th turning point (normalised cross correlation on a 1 ms grid, refined by a parabola),
searched near the previous step's shift: after "steps" alignment it grows with a period difference; after
"clock" alignment it is how much later B's signal moves than A's (positive: B later). A latency that delays only the
measured signal (the IMU's) shows here when A's estimate is compared with its replay's: the replay's object
moves with A's arm, so its estimated phi is A's, minus A's extra latency. With the estimated source the
comparison ends at either run's finish event (a run's controller stops reading the IMU there: its estimate
freezes, while a replay's goes on). The event lag (the controller's step
zero minus the signal's own turning point) is each run's own figure.

Pure numpy; imports model/ (through metrics) only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin.runs.folder import RunFolder
from twin.runs.metrics import Steps, has_truth, observables, steps, walk_summary

ALIGNMENTS = ("auto", "steps", "clock")


@dataclass(frozen=True)
class CompareConfig:
    source: str = "auto"  # "auto", "true" or "est"
    align: str = "auto"  # "auto", "steps" or "clock"
    max_lag: float = 0.4  # s, the refinement of the "steps" alignment searches this far
    window: float = 0.6  # s, half-width of the per-step timing window
    step_lag: float = 0.25  # s, each step's shift is searched this far from the previous one's
    grid: float = 0.001  # s, the resampling grid of the correlations

    def __post_init__(self):
        if self.source not in ("auto", "true", "est"):
            raise ValueError(f"--source must be auto, true or est, got {self.source!r}")
        if self.align not in ALIGNMENTS:
            raise ValueError(f"--align must be one of {ALIGNMENTS}, got {self.align!r}")
        for name in ("max_lag", "window", "step_lag", "grid"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"compare {name} must be a positive number of seconds, got {v!r}")


def _same_run(a: RunFolder, b: RunFolder) -> bool:
    """One run is the other's replay (a replay's config names its source)."""
    def src(r):
        s = r.config.get("source")
        return Path(s).resolve() if isinstance(s, str) and s else None

    pa, pb = a.path.resolve(), b.path.resolve()
    return src(b) == pa or src(a) == pb or (src(a) is not None and src(a) == src(b))


def _interp(t, x, tq):
    ok = np.isfinite(x)
    if ok.sum() < 2:
        return np.full(np.shape(tq), math.nan)
    return np.interp(tq, t[ok], x[ok], left=math.nan, right=math.nan)


def best_shift(ta, xa, tb, xb, centre: float, lo: float, hi: float, search: float, grid: float) -> tuple[float, float]:
    """(shift, correlation): the shift s in [centre - search, centre + search] maximising the normalised
    correlation of xa(t) and xb(t + s) over t in [lo, hi] (a 1 ms grid, the peak refined by a parabola);
    (nan, nan) without enough data."""
    g = np.arange(lo, hi, grid)
    if len(g) < 20:
        return math.nan, math.nan
    a = _interp(ta, xa, g)
    shifts = np.arange(centre - search, centre + search + grid / 2, grid)
    best = []
    for s in shifts:
        b = _interp(tb, xb, g + s)
        m = np.isfinite(a) & np.isfinite(b)
        if m.sum() < 0.8 * len(g):
            best.append(-np.inf)
            continue
        u, v = a[m] - a[m].mean(), b[m] - b[m].mean()
        d = math.sqrt(float(u @ u) * float(v @ v))
        best.append(float(u @ v) / d if d > 0 else -np.inf)
    best = np.array(best)
    if not np.isfinite(best).any():
        return math.nan, math.nan
    i = int(np.argmax(best))
    s = float(shifts[i])
    if 0 < i < len(best) - 1 and np.isfinite(best[i - 1]) and np.isfinite(best[i + 1]):
        y0, y1, y2 = best[i - 1], best[i], best[i + 1]
        den = y0 - 2 * y1 + y2
        if den < 0:
            s += 0.5 * (y0 - y2) / den * grid
    return s, float(best[i])


def _deg(x) -> float:
    return math.degrees(float(x)) if x is not None and math.isfinite(float(x)) else math.nan


def _mean(x) -> float:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(np.mean(x)) if len(x) else math.nan


def _sd(x) -> float:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(np.std(x, ddof=1)) if len(x) > 1 else math.nan


def _run_info(run: RunFolder, st: Steps, source: str) -> dict:
    summ = walk_summary(run.path, source=source)
    rel = st.delta[np.isfinite(st.delta)]
    info = {"path": str(run.path), "kind": run.config.get("kind", ""), "steps": len(st),
            "world": run.config.get("world"), "figures": summ,
            "relocation_deg_mean": math.degrees(float(np.mean(rel))) if len(rel) else math.nan}
    return info


def _heading_drift(centre: np.ndarray) -> float:
    """Change of the direction of travel (the disk centre over each pair of steps) from the first pair to the last
    (rad)."""
    d = centre[2:] - centre[:-2]
    h = np.arctan2(d[:, 1], d[:, 0])
    h = h[np.isfinite(h)]
    if len(h) < 2:
        return math.nan
    u = np.unwrap(h)
    return float(u[-1] - u[0])


def compare_runs(path_a: str | Path, path_b: str | Path, config: CompareConfig | None = None) -> dict:
    """The metrics (module doc) as a JSON-ready dict; also the observables and steps of both runs under the
    private keys "_obs" and "_steps" (for the plots; not written)."""
    cfg = config or CompareConfig()
    a, b = RunFolder(path_a), RunFolder(path_b)
    if cfg.source == "auto":
        source = "true" if has_truth(a) and has_truth(b) else "est"
    else:
        source = cfg.source
    oa, ob = observables(a, source), observables(b, source)
    sa, sb = steps(a, oa), steps(b, ob)
    if len(sa) < 2 or len(sb) < 2:
        raise ValueError(f"{a.path if len(sa) < 2 else b.path}: fewer than 2 step zeros (zero_velocity events of "
                         "the walk): nothing to compare step by step")
    align = cfg.align
    if align == "auto":
        align = "clock" if _same_run(a, b) else "steps"
    n = min(len(sa), len(sb))
    walk_a = (oa.t >= (sa.t_turn[0] if math.isfinite(sa.t_turn[0]) else sa.t_event[0]) - 0.5) & \
             (oa.t <= sa.t_event[n - 1] + 0.5)
    if align == "clock":
        coarse = 0.0
        offset = 0.0
    else:
        coarse = float(sb.t_event[0] - sa.t_event[0])
        lo = float(sa.t_event[0] - 1.0)
        hi = float(sa.t_event[min(n - 1, 2)] + 0.3)
        offset, _ = best_shift(oa.t, oa.phi, ob.t, ob.phi, coarse, lo, hi, cfg.max_lag, cfg.grid)
        if not math.isfinite(offset):
            offset = coarse
    # the estimator stops at a run's finish (its controller no longer reads the IMU: est_* freeze), so with the
    # estimated source nothing after either run's finish is compared (A's clock)
    cut = math.inf
    if source == "est":
        for run, shift in ((a, 0.0), (b, offset)):
            fin = run.events_of("finish")
            if fin:
                cut = min(cut, float(fin[0]["t"]) - shift)
        walk_a &= oa.t <= cut
    # global lag after the alignment, over the whole compared walk
    lo_w, hi_w = float(oa.t[walk_a][0]), float(oa.t[walk_a][-1])
    lag, corr = best_shift(oa.t, oa.phi, ob.t, ob.phi, offset, lo_w, hi_w, cfg.step_lag, cfg.grid)
    if math.isfinite(lag) and abs(lag - offset) >= cfg.step_lag - 1.5 * cfg.grid:
        lag = corr = math.nan  # the best shift is the search's edge: no one lag fits the walk (periods differ)
    # per-step timing: local shifts, tracked from step to step
    timing = []
    prev = offset
    for k in range(n):
        tk = sa.t_turn[k] if math.isfinite(sa.t_turn[k]) else sa.t_event[k]
        s, _ = best_shift(oa.t, oa.phi, ob.t, ob.phi, prev, tk - cfg.window, min(tk + cfg.window, cut),
                          cfg.step_lag, cfg.grid)
        timing.append(s - offset if math.isfinite(s) else math.nan)
        if math.isfinite(s):
            prev = s
    timing = np.array(timing)
    # signal differences over A's walk, B at t + offset
    tq = oa.t[walk_a]
    dphi = oa.phi[walk_a] - _interp(ob.t, ob.phi, tq + offset)
    dth = oa.theta[walk_a] - _interp(ob.t, ob.theta, tq + offset)

    def rms(x):
        x = x[np.isfinite(x)]
        return float(np.sqrt(np.mean(x ** 2))) if len(x) else math.nan

    da, db = sa.duration[: n - 1], sb.duration[: n - 1]
    apa, apb = sa.apex_step[: n - 1], sb.apex_step[: n - 1]
    cta, ctb = sa.contact_step[: n - 1], sb.contact_step[: n - 1]
    la = np.linalg.norm(sa.centre[2:n] - sa.centre[: n - 2], axis=1) / 2 if n > 2 else np.zeros(0)
    lb = np.linalg.norm(sb.centre[2:n] - sb.centre[: n - 2], axis=1) / 2 if n > 2 else np.zeros(0)
    dec_a, dec_b = sa.decay[: n - 1], sb.decay[: n - 1]
    late = slice(3, n) if n > 4 else slice(0, n)
    disp_a = sa.centre[n - 1] - sa.centre[0]
    disp_b = sb.centre[n - 1] - sb.centre[0]
    per_step = []
    for k in range(n):
        row = {"step": k + 1, "t_a": sa.t_turn[k], "t_b": sb.t_turn[k], "timing_diff_ms": 1e3 * timing[k],
               "arrival_deg_a": _deg(sa.arrival[k]), "arrival_deg_b": _deg(sb.arrival[k]),
               "amplitude_deg_a": _deg(sa.amplitude[k]), "amplitude_deg_b": _deg(sb.amplitude[k]),
               "relocation_deg_a": _deg(sa.delta[k]), "relocation_deg_b": _deg(sb.delta[k]),
               "event_lag_ms_a": 1e3 * sa.event_lag[k], "event_lag_ms_b": 1e3 * sb.event_lag[k]}
        if k >= 1:
            j = k - 1
            row.update(duration_s_a=float(da[j]), duration_s_b=float(db[j]),
                       apex_step_mm_a=1e3 * float(np.linalg.norm(apa[j])),
                       apex_step_mm_b=1e3 * float(np.linalg.norm(apb[j])),
                       apex_step_diff_mm=1e3 * float(np.linalg.norm(apb[j] - apa[j])),
                       contact_step_mm_a=1e3 * float(np.linalg.norm(cta[j])),
                       contact_step_mm_b=1e3 * float(np.linalg.norm(ctb[j])),
                       contact_step_diff_mm=1e3 * float(np.linalg.norm(ctb[j] - cta[j])),
                       decay_a=float(dec_a[j]), decay_b=float(dec_b[j]))
        if k >= 2:
            row.update(step_length_mm_a=1e3 * float(la[k - 2]), step_length_mm_b=1e3 * float(lb[k - 2]))
        per_step.append(row)
    hd_a, hd_b = _heading_drift(sa.centre[:n]), _heading_drift(sb.centre[:n])

    def pair(name, va, vb, scale=1.0):
        return {f"{name}_a": scale * va, f"{name}_b": scale * vb, f"{name}_diff": scale * (vb - va)}

    overall = {"steps_compared": n, "phi_rms_diff_deg": math.degrees(rms(dphi)),
               "theta_rms_diff_deg": math.degrees(rms(dth)),
               "lag_ms": 1e3 * (lag - offset) if math.isfinite(lag) else math.nan, "lag_correlation": corr,
               "step_timing_diff_ms_mean": 1e3 * _mean(timing), "step_timing_diff_ms_sd": 1e3 * _sd(timing),
               "step_timing_diff_ms_last": 1e3 * float(timing[-1]) if math.isfinite(timing[-1]) else math.nan,
               "step_timing_drift_ms_per_step": (1e3 * float(np.polyfit(np.arange(n)[np.isfinite(timing)],
                                                                        timing[np.isfinite(timing)], 1)[0])
                                                 if np.isfinite(timing).sum() >= 3 else math.nan)}
    overall.update(pair("period_s", 2 * _mean(da), 2 * _mean(db)))
    overall.update(pair("step_duration_s", _mean(da), _mean(db)))
    overall.update(pair("amplitude_deg", _deg(_mean(sa.amplitude[late])), _deg(_mean(sb.amplitude[late]))))
    overall.update(pair("arrival_deg", _deg(_mean(sa.arrival[late])), _deg(_mean(sb.arrival[late]))))
    overall.update(pair("amplitude_sd_deg", _deg(_sd(sa.amplitude[late])), _deg(_sd(sb.amplitude[late]))))
    overall.update(pair("decay", _mean(dec_a), _mean(dec_b)))
    overall.update(pair("relocation_deg", _deg(_mean(sa.delta[:n])), _deg(_mean(sb.delta[:n]))))
    overall.update(pair("apex_step_mm", _mean(np.linalg.norm(apa, axis=1)), _mean(np.linalg.norm(apb, axis=1)),
                        1e3))
    overall.update(pair("contact_step_mm", _mean(np.linalg.norm(cta, axis=1)), _mean(np.linalg.norm(ctb, axis=1)),
                        1e3))
    overall["apex_step_vector_diff_mm"] = 1e3 * _mean(np.linalg.norm(apb - apa, axis=1))
    overall["contact_step_vector_diff_mm"] = 1e3 * _mean(np.linalg.norm(ctb - cta, axis=1))
    overall.update(pair("step_length_mm", _mean(la), _mean(lb), 1e3))
    overall.update(pair("heading_drift_deg", _deg(hd_a), _deg(hd_b)))
    overall.update(pair("event_lag_ms", _mean(sa.event_lag[:n]), _mean(sb.event_lag[:n]), 1e3))
    overall.update(pair("final_displacement_m", float(np.hypot(*disp_a)), float(np.hypot(*disp_b))))
    overall["final_position_diff_m"] = float(np.hypot(*(disp_b - disp_a)))
    out = {"a": _run_info(a, sa, source), "b": _run_info(b, sb, source), "source": source,
           "alignment": {"mode": align, "offset_s": offset, "coarse_offset_s": coarse},
           "overall": overall, "per_step": per_step,
           "_obs": (oa, ob), "_steps": (sa, sb)}
    return out


def jsonable(metrics: dict) -> dict:
    """The metrics without the private keys, with nan as None (JSON has no nan)."""
    def clean(v):
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items() if not str(k).startswith("_")}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        if isinstance(v, (np.floating, float)):
            f = float(v)
            return f if math.isfinite(f) else None
        if isinstance(v, np.integer):
            return int(v)
        return v

    return clean(metrics)


__all__ = ["CompareConfig", "best_shift", "compare_runs", "jsonable"]
