"""The figures of a run (summary.json), from its signals and the controller's result.

Definitions (also in the README):
- a *step zero* is the zero-velocity instant that ends a step (the controller's event); the true turning point
  is the extreme of the true rocking angle within 0.15 s of it;
- `displacement_m`: horizontal distance the object's disk centre moved between the release (the walk's first
  turning point) and the last step zero. With an even number of steps both are turning points on the same side,
  so the zigzag does not bias it (the paper measured the object's displacement the same way, start to end);
- `duration_s`: release to the last step zero; `speed_cm_s` = displacement / duration;
- `amplitude_deg_mean` / `_sd`: the amplitude of each half-swing of the walk -- the extreme true |phi| between
  two sign changes (twin.model.gait) --, after the third (the estimator's figure beside it: `est_amplitude_deg_*`);
- `heading_error_deg`: direction of travel against the commanded heading (goal mode: the direction to the goal
  from the start); the travel is the disk centre's, between the second step zero and the last one on the same
  side (the hand's release pose is not a turning point of the steady zigzag; from 4 steps on);
- `zero_timing_ms_mean` / `_sd`: the controller's forecast zero minus the true zero of the free swing (the
  vertex of a parabola fitted to the true phi just before the forecast).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from twin.model.gait import GaitConfig
from twin.model.geometry import load_preset
from twin.model.planner import GaitPlanner, GaitSpec
from twin.runs.folder import SIGNALS, read_signals


def _nearest(t: np.ndarray, x: float) -> int:
    return int(np.clip(np.searchsorted(t, x), 0, len(t) - 1))


def true_turning_points(t: np.ndarray, phi: np.ndarray, t_zeros, window: float = 0.15):
    """(time, |phi|) of the true extreme of phi within `window` of each event time."""
    out_t, out_a = [], []
    for tz in t_zeros:
        i0, i1 = _nearest(t, tz - window), _nearest(t, tz + window)
        if i1 <= i0:
            out_t.append(math.nan)
            out_a.append(math.nan)
            continue
        seg = np.abs(phi[i0:i1 + 1])
        j = int(np.argmax(seg))
        out_t.append(float(t[i0 + j]))
        out_a.append(float(seg[j]))
    return np.array(out_t), np.array(out_a)


def side_extremes(t: np.ndarray, phi: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """The amplitude of each half-swing (twin.model.gait): the extreme |phi| between two sign changes of phi,
    for the half-swings from the release at t0 to the one holding the zero at t1 (included)."""
    m = t >= t0
    ph, tt = phi[m], t[m]
    if ph.size == 0:
        return np.zeros(0)
    s = np.signbit(ph)
    cuts = np.nonzero(s[1:] != s[:-1])[0] + 1
    out = []
    for seg, ts in zip(np.split(np.abs(ph), cuts), np.split(tt, cuts)):
        if ts[0] > t1 + 1e-9:
            break
        if ts[-1] < t1 - 1e-9 or seg is not None:
            out.append(float(np.max(seg)))
    return np.array(out)


def free_swing_timing(t: np.ndarray, phi: np.ndarray, t_zeros, span: float = 0.2) -> np.ndarray:
    """Forecast zero minus the true one, s: the true zero is the vertex of a parabola fitted to the true phi over
    the `span` before the forecast (the free swing: the relocation it triggers starts at the forecast, so the
    extreme of phi after it is the counter-roll's, not the swing's); a vertex beyond the fit's span is
    extrapolated."""
    out = []
    for tz in t_zeros:
        m = (t > tz - span) & (t <= tz)
        if m.sum() < 5:
            out.append(math.nan)
            continue
        c = np.polyfit(t[m] - tz, phi[m], 2)
        out.append(c[1] / (2 * c[0]) if c[0] != 0 else math.nan)  # tz - vertex
    return np.array(out)


def ideal_displacement(gait: GaitConfig, preset: str = "cad_1p04kg") -> float:
    plan = GaitPlanner(load_preset(preset).geometry).plan(
        GaitSpec(ab=gait.ab, hee=gait.hee, rock=gait.rock, steps=gait.steps, heading=gait.heading))
    return plan.displacement


def summarize(run_dir: str | Path, result, gait: GaitConfig, *, prediction=None, wall_s: float = math.nan,
              sim_s: float = math.nan, start_xy=(0.0, 0.0), preset: str = "cad_1p04kg",
              period: float | None = None) -> dict:
    run_dir = Path(run_dir)
    sig = read_signals(run_dir / SIGNALS)
    out: dict = {"steps": result.steps, "stopped_because": result.stopped_because, "fault": result.fault,
                 "message": result.message, "swing_up_steps": result.swing_up_steps}
    t = sig.get("t", np.zeros(0))
    zeros = [r["t_zero"] for r in result.relocations]
    step_zero_times = list(result.step_zero_times) if hasattr(result, "step_zero_times") else []
    if not step_zero_times:
        step_zero_times = zeros
    has_truth = "true_phi" in sig and len(t) > 0
    t_rel = result.t_release
    out["duration_s"] = (step_zero_times[-1] - t_rel) if (step_zero_times and t_rel is not None) else 0.0
    if has_truth and t_rel is not None and step_zero_times:
        cx, cy = sig["true_centre_x"], sig["true_centre_y"]
        i0, i1 = _nearest(t, t_rel), _nearest(t, step_zero_times[-1])
        d = np.array([cx[i1] - cx[i0], cy[i1] - cy[i0]])
        out["displacement_m"] = float(np.hypot(*d))
        travel = math.atan2(d[1], d[0])
        if len(step_zero_times) >= 4:
            # the direction of travel between two turning points on the same side after the first relocation (the
            # release pose differs from the gait's: the hand's start is not a turning point of the steady zigzag)
            j0 = 1
            j1 = len(step_zero_times) - 1 - ((len(step_zero_times) - 1 - j0) % 2)
            k0, k1 = _nearest(t, step_zero_times[j0]), _nearest(t, step_zero_times[j1])
            travel = math.atan2(cy[k1] - cy[k0], cx[k1] - cx[k0])
        want = gait.heading if gait.goal is None else math.atan2(gait.goal[1] - start_xy[1], gait.goal[0] - start_xy[0])
        out["heading_error_deg"] = math.degrees((travel - want + math.pi) % (2 * math.pi) - math.pi)
        t_walk_end = step_zero_times[-1]
        amps = side_extremes(t, sig["true_phi"], t_rel, t_walk_end)
        late = amps[3:] if len(amps) > 3 else amps
        out["amplitude_deg_mean"] = math.degrees(float(np.nanmean(late))) if len(late) else math.nan
        out["amplitude_deg_sd"] = math.degrees(float(np.nanstd(late))) if len(late) else math.nan
        out["amplitudes_deg"] = [round(math.degrees(a), 3) for a in amps]
        err = free_swing_timing(t, sig["true_phi"], step_zero_times)
        err = err[np.isfinite(err)]
        out["zero_timing_ms_mean"] = 1e3 * float(np.mean(err)) if len(err) else math.nan
        out["zero_timing_ms_sd"] = 1e3 * float(np.std(err, ddof=1)) if len(err) > 1 else math.nan
        theta = sig["true_theta"]
        walk = (t >= t_rel) & (t <= (result.t_end if result.t_end is not None else t[-1]))
        eq = float(np.median(theta[walk])) if walk.any() else math.nan
        out["fell"] = bool(result.stopped_because == "fall" or (walk.any() and np.max(np.abs(theta[walk] - eq))
                                                                > math.radians(15)))
        cxs = np.array([cx[_nearest(t, z)] for z in [t_rel] + step_zero_times])
        cys = np.array([cy[_nearest(t, z)] for z in [t_rel] + step_zero_times])
        pair = np.hypot(cxs[2:] - cxs[:-2], cys[2:] - cys[:-2]) / 2 if len(cxs) > 2 else np.zeros(0)
        out["step_length_mm"] = [round(1e3 * float(v), 2) for v in pair]
        if gait.goal is not None:
            out["goal_miss_m"] = float(math.hypot(gait.goal[0] - sig["true_apex_x"][i1],
                                                  gait.goal[1] - sig["true_apex_y"][i1]))
    else:
        out.update(displacement_m=0.0, heading_error_deg=math.nan, amplitude_deg_mean=math.nan,
                   amplitude_deg_sd=math.nan, fell=result.stopped_because == "fall")
    amps = np.array(result.amplitudes)
    late = amps[3:] if len(amps) > 3 else amps
    out["est_amplitude_deg_mean"] = math.degrees(float(np.mean(late))) if len(late) else math.nan
    out["est_amplitude_deg_sd"] = math.degrees(float(np.std(late))) if len(late) else math.nan
    out["speed_cm_s"] = 100 * out["displacement_m"] / out["duration_s"] if out["duration_s"] > 0 else 0.0
    out["ideal_displacement_m"] = ideal_displacement(gait, preset)
    if prediction is not None:
        out.update(prediction.summary())
        out.pop("stopped_because", None) if False else None
        out["stopped_because"] = result.stopped_because
    else:
        out["predicted_displacement_m"] = math.nan
    cost = np.array(result.cost_per_period_s)
    if len(cost):
        out["controller_cost_ms_mean"] = 1e3 * float(np.mean(cost))
        out["controller_cost_ms_p99"] = 1e3 * float(np.percentile(cost, 99))
    if getattr(result, "estimator_stats", None) is not None:
        out["estimator"] = dict(vars(result.estimator_stats))
    out["wall_s"] = wall_s
    out["sim_s"] = sim_s
    out["real_time_factor"] = sim_s / wall_s if wall_s and wall_s > 0 else math.nan
    return out


__all__ = ["ideal_displacement", "summarize", "true_turning_points"]
