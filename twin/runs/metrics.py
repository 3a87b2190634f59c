"""What a run did, step by step, from its run folder alone: the observables and the per-step figures that
`rockwalk compare` sets side by side, `rockwalk calibrate` fits and a replay's summary reports.

Observables (`observables(run, source)`), one row per control period:

- source "true": the simulation's truth (a dry run's or a replay's true_* columns);
- source "est": what a live run has -- the estimator's phi, theta and psi (est_*) and the commanded apex
  (apex_cmd_*); the contact G and the disk centre then come from the model's kinematics (the run's gait: its AB
  and hee) at that apex, heading and rocking angle.

Steps (`steps(run, obs)`): a step ends at the controller's step zero (the zero_velocity events of the walk, which
also start the relocations). For each, the observable's own turning point -- the vertex of a parabola fitted to
phi over the `fit_span` (0.2 s) before the event: the free swing, before the relocation's counter-roll -- gives

    t_turn       when phi turned (s, the run's clock)
    arrival      |phi| there (rad): the amplitude the step arrived with
    amplitude    the largest |phi| of the half-swing that ends there (rad; the counter-roll's peak of the
                 previous relocation included: twin.model.gait's amplitude)
    event_lag    the event minus the turning point (s): how late the controller's zero was on this signal
    apex, contact, centre   (x, y) at t_turn, m
    delta        the relocation that followed (rad, from the event; nan for the last step)

and per step (k >= 1) the step's duration t_turn[k] - t_turn[k-1] (half a rocking period), the apex and contact
displacement vectors, and the decay arrival[k] / amplitude[k-1]: how much of the last extreme a free half-swing
kept (the damper's figure, pumping of the relocation aside).

Pure numpy (no pybullet); imports model/ only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twin.model.gait import GaitConfig
from twin.model.geometry import load_preset
from twin.model.kinematics import ConeKinematics
from twin.runs.folder import RunFolder

SOURCES = ("true", "est")


@dataclass
class Observables:
    source: str
    t: np.ndarray
    phi: np.ndarray
    theta: np.ndarray
    psi: np.ndarray
    apex: np.ndarray  # (n, 2) m
    contact: np.ndarray  # (n, 2) m
    centre: np.ndarray  # (n, 2) m
    walk: np.ndarray  # bool (n,): walking (or swinging up)
    t_release: float | None


def has_truth(run: RunFolder) -> bool:
    return "true_phi" in run.signals and len(run.signals["true_phi"]) > 0


def _gait(run: RunFolder) -> GaitConfig:
    from twin.config import from_dict

    g = dict(run.config.get("gait", {}))
    if g.get("goal") is not None:
        g["goal"] = tuple(g["goal"])
    return from_dict(GaitConfig, g, where="config.toml [gait]") if g else GaitConfig()


def _preset(run: RunFolder) -> str:
    return str(run.config.get("scene", {}).get("preset", "cad_1p04kg"))


def observables(run: RunFolder, source: str = "true") -> Observables:
    if source not in SOURCES:
        raise ValueError(f"source must be one of {SOURCES}, got {source!r}")
    s = run.signals
    t = np.asarray(s["t"], dtype=float)
    n = len(t)
    phase = s.get("phase", ["walk"] * n)
    walk = np.array([p in ("walk", "swing-up") for p in phase], dtype=bool)
    rel = run.events_of("release") or run.events_of("kick")
    t_release = float(rel[0]["t"]) if rel else (float(t[walk][0]) if walk.any() else None)
    if source == "true":
        if not has_truth(run):
            raise ValueError(f"{run.path}: no truth columns (true_*): a live run; use the estimated source")
        xy = lambda name: np.column_stack([s[f"{name}_x"], s[f"{name}_y"]])  # noqa: E731
        return Observables("true", t, s["true_phi"], s["true_theta"], s["true_psi"], xy("true_apex"),
                           xy("true_contact"), xy("true_centre"), walk, t_release)
    gait = _gait(run)
    kin = ConeKinematics(load_preset(_preset(run)).geometry, gait.ab)
    phi, theta, psi = (np.asarray(s[f"est_{k}"], dtype=float) for k in ("phi", "theta", "psi"))
    ax, ay = np.asarray(s["apex_cmd_x"], dtype=float), np.asarray(s["apex_cmd_y"], dtype=float)
    contact = np.full((n, 2), math.nan)
    centre = np.full((n, 2), math.nan)
    for i in range(n):
        if not (math.isfinite(phi[i]) and math.isfinite(psi[i]) and math.isfinite(ax[i])):
            continue
        try:
            c = kin.configuration(np.array([ax[i], ay[i], gait.hee]), float(psi[i]), float(phi[i]))
        except ValueError:
            continue
        contact[i] = c.contact[:2]
        centre[i] = c.disk_centre[:2]
    return Observables("est", t, phi, theta, psi, np.column_stack([ax, ay]), contact, centre, walk, t_release)


def step_events(run: RunFolder) -> np.ndarray:
    """The controller's step zeros (host time): the walk's zero_velocity events, in order."""
    ev = [float(e["t_zero"]) for e in run.events_of("zero_velocity") if e.get("phase", "walk") == "walk"]
    return np.array(sorted(ev))


def _at(t: np.ndarray, x: np.ndarray, tq: float):
    """x (1-D, or rows of a 2-D array) linearly interpolated at time tq."""
    if x.ndim == 1:
        return float(np.interp(tq, t, x))
    return np.array([np.interp(tq, t, x[:, j]) for j in range(x.shape[1])])


def turning_point(t: np.ndarray, phi: np.ndarray, t_event: float, span: float = 0.2) -> tuple[float, float]:
    """(time, phi) of the vertex of a parabola fitted to phi over the `span` before t_event (nan, nan: too few
    samples or no curvature)."""
    m = (t > t_event - span) & (t <= t_event) & np.isfinite(phi)
    if m.sum() < 5:
        return math.nan, math.nan
    tt = t[m] - t_event
    c = np.polyfit(tt, phi[m], 2)
    if c[0] == 0 or not math.isfinite(c[0]):
        return math.nan, math.nan
    v = -c[1] / (2 * c[0])
    if abs(v) > 2 * span:  # no turning point near: the fit says nothing
        return math.nan, math.nan
    return t_event + v, float(np.polyval(c, v))


@dataclass
class Steps:
    source: str
    t_event: np.ndarray
    t_turn: np.ndarray
    arrival: np.ndarray  # rad
    amplitude: np.ndarray  # rad
    event_lag: np.ndarray  # s
    apex: np.ndarray  # (k, 2)
    contact: np.ndarray  # (k, 2)
    centre: np.ndarray  # (k, 2)
    delta: np.ndarray  # rad
    t_release: float | None
    start_centre: np.ndarray = field(default_factory=lambda: np.full(2, math.nan))

    def __len__(self) -> int:
        return len(self.t_event)

    @property
    def duration(self) -> np.ndarray:
        """Per step k >= 1: t_turn[k] - t_turn[k-1] (s)."""
        return np.diff(self.t_turn)

    @property
    def apex_step(self) -> np.ndarray:
        return np.diff(self.apex, axis=0)

    @property
    def contact_step(self) -> np.ndarray:
        return np.diff(self.contact, axis=0)

    @property
    def decay(self) -> np.ndarray:
        """arrival[k] / amplitude[k-1] for k >= 1."""
        return self.arrival[1:] / self.amplitude[:-1]

    @property
    def displacement(self) -> np.ndarray:
        """The disk centre's displacement (x, y) from the first step zero to the last, m (an even step count
        compares turning points on the same side: the zigzag does not bias it)."""
        if len(self) < 2:
            return np.zeros(2)
        return self.centre[-1] - self.centre[0]

    def heading(self) -> np.ndarray:
        """Direction of travel over each pair of steps (k >= 2: centre[k] - centre[k-2]), rad."""
        d = self.centre[2:] - self.centre[:-2]
        return np.arctan2(d[:, 1], d[:, 0])


def steps(run: RunFolder, obs: Observables, *, fit_span: float = 0.2) -> Steps:
    ev = step_events(run)
    t, phi = obs.t, obs.phi
    tt, ar, amp = [], [], []
    for te in ev:
        tv, pv = turning_point(t, phi, te, fit_span)
        tt.append(tv)
        ar.append(abs(pv))
    tt = np.array(tt)
    # the half-swing's extreme: the largest |phi| between the previous turning point (or the release) and this one
    prev = obs.t_release if obs.t_release is not None else (t[0] if len(t) else 0.0)
    for k, tv in enumerate(tt):
        lo = prev if k == 0 else tt[k - 1]
        hi = tv if math.isfinite(tv) else ev[k]
        m = (t >= (lo if math.isfinite(lo) else ev[k] - 1.5)) & (t <= hi) & np.isfinite(phi)
        amp.append(float(np.max(np.abs(phi[m]))) if m.any() else math.nan)
    rel = {round(float(e["t_zero"]), 9): float(e["delta"]) for e in run.events_of("relocation")}
    delta = np.array([rel.get(round(float(te), 9), math.nan) for te in ev])

    def pts(x):
        return np.array([_at(t, x, v) if math.isfinite(v) else np.full(2, math.nan) for v in tt]).reshape(-1, 2)

    start_centre = _at(t, obs.centre, obs.t_release) if obs.t_release is not None and len(t) else np.full(2, math.nan)
    return Steps(obs.source, ev, tt, np.array(ar), np.array(amp), ev - tt, pts(obs.apex), pts(obs.contact),
                 pts(obs.centre), delta, obs.t_release, start_centre)


def walk_summary(run_dir: str | Path, gait: GaitConfig | None = None, source: str | None = None) -> dict:
    """The figures of a run from its folder alone (a replay's summary.json): steps, displacement, duration,
    speed, amplitude, step duration, decay, event lag; source: the truth when the run has it."""
    run = RunFolder(run_dir)
    gait = gait or _gait(run)
    src = source or ("true" if has_truth(run) else "est")
    obs = observables(run, src)
    st = steps(run, obs)
    out: dict = {"source": src, "steps": len(st)}
    d = st.displacement
    out["displacement_m"] = float(np.hypot(*d)) if len(st) >= 2 else 0.0
    out["duration_s"] = float(st.t_turn[-1] - st.t_turn[0]) if len(st) >= 2 else 0.0
    out["speed_cm_s"] = 100 * out["displacement_m"] / out["duration_s"] if out["duration_s"] > 0 else 0.0
    late = st.amplitude[3:] if len(st) > 3 else st.amplitude
    out["amplitude_deg_mean"] = math.degrees(float(np.nanmean(late))) if len(late) else math.nan
    out["amplitude_deg_sd"] = math.degrees(float(np.nanstd(late))) if len(late) else math.nan
    out["step_duration_s_mean"] = float(np.nanmean(st.duration)) if len(st) > 1 else math.nan
    out["decay_mean"] = float(np.nanmean(st.decay)) if len(st) > 1 else math.nan
    out["event_lag_ms_mean"] = 1e3 * float(np.nanmean(st.event_lag)) if len(st) else math.nan
    if len(st) >= 2 and gait.goal is None:
        travel = math.atan2(d[1], d[0])
        out["heading_error_deg"] = math.degrees((travel - gait.heading + math.pi) % (2 * math.pi) - math.pi)
    theta = obs.theta[obs.walk] if obs.walk.any() else obs.theta
    out["fell"] = bool(len(theta) and np.nanmax(np.abs(theta - np.nanmedian(theta))) > math.radians(15))
    out["stopped_because"] = "replayed"
    return out


__all__ = ["Observables", "SOURCES", "Steps", "has_truth", "observables", "step_events", "steps",
           "turning_point", "walk_summary"]
