"""The fastest robust gait: Optuna over gait parameters, the twin as the judge, the model as a first stage.

Objective. A trial is a gait (the base gait with the trial's parameters); it is dry-run in the twin under every
perturbation case (bridge.sweep.design's keys: IMU noise seed, damper, AB, mass properties, IMU timing). A case
is *good* if it walked all its steps without falling and held the commanded amplitude (bridge.sweep.store.good);
the trial's value is a low quantile (`quantile`, 0 = the worst case) of the cases' speeds, a bad case counting
0 cm/s, and its constraint is the number of bad cases (feasible = 0; Optuna's TPE prefers feasible trials).

Stages. (1) optional screen: `screen` gaits drawn by a TPE study over the model's prediction
(twin.model.prediction: the 3D model walked by the same rule, no estimator, no speed caps: the relocation's
peak apex speed is checked against the tool cap instead, `predict_point`), a few seconds a gait; the amplitude
error, its spread and the cap are the study's constraints; its best `seeds` (predicted to hold the amplitude
within the cap) are queued first in the twin study. The model is optimistic away from the default gait
(docs/sweep.md: at 28 deg it predicts 4.3 cm/s, the twin falls in its first steps), so the twin decides. (2) the twin study:
`budget` dry runs in all (trials x cases), a batch of trials at a time on the Dask cluster. (3) confirmation:
the best feasible gait walks `confirm_steps` steps under fresh cases (IMU seeds and draws not used in the
optimisation), and is written as a gait TOML (`best.toml`) that `rockwalk sim --gait` takes.

Resume. Every twin run is a row of OUT/results.csv (bridge.sweep.store, a folder per stage), every screen
result a line of OUT/screen.jsonl: run again with the same settings and folder, the study is rebuilt from them
(Optuna's add_trial) and carries on where it stopped.
"""
from __future__ import annotations

import dataclasses
import json
import math
import random
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bridge.sweep.design import NEUTRAL_CASE, RunSpec, apply_params, check_case
from bridge.sweep.store import FINAL, ResultStore, good

#: the search space at the Table I row 1 geometry (AB fixed at the gait's 1.35 m): amplitude and apex height
#: free, the move and the regulator's gains. Radians, metres, seconds.
DEFAULT_SPACE: dict[str, Any] = {
    "rock": {"lo": math.radians(14.0), "hi": math.radians(32.0)},
    "hee": {"lo": 1.15, "hi": 1.30},
    "move.duration": {"lo": 0.4, "hi": 1.2},
    "move.timing": {"lo": 0.0, "hi": 0.3},
    "regulator.deadbeat": {"lo": 0.2, "hi": 1.0},
    "regulator.integral": {"lo": 0.0, "hi": 0.8},
    "regulator.delta_max": {"lo": math.radians(20.0), "hi": math.radians(35.0)},
}
#: the perturbations the optimiser draws its cases from (bridge.sweep.design keys): the damper +-25 %, the rod
#: slid 2 cm either way in the cage, mass +-10 %, inertia +-10 %, the centre of mass 2 cm along the rod, IMU
#: polls late by up to 3 ms and 0-3 ms more transport latency
DEFAULT_PERTURBATIONS: dict[str, Any] = {
    "damping_scale": {"lo": 0.75, "hi": 1.25},
    "ab_offset": {"lo": -0.02, "hi": 0.02},
    "mass_scale": {"lo": 0.9, "hi": 1.1},
    "inertia_scale": {"lo": 0.9, "hi": 1.1},
    "com_shift": {"lo": -0.02, "hi": 0.02},
    "imu_read_jitter": {"lo": 0.0, "hi": 0.003},
    "imu_latency": {"lo": 0.0, "hi": 0.003},
}


def draw_cases(n: int, seed: int, first_imu_seed: int, perturbations: dict | None = None) -> list[dict]:
    """n perturbation cases: uniform draws (random.Random(seed)) of each perturbation, IMU noise seeds
    first_imu_seed, first_imu_seed + 1, ...; the first case is the nominal world (with its own IMU seed)."""
    rng = random.Random(seed)
    p = perturbations or DEFAULT_PERTURBATIONS
    out = []
    for i in range(n):
        c = dict(NEUTRAL_CASE, seed=first_imu_seed + i)
        if i > 0:
            for k, r in p.items():
                c[k] = rng.uniform(float(r["lo"]), float(r["hi"]))
        check_case(c)
        out.append(c)
    return out


@dataclass(frozen=True)
class OptimiseConfig:
    gait: Any  # the base GaitConfig
    space: dict = field(default_factory=lambda: dict(DEFAULT_SPACE))
    cases: tuple = ()  # perturbation cases of the optimisation
    confirm_cases: tuple = ()  # fresh ones for the confirmation
    steps: int = 16  # steps of each optimisation run
    confirm_steps: int = 40
    budget: int = 60  # twin runs of the study (trials x cases)
    screen: int = 0  # model predictions of the first stage (0: none)
    screen_seeds: int = 4  # of which the best this many are queued in the twin study
    screen_steps: int = 14  # steps each prediction walks
    quantile: float = 0.0  # of the cases' speeds (0: the worst)
    seed: int = 0
    timeout: float = 900.0
    retries: int = 1
    amplitude_tolerance: float = math.radians(1.0)


def _distributions(space: dict):
    import optuna

    out = {}
    for name, spec in space.items():
        if isinstance(spec, dict) and set(spec) == {"lo", "hi"}:
            out[name] = optuna.distributions.FloatDistribution(float(spec["lo"]), float(spec["hi"]))
        elif isinstance(spec, list) and spec:
            out[name] = optuna.distributions.CategoricalDistribution(spec)
        else:
            raise ValueError(f"search space {name!r}: a {{lo, hi}} range or a list of choices, got {spec!r}")
    return out


def check_space(gait, space: dict) -> None:
    """Every corner of the space is a valid gait (apply_params raises naming the parameter)."""
    dists = _distributions(space)
    lo = {n: (d.low if hasattr(d, "low") else d.choices[0]) for n, d in dists.items()}
    hi = {n: (d.high if hasattr(d, "high") else d.choices[-1]) for n, d in dists.items()}
    for corner in (lo, hi):
        apply_params(gait, corner)


def trial_gait(base, params: dict, steps: int):
    gait, scene, rate = apply_params(base, params)
    return gait.with_(steps=steps), scene, rate


def violation(row: dict, rock: float, steps: int, tol: float) -> float:
    """How far a run is from good (bridge.sweep.store.good), 0 if it is good, > 0 if not: the amplitude's mean
    error and spread beyond the tolerance (deg), 10 for a fall, 10 x the share of the steps not walked, 10 for a
    run that failed or hung. The optimiser's constraint (the sum over its cases): it tells the sampler how near
    an infeasible trial came, not only that it failed."""
    if good(row):
        return 0.0
    if row.get("status") != "ok":
        return 30.0
    v = 0.0
    m, sd = row.get("amplitude_deg_mean"), row.get("amplitude_deg_sd")
    tol_deg = math.degrees(tol)
    v += max(0.0, abs(m - math.degrees(rock)) - tol_deg) if m is not None and math.isfinite(m) else 10.0
    v += max(0.0, sd - tol_deg) if sd is not None and math.isfinite(sd) else 10.0
    v += 10.0 if row.get("fell") is not False else 0.0
    v += 10.0 * max(0.0, 1.0 - float(row.get("steps") or 0) / max(steps, 1))
    return max(v, 1e-3)


def robust_value(rows: list[dict], quantile: float) -> tuple[float, int]:
    """(value, number of bad cases): the quantile of the speeds, a bad case counting 0 cm/s."""
    speeds = [float(r["speed_cm_s"]) if good(r) else 0.0 for r in rows]
    bad = sum(not good(r) for r in rows)
    return (float(np.quantile(speeds, quantile)) if speeds else 0.0), bad


# ---- stage 1: the model ------------------------------------------------------------------------------------
#: the share of the tool speed cap a screened gait's relocation may take at its peak (what the controller plans
#: moves for: twin.control's speed margin); beyond it the twin's controller would stretch the move (slower steps
#: than the model, which knows no caps, predicts)
SCREEN_CAP_SHARE = 0.85


def predict_point(args: tuple) -> dict:
    """A Dask task: the model's prediction of a gait (dict) on the nominal object: predicted speed and
    amplitude, and the relocation's peak apex speed (minimum jerk: 1.875 x its arc rho * Delta / duration, the
    steady gait's Delta and arrival) against SCREEN_CAP_SHARE of the gait's tool speed cap. `ok`: all steps
    walked, the amplitude held within `tol` and the move within the cap."""
    gait_dict, preset, damping, max_steps, tol = args
    from twin.config import from_dict
    from twin.model.gait import GaitConfig
    from twin.model.prediction import model_for, predict

    gd = {k: v for k, v in gait_dict.items() if not (k == "goal" and v is None)}
    gait = from_dict(GaitConfig, gd, where="gait")
    try:
        p = predict(gait, preset=preset, damping=damping, max_steps=max_steps)
    except (ValueError, ArithmeticError) as e:
        return {"ok": False, "message": str(e)[:200], "speed_cm_s": 0.0}
    s = p.summary()
    m, sd = s["predicted_amplitude_deg_mean"], s["predicted_amplitude_deg_sd"]
    held = (math.isfinite(m) and abs(m - math.degrees(gait.rock)) <= math.degrees(tol)
            and sd <= math.degrees(tol))
    sm = s["step_map"]
    rho = model_for(gait, preset, damping).kin.rho(sm["arrival_rad"], gait.hee)
    peak = 1.875 * rho * abs(sm["delta_rad"]) / gait.move.duration
    within = peak <= SCREEN_CAP_SHARE * gait.tcp_speed_max
    ok = held and within and s["stopped_because"] == "steps"
    message = "" if within else f"move peak {peak:.2f} m/s over {SCREEN_CAP_SHARE:g} x the {gait.tcp_speed_max:g} m/s cap"
    return {"ok": bool(ok), "speed_cm_s": s["predicted_speed_cm_s"], "amplitude_deg_mean": m,
            "amplitude_deg_sd": sd, "stopped_because": s["stopped_because"], "peak_apex_speed": peak,
            "cap": SCREEN_CAP_SHARE * gait.tcp_speed_max, "message": message}


def screen_constraints(r: dict, rock: float, tol: float) -> dict[str, float]:
    """A screened gait's constraints (feasible: each <= 0): the amplitude's mean error and spread beyond the
    tolerance (deg), the move's peak over its share of the cap (m/s), the walk stopped early (1)."""
    if "peak_apex_speed" not in r:
        return {"amplitude": 1.0, "spread": 1.0, "cap": 1.0, "stopped": 1.0}
    m, sd = r["amplitude_deg_mean"], r["amplitude_deg_sd"]
    err = abs(m - math.degrees(rock)) - math.degrees(tol) if math.isfinite(m) else 90.0
    spread = sd - math.degrees(tol) if math.isfinite(sd) else 90.0
    cap = r["peak_apex_speed"] - r["cap"]
    return {"amplitude": float(err), "spread": float(spread), "cap": float(cap),
            "stopped": 0.0 if r["stopped_because"] == "steps" else 1.0}


# ---- the optimiser --------------------------------------------------------------------------------------
class Optimiser:
    def __init__(self, cfg: OptimiseConfig, out: str | Path, engine, *, progress: bool = True, log=print):
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        self.cfg, self.out, self.engine, self.progress, self.log = cfg, Path(out), engine, progress, log
        self.dists = _distributions(cfg.space)
        self.names = list(cfg.space)
        self.out.mkdir(exist_ok=True)
        from twin.sim.scene_config import SceneConfig

        self.damping = SceneConfig().damping
        self.preset = SceneConfig().preset
        manifest = {"kind": "optimise", "gait": dataclasses.asdict(cfg.gait), "space": cfg.space,
                    "cases": list(cfg.cases), "steps": cfg.steps, "quantile": cfg.quantile, "seed": cfg.seed,
                    "amplitude_tolerance": cfg.amplitude_tolerance}
        self.store = ResultStore(self.out / "twin", manifest, [], self.names, fixed=False)

    # stage 1
    def screen(self) -> list[dict]:
        """The model's screen (resumed from screen.jsonl); the params of the best `screen_seeds` that held."""
        import optuna

        cfg = self.cfg
        path = self.out / "screen.jsonl"
        done = [json.loads(ln) for ln in path.read_text().splitlines() if ln.strip()] if path.exists() else []
        sampler = optuna.samplers.TPESampler(seed=cfg.seed, n_startup_trials=min(10, max(1, cfg.screen // 3)))
        study = optuna.create_study(direction="maximize", sampler=sampler)
        for d in done:
            study.add_trial(optuna.trial.create_trial(params=d["params"], distributions=self.dists,
                                                      value=d["speed_cm_s"], constraints=d["constraints"]))
        batch = max(1, 2 * self.engine.workers)
        bar = None
        if self.progress and len(done) < cfg.screen:
            import sys

            from tqdm import tqdm

            bar = tqdm(total=cfg.screen, initial=len(done), unit="gait", desc="model screen", file=sys.stderr)
        with open(path, "a") as fh:
            while len(done) < cfg.screen:
                trials = [study.ask(self.dists) for _ in range(min(batch, cfg.screen - len(done)))]
                items = []
                for t in trials:
                    gait, _, _ = trial_gait(cfg.gait, t.params, cfg.screen_steps)
                    items.append((dataclasses.asdict(gait), self.preset, self.damping, cfg.screen_steps,
                                  cfg.amplitude_tolerance))
                for t, r in zip(trials, self.engine.map(predict_point, items)):
                    value = r["speed_cm_s"] if r["ok"] else 0.0
                    cons = screen_constraints(r, t.params.get("rock", cfg.gait.rock), cfg.amplitude_tolerance)
                    for name, c in cons.items():  # feasible: <= 0; TPE learns where the infeasible gaits are
                        t.set_constraint(name, c)
                    study.tell(t, r["speed_cm_s"] if math.isfinite(r["speed_cm_s"]) else 0.0)
                    d = {"params": t.params, "value": value, "constraints": cons, **r}
                    done.append(d)
                    fh.write(json.dumps(d) + "\n")
                    fh.flush()
                    if bar is not None:
                        bar.update(1)
                        bar.set_postfix_str(f"best predicted {max(x['value'] for x in done):.2f} cm/s")
        if bar is not None:
            bar.close()
        held = sorted((d for d in done if d["ok"]), key=lambda d: -d["value"])
        return [d["params"] for d in held[:cfg.screen_seeds]]

    # stage 2
    def _specs(self, number: int, params: dict, steps: int, cases, prefix: str = "t") -> list[RunSpec]:
        gait, scene, rate = trial_gait(self.cfg.gait, params, steps)
        gd = dataclasses.asdict(gait)
        return [RunSpec(run_id=f"{prefix}{number:04d}-c{j:02d}", point=number, case=j, params=dict(params),
                        case_values=dict(c), gait=gd, scene=scene, rate=rate, predict=True,
                        amplitude_tolerance=self.cfg.amplitude_tolerance) for j, c in enumerate(cases)]

    def _trials_from_rows(self) -> dict[int, dict]:
        by: dict[int, list[dict]] = {}
        for r in self.store.rows.values():
            by.setdefault(int(r["point"]), []).append(r)
        out = {}
        for n, rs in by.items():
            if len(rs) < len(self.cfg.cases):
                continue  # interrupted trial: redone
            params = {k[6:]: v for k, v in rs[0].items() if k.startswith("param.")}
            value, bad = robust_value(rs, self.cfg.quantile)
            out[n] = {"params": params, "value": value, "bad": bad, "rows": rs, "violation": self._violation(params, rs)}
        return out

    def study(self, seeds: list[dict]) -> dict:
        import optuna

        cfg = self.cfg
        k = len(cfg.cases)
        n_trials = max(1, cfg.budget // k)
        sampler = optuna.samplers.TPESampler(seed=cfg.seed + 1, n_startup_trials=max(2, min(8, n_trials // 3)))
        study = optuna.create_study(direction="maximize", sampler=sampler)
        trials = self._retry_failed(self._trials_from_rows())
        for n in sorted(trials):
            t = trials[n]
            params = {name: t["params"][name] for name in self.names}
            study.add_trial(optuna.trial.create_trial(params=params, distributions=self.dists, value=t["value"],
                                                      user_attrs={"bad": t["bad"], "number": n},
                                                      constraints={"violation": t["violation"]}))
        done_params = [t["params"] for t in trials.values()]
        for p in seeds:
            if not any(all(abs(float(p[n]) - float(d[n])) < 1e-12 if isinstance(p[n], float) else p[n] == d[n]
                           for n in self.names) for d in done_params):
                study.enqueue_trial(p)
        batch = max(1, math.ceil(2 * self.engine.workers / k))
        number = max(trials, default=-1) + 1
        while len(trials) < n_trials:
            asked = [study.ask(self.dists) for _ in range(min(batch, n_trials - len(trials)))]
            run_specs, numbers = [], []
            for t in asked:
                numbers.append(number)
                run_specs += self._specs(number, t.params, cfg.steps, cfg.cases)
                number += 1
            # an interrupted trial's rows (fewer than k) would collide: forget them
            for s in run_specs:
                self.store.rows.pop(s.run_id, None)
            self.store.register(run_specs)
            self.engine.run_all(self.store, run_specs, timeout=cfg.timeout, retries=cfg.retries,
                                progress=self.progress, desc=f"twin trials {len(trials)}+{len(asked)}/{n_trials}")
            for t, n in zip(asked, numbers):
                rs = [self.store.rows[s.run_id] for s in run_specs if s.point == n]
                value, bad = robust_value(rs, cfg.quantile)
                t.set_user_attr("bad", bad)
                viol = self._violation(t.params, rs)
                t.set_constraint("violation", viol)  # feasible: <= 0 (TPE samples near feasible trials)
                t.set_user_attr("number", n)
                study.tell(t, value)
                trials[n] = {"params": t.params, "value": value, "bad": bad, "rows": rs, "violation": viol}
                self.log(f"trial {n}: {value:.2f} cm/s robust, {bad} bad case(s) of {k}: "
                         + ", ".join(f"{p} = {v:.4g}" for p, v in t.params.items()))
        return trials

    def _retry_failed(self, trials: dict[int, dict]) -> dict[int, dict]:
        """A resumed study's trials whose cases failed or hung (after their retries, in an earlier session): those
        cases run again (ResultStore numbers their attempts on), so a crash is not taken for the gait's result."""
        cfg = self.cfg
        redo = []
        for n, t in sorted(trials.items()):
            bad = {r["run_id"] for r in t["rows"] if r["status"] not in FINAL}
            if bad:
                redo += [s for s in self._specs(n, t["params"], cfg.steps, cfg.cases) if s.run_id in bad]
        if not redo:
            return trials
        self.log(f"retrying {len(redo)} failed or hung twin run(s) of earlier sessions")
        self.store.register(redo)
        self.engine.run_all(self.store, redo, timeout=cfg.timeout, retries=cfg.retries, progress=self.progress,
                            desc="retries")
        return self._trials_from_rows()

    def _violation(self, params: dict, rows: list[dict]) -> float:
        rock = float(params.get("rock", self.cfg.gait.rock))
        return float(sum(violation(r, rock, self.cfg.steps, self.cfg.amplitude_tolerance) for r in rows))

    def best(self, trials: dict[int, dict]) -> dict | None:
        feasible = [t for t in trials.values() if t["bad"] == 0]
        return max(feasible, key=lambda t: t["value"], default=None)

    # stage 3
    def confirm(self, params: dict) -> list[dict]:
        cfg = self.cfg
        run_specs = self._specs(0, params, cfg.confirm_steps, cfg.confirm_cases, prefix="confirm")
        manifest = {"kind": "confirm", "params": params, "steps": cfg.confirm_steps}
        store = ResultStore(self.out / "confirm", manifest, run_specs, self.names)
        try:
            todo = store.pending()
            if todo:
                self.engine.run_all(store, todo, timeout=cfg.timeout, retries=cfg.retries, progress=self.progress,
                                    desc="confirmation")
            return [store.rows[s.run_id] for s in run_specs]
        finally:
            store.close()

    def close(self) -> None:
        self.store.close()


__all__ = ["DEFAULT_PERTURBATIONS", "DEFAULT_SPACE", "OptimiseConfig", "Optimiser", "check_space", "draw_cases",
           "predict_point", "robust_value", "trial_gait", "violation"]
