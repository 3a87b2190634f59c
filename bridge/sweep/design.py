"""The sweep file and its runs.

A sweep file (TOML; SI units and radians, like every configuration file of the project):

    [sweep]
    gait = "default"        # the base gait: a shipped name or a gait TOML (a relative path: from this file)
    design = "grid"         # "grid": every combination of [parameters]; "random": `samples` points drawn
    samples = 20            #   uniformly ({lo, hi} ranges) or from lists of choices, with `seed`
    seed = 0
    steps = 16              # optional: override the gait's steps
    predict = false         # the model's prediction beside each run (5-10 s more a run)
    timeout = 900.0         # s of wall time before a run counts as hung (killed, then retried)
    retries = 2             # further attempts of a failed or hung run
    amplitude_tolerance = 0.017453292519943295   # rad: "held" = |mean - commanded| and sd both within it
    start_xy = [-0.8, -0.15]  # optional: A' at the start (world, m; default: the dry run's, `rockwalk sim`'s)

    [parameters]            # dotted names: gait fields (rock, hee, move.timing, regulator.deadbeat, ...),
    rock = [0.2443, 0.30]   # "scene.<field>" for the nominal scene (SceneConfig), "rate" (125 / 500)
    "move.timing" = [0.0, 0.15]

    [perturbations]         # optional: every point runs under every case (the nominal world if none)
    mode = "grid"           # "grid": every combination of the lists below; "random": `count` cases drawn
    seed = [0, 1]           #   from {lo, hi} ranges / lists with `draw_seed`
    damping_scale = [0.8, 1.2]

Perturbation keys (bridge.sweep.perturbation.Perturbation and the simulated IMU): `seed` (the IMU's noise seed),
`damping_scale`, `ab_offset` (m), `mass_scale`, `inertia_scale`, `com_shift` (m), `imu_read_jitter` (s: each
IMU poll late by up to this, so the zero-velocity events jitter), `imu_latency` (s added to the IMU's transport
latency).

A run is a (point, case) pair; its id `pPPPP-cCC` and a digest of everything it runs with (the gait, scene and
case) let an interrupted sweep resume from its folder and refuse a folder holding a different sweep.
"""
from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import random
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from twin.config import read_toml
from twin.model.gait import GaitConfig, load_gait
from twin.sim.scene_config import SceneConfig

PERTURBATION_KEYS = ("seed", "damping_scale", "ab_offset", "mass_scale", "inertia_scale", "com_shift",
                     "imu_read_jitter", "imu_latency")
NEUTRAL_CASE = {"seed": 0, "damping_scale": 1.0, "ab_offset": 0.0, "mass_scale": 1.0, "inertia_scale": 1.0,
                "com_shift": 0.0, "imu_read_jitter": 0.0, "imu_latency": 0.0}
DESIGNS = ("grid", "random")
SWEEP_KEYS = {"gait", "design", "samples", "seed", "steps", "predict", "timeout", "retries", "amplitude_tolerance",
              "keep_runs", "start_xy"}


@dataclass(frozen=True)
class SweepConfig:
    base_gait: GaitConfig
    gait_source: str
    design: str
    parameters: dict[str, Any]
    samples: int
    seed: int
    perturbations: dict[str, Any]
    steps: int | None = None
    predict: bool = False
    timeout: float = 900.0
    retries: int = 2
    amplitude_tolerance: float = math.radians(1.0)
    keep_runs: bool = False
    start_xy: tuple[float, float] | None = None
    raw: dict = field(default_factory=dict)  # the file's tables, as read (kept in the output folder)


@dataclass(frozen=True)
class RunSpec:
    """One dry run of a sweep: everything a worker needs, JSON-able (sent to other machines)."""

    run_id: str
    point: int
    case: int
    params: dict  # the point's values, by dotted name
    case_values: dict  # the perturbation case (PERTURBATION_KEYS)
    gait: dict  # the full gait (dataclasses.asdict(GaitConfig))
    scene: dict  # changes to the nominal SceneConfig
    rate: int = 125
    predict: bool = False
    amplitude_tolerance: float = math.radians(1.0)
    start_xy: list | None = None  # A' at the start (world, m); None: the dry run's default

    @property
    def digest(self) -> str:
        body = {k: v for k, v in dataclasses.asdict(self).items() if k not in ("run_id", "point", "case")}
        if body.get("start_xy") is None:
            body.pop("start_xy")  # (the digests of runs made before the field existed stay the same)
        if isinstance(body.get("gait"), dict) and body["gait"].get("start_xy", 0) is None:
            body["gait"] = {k: v for k, v in body["gait"].items() if k != "start_xy"}  # (GaitConfig.start_xy, too)
        return hashlib.sha1(json.dumps(body, sort_keys=True, default=str).encode()).hexdigest()[:12]

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "RunSpec":
        return cls(**d)


# ---- parameters ------------------------------------------------------------------------------------------------
def _set_path(obj, path: list[str], value, where: str):
    name = path[0]
    fields = {f.name: f for f in dataclasses.fields(obj)}
    if name not in fields:
        raise ValueError(f"{where}: {type(obj).__name__} has no field {name!r} (fields: {', '.join(sorted(fields))})")
    if len(path) > 1:
        inner = getattr(obj, name)
        if not dataclasses.is_dataclass(inner):
            raise ValueError(f"{where}: {name!r} is not a table")
        return dataclasses.replace(obj, **{name: _set_path(inner, path[1:], value, where)})
    current = getattr(obj, name)
    if isinstance(current, float) and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if isinstance(current, tuple) and isinstance(value, list):
        value = tuple(value)
    return dataclasses.replace(obj, **{name: value})


def apply_params(gait: GaitConfig, params: dict) -> tuple[GaitConfig, dict, int]:
    """(gait with the gait parameters set, the scene changes, the rate) for a point's values; a bad name or
    value is a ValueError naming the parameter."""
    scene: dict = {}
    rate = 125
    for key, value in params.items():
        where = f"parameter {key!r}"
        if key == "rate":
            if value not in (125, 500):
                raise ValueError(f"{where}: 125 or 500 Hz, got {value!r}")
            rate = int(value)
        elif key.startswith("scene."):
            name = key.split(".", 1)[1]
            names = {f.name for f in dataclasses.fields(SceneConfig)}
            if name not in names:
                raise ValueError(f"{where}: SceneConfig has no field {name!r}")
            scene[name] = value
        else:
            gait = _set_path(gait, key.split("."), value, where)
    if scene:
        dataclasses.replace(SceneConfig(), **scene)  # validate now, not on a worker
    return gait, scene, rate


def _is_range(v) -> bool:
    return isinstance(v, dict) and set(v) == {"lo", "hi"}


def _draw(rng: random.Random, spec, where: str):
    if _is_range(spec):
        lo, hi = spec["lo"], spec["hi"]
        if isinstance(lo, int) and isinstance(hi, int) and not isinstance(lo, bool):
            return rng.randint(lo, hi)
        lo, hi = float(lo), float(hi)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f"{where}: a range needs finite lo <= hi, got {spec!r}")
        return rng.uniform(lo, hi)
    if isinstance(spec, list) and spec:
        return rng.choice(spec)
    raise ValueError(f"{where}: a random design takes {{lo = .., hi = ..}} ranges or non-empty lists of choices, "
                     f"got {spec!r}")


def points(cfg: SweepConfig) -> list[dict]:
    """The design's points (dicts by dotted name), in a fixed order."""
    names = list(cfg.parameters)
    if not names:
        return [{}]
    if cfg.design == "grid":
        lists = []
        for n in names:
            v = cfg.parameters[n]
            if not isinstance(v, list) or not v:
                raise ValueError(f"parameter {n!r}: a grid takes a non-empty list of values, got {v!r}")
            lists.append(v)
        return [dict(zip(names, combo)) for combo in itertools.product(*lists)]
    rng = random.Random(cfg.seed)
    return [{n: _draw(rng, cfg.parameters[n], f"parameter {n!r}") for n in names} for _ in range(cfg.samples)]


def cases(perturbations: dict) -> list[dict]:
    """The perturbation cases (complete dicts over PERTURBATION_KEYS; the neutral world if none given)."""
    p = dict(perturbations or {})
    mode = p.pop("mode", "grid")
    count = p.pop("count", None)
    draw_seed = p.pop("draw_seed", 0)
    unknown = set(p) - set(PERTURBATION_KEYS)
    if unknown:
        raise ValueError(f"[perturbations]: unknown key(s) {sorted(unknown)}; expected some of "
                         f"{list(PERTURBATION_KEYS)} (and mode, count, draw_seed)")
    if not p:
        return [dict(NEUTRAL_CASE)]
    names = list(p)
    if mode == "grid":
        lists = []
        for n in names:
            v = p[n]
            if not isinstance(v, list) or not v:
                raise ValueError(f"perturbation {n!r}: a grid takes a non-empty list of values, got {v!r}")
            lists.append(v)
        out = [dict(NEUTRAL_CASE, **dict(zip(names, combo))) for combo in itertools.product(*lists)]
    elif mode == "random":
        if not isinstance(count, int) or isinstance(count, bool) or count < 1:
            raise ValueError(f"[perturbations] mode = \"random\" needs count >= 1, got {count!r}")
        rng = random.Random(draw_seed)
        out = [dict(NEUTRAL_CASE, **{n: _draw(rng, p[n], f"perturbation {n!r}") for n in names})
               for _ in range(count)]
    else:
        raise ValueError(f"[perturbations] mode must be \"grid\" or \"random\", got {mode!r}")
    for c in out:
        check_case(c)
    return out


def check_case(c: dict) -> None:
    from bridge.sweep.perturbation import Perturbation

    s = c["seed"]
    if isinstance(s, bool) or not isinstance(s, int) or not 0 <= s < 2**31:
        raise ValueError(f"perturbation seed must be a whole number in [0, 2^31), got {s!r}")
    Perturbation(**{k: c[k] for k in ("damping_scale", "ab_offset", "mass_scale", "inertia_scale", "com_shift")})
    for k in ("imu_read_jitter", "imu_latency"):
        v = c[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and 0.0 <= v <= 0.1):
            raise ValueError(f"perturbation {k} must be in [0, 0.1] s, got {v!r}")


def specs(cfg: SweepConfig) -> list[RunSpec]:
    """Every run of the sweep: each point under each case."""
    out = []
    cs = cases(cfg.perturbations)
    for i, pt in enumerate(points(cfg)):
        gait, scene, rate = apply_params(cfg.base_gait, pt)
        if cfg.steps is not None:
            gait = gait.with_(steps=cfg.steps)
        gd = dataclasses.asdict(gait)
        for j, c in enumerate(cs):
            out.append(RunSpec(run_id=f"p{i:04d}-c{j:02d}", point=i, case=j, params=dict(pt), case_values=dict(c),
                               gait=gd, scene=scene, rate=rate, predict=cfg.predict,
                               amplitude_tolerance=cfg.amplitude_tolerance,
                               start_xy=list(cfg.start_xy) if cfg.start_xy is not None else None))
    return out


# ---- the file ----------------------------------------------------------------------------------------------
def _num(d: dict, key: str, default, lo: float, hi: float, where: str, integer: bool = False):
    v = d.get(key, default)
    ok = isinstance(v, int) if integer else isinstance(v, (int, float))
    if isinstance(v, bool) or not ok or not math.isfinite(v) or not lo <= v <= hi:
        raise ValueError(f"{where}: [sweep] {key} must be {'a whole number' if integer else 'a number'} in "
                         f"[{lo:g}, {hi:g}], got {v!r}")
    return v


def load_sweep(path: str | Path) -> SweepConfig:
    path = Path(path)
    raw = read_toml(path)
    return sweep_from_dict(raw, where=str(path), base_dir=path.parent)


def sweep_from_dict(raw: dict, *, where: str = "sweep", base_dir: Path | None = None) -> SweepConfig:
    unknown = set(raw) - {"sweep", "parameters", "perturbations"}
    if unknown:
        raise ValueError(f"{where}: unknown table(s) {sorted(unknown)}; expected [sweep], [parameters], "
                         f"[perturbations]")
    s = dict(raw.get("sweep", {}))
    bad = set(s) - SWEEP_KEYS
    if bad:
        raise ValueError(f"{where}: unknown [sweep] key(s) {sorted(bad)}; expected some of {sorted(SWEEP_KEYS)}")
    gait_src = s.get("gait", "default")
    if not isinstance(gait_src, str):
        raise ValueError(f"{where}: [sweep] gait must be a gait name or a .toml path, got {gait_src!r}")
    src = gait_src
    if gait_src.endswith(".toml") and base_dir is not None and not Path(gait_src).is_absolute():
        src = str(base_dir / gait_src)
    try:
        base = load_gait(src)
    except ValueError as e:
        raise ValueError(f"{where}: [sweep] gait: {e}") from None
    design = s.get("design", "grid")
    if design not in DESIGNS:
        raise ValueError(f"{where}: [sweep] design must be one of {DESIGNS}, got {design!r}")
    samples = _num(s, "samples", 0 if design == "grid" else 10, 0 if design == "grid" else 1, 100000, where, True)
    seed = _num(s, "seed", 0, 0, 2**31 - 1, where, True)
    steps = s.get("steps")
    if steps is not None:
        steps = _num(s, "steps", None, 1, 2000, where, True)
    predict = s.get("predict", False)
    keep = s.get("keep_runs", False)
    for k, v in (("predict", predict), ("keep_runs", keep)):
        if not isinstance(v, bool):
            raise ValueError(f"{where}: [sweep] {k} must be true or false, got {v!r}")
    timeout = float(_num(s, "timeout", 900.0, 1.0, 86400.0, where))
    retries = _num(s, "retries", 2, 0, 20, where, True)
    tol = float(_num(s, "amplitude_tolerance", math.radians(1.0), 0.0, 1.0, where))
    start_xy = s.get("start_xy")
    if start_xy is not None:
        if not (isinstance(start_xy, list) and len(start_xy) == 2 and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and abs(x) <= 10.0
                for x in start_xy)):
            raise ValueError(f"{where}: [sweep] start_xy must be two numbers (m, within 10 m), got {start_xy!r}")
        start_xy = (float(start_xy[0]), float(start_xy[1]))
    params = dict(raw.get("parameters", {}))
    cfg = SweepConfig(base_gait=base, gait_source=gait_src, design=design, parameters=params, samples=samples,
                      seed=seed, perturbations=dict(raw.get("perturbations", {})), steps=steps, predict=predict,
                      timeout=timeout, retries=retries, amplitude_tolerance=tol, keep_runs=keep, start_xy=start_xy,
                      raw=raw)
    try:
        specs(cfg)  # every point and case valid before anything runs
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None
    return cfg


__all__ = ["NEUTRAL_CASE", "PERTURBATION_KEYS", "RunSpec", "SweepConfig", "apply_params", "cases", "load_sweep",
           "points", "specs", "sweep_from_dict"]
