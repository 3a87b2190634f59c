"""Calibration: the twin's uncertain parameters fitted to a recorded run (`rockwalk calibrate RUN_DIR`).

The run's measured joint trajectory is replayed through the twin (twin.experiments.replay) with candidate values
of the parameters, and scipy.optimize's Nelder-Mead moves them until the replay's rocking angle (and tilt) match
the run's in the least-squares sense (a physics run has no gradient, and its cost is not smooth at the small
steps finite differences take: least squares' trust region collapsed on it, measured). What is compared is what a live run has -- the estimator's phi and theta (source "est": the run's own
estimator on the real IMU against the same estimator on the twin's simulated IMU) -- or the simulation's truth
when both runs have it (source "true", an emulated run's independent check).

Parameters (`PARAMS`; each a field of the world file, twin.sim.world):

    damping         losses.damping        N m s/rad   the damper about the apex-contact axis
    ab              object.ab_error       m           the caged point's real AB minus the gait's
    latency         imu.latency_extra     s           the IMU's transport latency beyond the twin's
    mass            object.mass_scale     -           the object's mass (and inertia) against the preset's
    inertia         object.inertia_scale  -           its inertia about the centre of mass, on top
    floor_friction  losses.floor_friction -           the floor's friction factor
    cage_friction   losses.cage_friction  -           the rod's friction in the cage's ring

The latency only delays the measured signal (the run's arm motion, which the replay follows, already holds the
controller's reaction to it), so it is fitted as a time shift of the replay's estimated signals -- smooth in the
parameter, where re-simulating the IMU's delivery would be a staircase in steps of the sample period -- and the
written world file then simulates it (imu.latency_extra). It is profiled out: for each replay the best shift is
found on the replay's signals (a 2 ms grid, then a bounded scalar minimisation), so the search's dimension is
the mechanical parameters' only. Residuals: the run's signal minus the replay's on the
run's rows over the walk (from the release to the last step zero), radians.

Uncertainty: the Gauss-Newton covariance s^2 (J^T J)^-1 at the optimum (J by central differences: half a scale
unit per mechanical parameter, two replays each; 0.5 ms for the latency), with s^2 the residual variance and the
sample count taken as the effective number of independent residuals (the rows over the integrated
autocorrelation time of the residual, which at a control period of 8 ms is far from white): a 1-sigma figure
for the fit's noise, not for model error the parameters cannot express.

Error before and after: `rockwalk compare`'s figures (twin.runs.compare) of the run against its replay with the
twin as it was and with the fitted world -- the rocking angle's rms difference, the step timing and the final
displacement difference -- in the fitted source, and in the truth when both runs have it.
"""
from __future__ import annotations

import dataclasses
import math
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twin.runs.compare import CompareConfig, compare_runs, jsonable
from twin.runs.folder import RunFolder
from twin.runs.metrics import has_truth, observables, steps
from twin.sim.world import WorldConfig


@dataclass(frozen=True)
class Param:
    key: str  # the world file's field
    unit: str
    scale: float  # the fit's unit step (the optimiser works in value / scale)
    lo: float
    hi: float
    start: str = "zero"  # "zero", "one" or "twin" (the run's twin's own value of the scene field `twin_field`)
    twin_field: str = ""


PARAMS: dict[str, Param] = {
    "damping": Param("losses.damping", "N m s/rad", 0.02, 0.0, 1.0, "twin", "damping"),
    "ab": Param("object.ab_error", "m", 0.01, -0.3, 0.3),
    "latency": Param("imu.latency_extra", "s", 0.005, 0.0, 0.5),
    "mass": Param("object.mass_scale", "", 0.05, 0.2, 5.0, "one"),
    "inertia": Param("object.inertia_scale", "", 0.05, 0.2, 5.0, "one"),
    "floor_friction": Param("losses.floor_friction", "", 0.1, 0.05, 5.0, "twin", "floor_friction"),
    "cage_friction": Param("losses.cage_friction", "", 0.05, 0.0, 5.0, "twin", "cage_friction"),
}
DEFAULT_PARAMS = ("damping", "ab", "latency")


@dataclass(frozen=True)
class CalibrateConfig:
    params: tuple[str, ...] = DEFAULT_PARAMS
    source: str = "auto"  # "auto" (est: what a live run has), "est" or "true"
    theta_weight: float = 1.0  # the tilt's residuals against the rocking angle's
    max_evals: int = 40  # replays at most in the search (the uncertainty adds 2 per mechanical parameter)
    seed_offset: int = 1  # the replay's simulated IMU seed = the run's + this (its noise is not the run's)
    simplex: float = 2.0  # the first simplex's size, in units of each parameter's scale
    xatol: float = 0.05  # the search stops when the simplex is this small (scale units) ...
    diff_step: float = 0.5  # the uncertainty's finite-difference step, in units of each parameter's scale
    #: True: the latency fitted as a shift of the replay's estimate (no replay per value); False: re-simulated in
    #: the replay's IMU like the mechanics (1 ms resolution: the physics step). 20 ms injected on a 4-step walk
    #: fits 20.2 +- 0.2 ms (shift). (It fitted 27.9 / 27.5 ms, 34.5 ms on 8 steps, while the replay kept its
    #: estimator in the apex-moving mode from the first relocation on -- what the controller did before main's
    #: 6b6120c -- so that it never learnt its stiffness and damping as the run's did: twin.experiments.replay)
    latency_as_shift: bool = True

    def __post_init__(self):
        unknown = [p for p in self.params if p not in PARAMS]
        if unknown or not self.params:
            raise ValueError(f"--params: unknown parameter(s) {unknown or '(none given)'}; choose from "
                             f"{', '.join(PARAMS)}")
        if len(set(self.params)) != len(self.params):
            raise ValueError(f"--params: a parameter named twice ({', '.join(self.params)})")
        if self.source not in ("auto", "est", "true"):
            raise ValueError(f"--source must be auto, est or true, got {self.source!r}")
        if not (isinstance(self.max_evals, int) and self.max_evals >= 2):
            raise ValueError(f"max_evals must be an integer >= 2, got {self.max_evals!r}")


@dataclass
class CalibrationResult:
    params: dict  # name -> {"value", "sd", "start", "unit", "key"}
    world: WorldConfig
    error_before: dict
    error_after: dict
    source: str
    evals: int
    wall_s: float
    cost_before: float
    cost_after: float
    history: list = field(default_factory=list)

    def to_json(self) -> dict:
        return jsonable({"params": self.params, "error_before": self.error_before, "error_after": self.error_after,
                         "source": self.source, "replays": self.evals, "wall_s": self.wall_s,
                         "residual_rms_deg_before": math.degrees(self.cost_before),
                         "residual_rms_deg_after": math.degrees(self.cost_after),
                         "world": self.world.to_dict()})


def _start(p: Param, twin_scene) -> float:
    if p.start == "one":
        return 1.0
    if p.start == "twin":
        return float(getattr(twin_scene, p.twin_field))
    return 0.0


def effective_count(r: np.ndarray) -> float:
    """The number of independent samples in a residual series: n / (1 + 2 sum of its autocorrelations up to the
    first that is not positive)."""
    r = np.asarray(r, dtype=float) - float(np.mean(r))
    n = len(r)
    if n < 4:
        return float(n)
    f = np.fft.rfft(r, 2 * n)
    ac = np.fft.irfft(f * np.conj(f))[:n]
    if ac[0] <= 0:
        return float(n)
    ac = ac / ac[0]
    tau = 1.0
    for k in range(1, n // 2):
        if ac[k] <= 0:
            break
        tau += 2 * ac[k]
    return max(1.0, n / tau)


class _Problem:
    """The residuals of one run against its replays."""

    def __init__(self, run_dir: Path, cfg: CalibrateConfig, work: Path):
        from twin.experiments.replay import run_gait, run_imu, run_scene

        self.run_dir = run_dir
        self.cfg = cfg
        self.work = work
        self.run = RunFolder(run_dir)
        gait = run_gait(self.run)
        self.twin_scene = run_scene(self.run, gait)
        self.seed = run_imu(self.run).seed + cfg.seed_offset
        src = cfg.source
        if src == "auto":
            src = "est"
        if src == "true" and not has_truth(self.run):
            raise ValueError(f"{run_dir}: --source true needs the truth columns (true_*): an emulated run")
        if src == "true" and "latency" in cfg.params:
            raise ValueError("--params latency needs --source est (the latency delays the measured signal only)")
        self.source = src
        obs = observables(self.run, src)
        st = steps(self.run, obs)
        if len(st) < 2:
            raise ValueError(f"{run_dir}: fewer than 2 step zeros (zero_velocity events): nothing to fit")
        t0 = obs.t_release if obs.t_release is not None else float(st.t_event[0]) - 1.5
        m = (obs.t >= t0) & (obs.t <= float(st.t_event[-1])) & np.isfinite(obs.phi) & np.isfinite(obs.theta)
        self.t = obs.t[m]
        self.phi = obs.phi[m]
        self.theta = obs.theta[m]
        self.names = list(cfg.params)
        self.spec = [PARAMS[n] for n in self.names]
        self.x0 = np.array([_start(p, self.twin_scene) for p in self.spec])
        shift = cfg.latency_as_shift
        self.lat = [i for i, p in enumerate(self.spec) if shift and p.key == "imu.latency_extra"]
        self.mech = [i for i in range(len(self.spec)) if i not in self.lat]
        self.evals = 0
        self.history: list[dict] = []
        self._cache: dict[tuple, tuple] = {}

    def world(self, values) -> WorldConfig:
        changes = {}
        for p, v in zip(self.spec, values):
            changes[p.key] = float(v)
        return WorldConfig(name="calibrated").with_(**changes)

    def _replay(self, world: WorldConfig, out: Path) -> RunFolder:
        from twin.experiments.replay import ReplayConfig, replay

        replay(self.run_dir, out, ReplayConfig(world=world, seed=self.seed, imu=self.source == "est"))
        return RunFolder(out)

    def signals(self, mech_values) -> tuple:
        """(t, phi, theta) of the replay with these mechanical values (the latency 0: it is a shift)."""
        mech_values = np.clip(np.asarray(mech_values, dtype=float), [self.spec[i].lo for i in self.mech],
                              [self.spec[i].hi for i in self.mech])
        key = tuple(np.round(mech_values, 12))
        if key not in self._cache:
            values = self.x0.copy()
            values[self.mech] = mech_values
            values[self.lat] = 0.0
            out = self.work / f"eval{self.evals:03d}"
            ob = observables(self._replay(self.world(values), out), self.source)
            self.evals += 1
            shutil.rmtree(out, ignore_errors=True)
            ok_phi, ok_th = np.isfinite(ob.phi), np.isfinite(ob.theta)
            self._cache[key] = (ob.t[ok_phi], ob.phi[ok_phi], ob.t[ok_th], ob.theta[ok_th])
        return self._cache[key]

    def residuals_at(self, sig, shift: float) -> np.ndarray:
        tp, phi, tt, th = sig
        tq = self.t - shift
        r = np.concatenate([self.phi - np.interp(tq, tp, phi), self.cfg.theta_weight * (self.theta - np.interp(tq, tt, th))])
        return np.where(np.isfinite(r), r, math.radians(30.0))  # a replay that lost the object: far off

    def best_shift(self, sig) -> float:
        """The latency (a shift of the replay's signals) that fits best, for these mechanics."""
        from scipy.optimize import minimize_scalar

        if not self.lat:
            return 0.0
        p = self.spec[self.lat[0]]
        hi = min(p.hi, 0.2)
        grid = np.arange(p.lo, hi + 1e-9, 0.002)  # coarse first: the cost has a minimum per rocking period
        costs = [float(np.sum(self.residuals_at(sig, x) ** 2)) for x in grid]
        i = int(np.argmin(costs))
        a, b = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
        if b <= a:
            return float(grid[i])
        res = minimize_scalar(lambda x: float(np.sum(self.residuals_at(sig, x) ** 2)), bounds=(a, b),
                              method="bounded", options={"xatol": 1e-5})
        return float(res.x)

    def profile(self, mech_values) -> tuple[float, np.ndarray, float]:
        """(rms, residuals, best latency) at these mechanical values."""
        sig = self.signals(mech_values)
        shift = self.best_shift(sig)
        r = self.residuals_at(sig, shift)
        rms = float(np.sqrt(np.mean(r ** 2)))
        vals = self.x0.copy()
        vals[self.mech] = mech_values
        vals[self.lat] = shift
        self.history.append({"values": dict(zip(self.names, map(float, vals))), "rms_deg": math.degrees(rms)})
        return rms, r, shift

    def full(self, values) -> np.ndarray:
        """The residuals at all the values (latency included)."""
        values = np.asarray(values, dtype=float)
        return self.residuals_at(self.signals(values[self.mech]), float(values[self.lat[0]]) if self.lat else 0.0)


def _errors(run_dir: Path, world: WorldConfig | None, seed: int, work: Path, name: str, sources) -> dict:
    from twin.experiments.replay import ReplayConfig, replay

    out = work / name
    replay(run_dir, out, ReplayConfig(world=world, seed=seed))
    res = {}
    for src in sources:
        o = jsonable(compare_runs(run_dir, out, CompareConfig(source=src, align="clock")))["overall"]
        res[src] = {k: o.get(k) for k in ("phi_rms_diff_deg", "theta_rms_diff_deg", "lag_ms",
                                          "step_timing_diff_ms_mean", "step_duration_s_diff", "amplitude_deg_diff",
                                          "final_displacement_m_diff", "final_position_diff_m")}
    shutil.rmtree(out, ignore_errors=True)
    return res


def calibrate(run_dir: str | Path, config: CalibrateConfig | None = None) -> CalibrationResult:
    """Fit the parameters (module doc) to the run folder `run_dir`."""
    cfg = config or CalibrateConfig()
    run_dir = Path(run_dir)
    wall0 = time.perf_counter()
    work = Path(tempfile.mkdtemp(prefix="rockwalk-calibrate-"))
    try:
        prob = _Problem(run_dir, cfg, work)
        scales = np.array([p.scale for p in prob.spec])
        lo = np.array([p.lo for p in prob.spec])
        hi = np.array([p.hi for p in prob.spec])
        r0 = prob.full(prob.x0)
        values = prob.x0.copy()
        if prob.mech:
            from scipy.optimize import minimize

            ms = scales[prob.mech]
            m0 = prob.x0[prob.mech]
            zb = list(zip((lo[prob.mech] - m0) / ms, (hi[prob.mech] - m0) / ms))
            k = len(prob.mech)
            # Nelder-Mead (the replay is a physics run: no gradients, and its cost is not smooth below ~1e-3 of a
            # scale), a first simplex one scale unit along each parameter
            simplex = np.vstack([np.zeros(k), np.eye(k) * cfg.simplex])
            sol = minimize(lambda z: prob.profile(m0 + ms * z)[0], np.zeros(k), method="Nelder-Mead",
                           bounds=zb, options={"initial_simplex": simplex, "xatol": cfg.xatol, "fatol": 1e-7,
                                               "maxfev": cfg.max_evals})
            values[prob.mech] = m0 + ms * np.clip(sol.x, [b[0] for b in zb], [b[1] for b in zb])
        _, r, shift = prob.profile(values[prob.mech])
        values[prob.lat] = shift
        # the Jacobian at the optimum, for the uncertainty: central differences of one scale unit x diff_step for
        # the mechanics (replays), of 0.5 ms for the latency (shifts)
        J = np.empty((len(r), len(values)))
        for i in range(len(values)):
            d = 0.0005 if i in prob.lat else cfg.diff_step * scales[i]
            up, dn = values.copy(), values.copy()
            up[i] = min(values[i] + d, hi[i])
            dn[i] = max(values[i] - d, lo[i])
            J[:, i] = (prob.full(up) - prob.full(dn)) / (up[i] - dn[i])
        n_eff = effective_count(r[: len(prob.t)]) * (len(r) / len(prob.t))
        dof = max(n_eff - len(values), 1.0)
        s2 = float(r @ r) / len(r) * n_eff / dof  # the residual variance
        # the information of n_eff independent residuals: J^T J scaled from len(r) rows down to n_eff
        jtj = J.T @ J * (n_eff / len(r))
        try:
            cov = s2 * np.linalg.inv(jtj)
            sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        except np.linalg.LinAlgError:
            sd = np.full(len(values), math.nan)
        params = {}
        for name, p, v, s in zip(prob.names, prob.spec, values, sd):
            params[name] = {"value": float(v), "sd": float(s), "start": float(_start(p, prob.twin_scene)),
                            "key": p.key, "unit": p.unit}
        world = prob.world(values)
        sources = ["est"] + (["true"] if has_truth(prob.run) else [])
        before = _errors(run_dir, None, prob.seed, work, "before", sources)
        after = _errors(run_dir, world, prob.seed, work, "after", sources)
        return CalibrationResult(params=params, world=dataclasses.replace(
            world, description=f"calibrated from {run_dir.name} ({', '.join(prob.names)})"),
            error_before=before, error_after=after, source=prob.source, evals=prob.evals + 2,
            wall_s=time.perf_counter() - wall0, cost_before=float(np.sqrt(np.mean(r0 ** 2))),
            cost_after=float(np.sqrt(np.mean(r ** 2))), history=prob.history)
    finally:
        shutil.rmtree(work, ignore_errors=True)


__all__ = ["CalibrateConfig", "CalibrationResult", "DEFAULT_PARAMS", "PARAMS", "calibrate", "effective_count"]
