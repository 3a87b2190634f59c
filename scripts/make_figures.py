"""Regenerate every figure and figure table the README and docs show, and the numbers they quote.

    python -m scripts.make_figures            # every figure, the twin's Fig. 5 runs included (minutes)
    python -m scripts.make_figures --fast     # only the deterministic model figures (seconds)
    python -m scripts.make_figures --only plan_row1 fig5
    python -m scripts.make_figures --fill-docs  # only rewrite the docs' marked numbers from figures.json

Writes docs/figures/<name>.png and <name>.txt (the table beside each figure) and docs/figures/figures.json:
for each figure its command, files and named values (the figures the README and docs quote). A number quoted in
a Markdown file is tied to one of these values by a marker right after it,

    **1.189<!--fig plan_row1.displacement_m:.3f--> m**

(invisible when rendered); every run rewrites those numbers from the record; tests/scripts/test_figures.py checks that every marked number equals its value
formatted so, that figures.json holds what the code gives now for the fast figures (recomputed in the test), and
that the committed tables equal the fast figures' tables. A figure that needs the twin (slow) is recomputed only
here; the test checks the README against its recorded values and its table's model columns against the code.

A new figure (the controller's dry-run tables, ...) registers by adding a `Figure` to FIGURES below and markers
in the README: nothing else changes.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]
FIG_DIR = ROOT / "docs" / "figures"
FIGURES_JSON = FIG_DIR / "figures.json"


@dataclass(frozen=True)
class Figure:
    name: str
    command: str  # the rockwalk command that shows the same figure, for readers
    slow: bool  # needs the PyBullet twin: recomputed only by make_figures, not by the fast test
    make: Callable[[bool], "Result"]  # make(write) -> Result; write=False computes without touching files


@dataclass(frozen=True)
class Result:
    values: dict  # the named numbers the docs quote
    table: str | None = None  # the text table written as docs/figures/<name>.txt (None: no table)
    files: tuple[str, ...] = ()  # files written, relative to the repository


def _rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


# ---- the figures ---------------------------------------------------------------------------------------------
PLAN_ROW1 = ["plan", "--ab", "1.35", "--hee", "1.26", "--rock-deg", "14", "--steps", "40"]


def make_plan_row1(write: bool) -> Result:
    """Table I row 1 planned exactly (README "Table I row 1"), Fig. 3 / Fig. 10 style plots."""
    from scripts import cmd_plan
    from scripts.rockwalk import build_parser

    args = build_parser().parse_args(PLAN_ROW1)
    png = FIG_DIR / "plan_row1.png"
    args.plot = _rel(png)
    plan, kin, out = cmd_plan.build(args)
    table = "\n".join(cmd_plan.report(args, out)) + "\n"
    files = ()
    if write:
        cmd_plan.plot(args, plan, kin, path=str(png))
        files = (_rel(png),)
    values = {
        "displacement_m": out["displacement_m"],
        "step_forward_mm": 1000 * out["step_forward_m"],
        "sweep_deg": out["sweep_deg"],
        "coarse_displacement_m": out["coarse_pipeline_displacement_m"],
        "coarse_sweep_deg": out["coarse_pipeline_sweep_deg"],
        "leaf_gap_mm": 1000 * (out["rho_release_m"] - out["rho_inner_m"]),
        "tilt_deg": out["tilt_deg"],
        "step_duration_s": out["step_duration_s"],
        "predicted_speed_cm_s": out["predicted_speed_cm_s"],
        "sideways_swing_m": out["sideways_swing_m"],
        # the paper's 62 s for 40 steps, per step (docs/sources.md s1)
        "paper_step_s": 62.0 / 40,
    }
    return Result(values, table, files)


def make_row1_periods(write: bool) -> Result:
    """Row 1's periods from the models (README "Measured figures", model): linearised 3D, planar Eq. 2, and
    the damped linear model with the twin's default damper."""
    from twin.model.dynamics import RockingModel, planar_period
    from twin.model.geometry import load_preset
    from twin.sim.scene_config import SceneConfig

    tilt = math.radians(21.04)
    ab = 1.35
    damping = SceneConfig().damping
    model = RockingModel(load_preset("cad_1p04kg"), ab, ab * math.cos(tilt), damping=damping)
    lin = model.linearised_damped()
    return Result({"tilt_deg": 21.04, "linearised_period_s": model.linearised_period(),
                   "planar_period_s": planar_period(tilt), "damper_Nms_per_rad": damping,
                   "damped_period_s": lin["damped_period"], "decay_per_rock": lin["decay_per_rock"]})


FIG5 = ["fig5", "--n", "14", "--twin-every", "2"]


def _fig5(write: bool, twin: bool) -> Result:
    from scripts import cmd_fig5
    from scripts.rockwalk import build_parser

    args = build_parser().parse_args(FIG5 + (["--twin"] if twin else []))
    _, rows = cmd_fig5.compute_rows(args)
    ratios = [r["model3d_period_s"] / r["planar_model_period_s"] for r in rows]
    values = {"min_deg": rows[0]["tilt_deg"], "max_deg": rows[-1]["tilt_deg"],
              "ratio_3d_planar_min": min(ratios), "ratio_3d_planar_max": max(ratios),
              "rows": [{k: r[k] for k in ("tilt_deg", "planar_model_period_s", "model3d_period_s")} for r in rows]}
    if not twin:
        return Result(values)
    errs = [(r["tilt_deg"], 100 * (r["twin_period_s"] / r["model3d_period_s"] - 1)) for r in rows
            if "twin_period_s" in r]
    worst = max(errs, key=lambda e: abs(e[1]))
    values.update({"twin_rows": [{"tilt_deg": r["tilt_deg"], "twin_period_s": r["twin_period_s"]} for r in rows
                                 if "twin_period_s" in r],
                   "twin_error_pct_min": min(e for _, e in errs), "twin_error_pct_max": max(e for _, e in errs),
                   "twin_error_pct_worst": worst[1], "twin_error_worst_deg": worst[0],
                   "twin_error_pct_abs_max": abs(worst[1])})
    table = "\n".join(cmd_fig5.table_lines(rows, True)) + "\n"
    files = ()
    if write:
        png = FIG_DIR / "fig5_period.png"
        cmd_fig5.plot(rows, True, str(png))
        files = (_rel(png),)
    return Result(values, table, files)


def make_fig5_model(write: bool) -> Result:
    """Fig. 5's model curves (planar Eq. 2 and 3D linearised): fast."""
    return _fig5(write, twin=False)


def make_fig5_period(write: bool) -> Result:
    """Fig. 5 with the twin (caged, loss-free) measured every other angle: slow (PyBullet runs)."""
    return _fig5(write, twin=True)


DRY_KEYS = ("steps", "stopped_because", "fell", "displacement_m", "duration_s", "speed_cm_s", "amplitude_deg_mean",
            "amplitude_deg_sd", "predicted_displacement_m", "ideal_displacement_m", "heading_error_deg")


def dry_table(rows: dict) -> str:
    """The dry-run table (the README's): one line per walk."""
    head = (f"{'walk':11s} {'steps':>5s} {'stopped':>9s} {'walked m':>8s} {'time s':>7s} {'cm/s':>5s} "
            f"{'amplitude deg':>13s} {'predicted m':>11s} {'diff %':>6s} {'ideal m':>7s} {'heading deg':>11s}")
    lines = [head]
    for name, r in rows.items():
        lines.append(f"{name:11s} {r['steps']:5d} {r['stopped_because']:>9s} {r['displacement_m']:8.3f} "
                     f"{r['duration_s']:7.1f} {r['speed_cm_s']:5.2f} {r['amplitude_deg_mean']:6.2f} +- "
                     f"{r['amplitude_deg_sd']:4.2f} {r['predicted_displacement_m']:11.3f} "
                     f"{r['prediction_error_pct']:+6.1f} {r['ideal_displacement_m']:7.3f} "
                     f"{r['heading_error_deg']:+11.1f}")
    lines.append("paper, Table I row 1 (robot): 0.40 +- 0.02 m in 62 +- 1 s, 0.63 cm/s; dpred 0.43 m")
    return "\n".join(lines) + "\n"


def make_dry_runs(write: bool) -> Result:
    """The walks of bridge.walks in the twin (40 steps; the turning walk 100): slow (minutes of PyBullet)."""
    import shutil
    import tempfile

    from bridge.walks import WALKS, run_walk

    from concurrent.futures import ProcessPoolExecutor

    rows = {}
    files = []
    with tempfile.TemporaryDirectory() as tmp, ProcessPoolExecutor(max_workers=min(2, os.cpu_count() or 1)) as pool:
        # each walk in its own process (its own PyBullet client), two at a time; the results taken in WALKS' order
        futures = {name: pool.submit(run_walk, name, 40, Path(tmp) / name, plots=(name == "row1")) for name in WALKS}
        for name in WALKS:
            print(f"make_figures: dry run {name} ...", file=sys.stderr, flush=True)
            out = Path(tmp) / name
            s = futures[name].result()
            r = {k: s[k] for k in DRY_KEYS}
            pred = r["predicted_displacement_m"]
            r["prediction_error_pct"] = 100.0 * (r["displacement_m"] / pred - 1.0) if pred else math.nan
            rows[name.replace(".", "_").replace("-", "_")] = r
            if write and name == "row1":
                for png in ("rocking", "walk"):
                    dst = FIG_DIR / f"dry_row1_{png}.png"
                    shutil.copyfile(out / f"{png}.png", dst)
                    files.append(_rel(dst))
    worst = max(abs(r["prediction_error_pct"]) for r in rows.values() if math.isfinite(r["prediction_error_pct"]))
    flat = {f"{n}_{k}": v for n, r in rows.items() for k, v in r.items()}  # the markers' keys: walk_key
    return Result({**flat, "prediction_error_pct_abs_max": worst}, dry_table(rows), tuple(files))


FIGURES = {f.name: f for f in (
    Figure("plan_row1", "rockwalk " + " ".join(PLAN_ROW1) + " --plot docs/figures/plan_row1.png", False,
           make_plan_row1),
    Figure("row1_periods", "rockwalk period --tilt-deg 21.04 (its model lines)", False, make_row1_periods),
    Figure("fig5_model", "rockwalk " + " ".join(FIG5), False, make_fig5_model),
    Figure("fig5_period", "rockwalk " + " ".join(FIG5) + " --twin --plot docs/figures/fig5_period.png", True,
           make_fig5_period),
    Figure("dry_runs", "python benchmarks/bench_gait.py (each: rockwalk sim --gait G ...)", True, make_dry_runs),
)}


# ---- the record ----------------------------------------------------------------------------------------------
def load_record(path: Path = FIGURES_JSON) -> dict:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return {}


def _json_ready(obj):
    if hasattr(obj, "item") and not isinstance(obj, (dict, list, tuple)):  # numpy scalars
        obj = obj.item()
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_ready(v) for v in obj]
    return obj


def make(names, *, write: bool = True) -> dict:
    """Regenerate the figures `names`; with write, their files and their entries in figures.json."""
    record = load_record()
    for name in names:
        fig = FIGURES[name]
        print(f"make_figures: {name} ...", file=sys.stderr, flush=True)
        res = fig.make(write)
        files = list(res.files)
        if res.table is not None and write:
            txt = FIG_DIR / f"{name}.txt"
            txt.write_text(res.table)
            files.append(_rel(txt))
        record[name] = {"command": fig.command, "slow": fig.slow, "files": files, "values": _json_ready(res.values)}
    if write:
        FIGURES_JSON.write_text(json.dumps(dict(sorted(record.items())), indent=1) + "\n")
    return record


MARKER = re.compile(r"<!--fig ([A-Za-z0-9_]+)\.([A-Za-z0-9_]+):([^>]*?)-->")
NUMBER_BEFORE = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?$")


def markdown_files() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


def fill_text(text: str, record: dict) -> tuple[str, list[str]]:
    """`text` with the number written right before each marker replaced by the recorded value in the marker's
    format; and the markers whose value the record does not hold (left as they are)."""
    out, pos, missing = [], 0, []
    for m in MARKER.finditer(text):
        if text[max(0, m.start() - 1):m.start()] == "`":
            continue  # a marker shown as code
        fig, key, fmt = m.groups()
        value = record.get(fig, {}).get("values", {}).get(key)
        num = NUMBER_BEFORE.search(text, pos, m.start())
        if value is None or num is None:
            missing.append(f"{fig}.{key}")
            continue
        out.append(text[pos:num.start()])
        out.append(format(value, fmt))
        out.append(m.group(0))
        pos = m.end()
    out.append(text[pos:])
    return "".join(out), missing


def fill_docs(record: dict) -> list[str]:
    """Rewrite the marked numbers of README.md and docs/*.md from the record; the files changed."""
    changed = []
    for path in markdown_files():
        text = path.read_text()
        new, missing = fill_text(text, record)
        for k in missing:
            print(f"make_figures: {path.relative_to(ROOT)}: no recorded value for {k}", file=sys.stderr)
        if new != text:
            path.write_text(new)
            changed.append(_rel(path))
    return changed


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m scripts.make_figures", description=__doc__.split("\n\n")[0],
                                allow_abbrev=False)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--fast", action="store_true", help="only the figures that need no twin run (seconds)")
    g.add_argument("--only", nargs="+", choices=sorted(FIGURES), metavar="NAME",
                   help=f"only these figures ({', '.join(sorted(FIGURES))})")
    g.add_argument("--fill-docs", action="store_true",
                   help="only rewrite the marked numbers of README.md and docs/ from figures.json (no figure runs)")
    args = p.parse_args(argv)
    if args.fill_docs:
        for f in fill_docs(load_record()):
            print(f"filled {f}")
        return 0
    os.environ.setdefault("MPLBACKEND", "Agg")
    from scripts.cli import silence_pybullet_banner

    silence_pybullet_banner()
    names = args.only or [n for n, f in FIGURES.items() if not (args.fast and f.slow)]
    record = make(names)
    for name in names:
        print(f"{name}: {', '.join(record[name]['files']) or '(values only)'}")
    print(f"wrote {_rel(FIGURES_JSON)}")
    for f in fill_docs(record):
        print(f"filled {f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
