"""`rockwalk compare RUN_A RUN_B`: two runs side by side, step by step (twin.runs.compare), with a
self-contained report.html, overlay PNGs and metrics.json (twin.runs.report)."""
from __future__ import annotations

import json
import time
from pathlib import Path

from scripts import validate as v

NAME = "compare"
HELP = "compare two runs step by step (A: the reference, e.g. real; B: e.g. its replay or a dry run): report.html"


def add_arguments(p) -> None:
    p.add_argument("run_a", type=v.run_dir("RUN_A"), metavar="RUN_A", help="the reference run folder")
    p.add_argument("run_b", type=v.run_dir("RUN_B"), metavar="RUN_B", help="the other run folder")
    p.add_argument("--out", type=v.out_dir(), default=None, metavar="DIR",
                   help="the report folder (default runs/compare-<time>)")
    p.add_argument("--source", choices=("auto", "true", "est"), default="auto",
                   help="true: the twin's truth (both runs simulated); est: the estimator and the commanded apex "
                        "(what a live run has); auto: true when both runs have it")
    p.add_argument("--align", choices=("auto", "steps", "clock"), default="auto",
                   help="steps: first step zeros, refined by cross correlation; clock: the same clock (a run and "
                        "its replay); auto: clock for a run and its replay")
    p.add_argument("--json", action="store_true", help="print metrics.json's overall figures")


_SHOW = (("steps_compared", "steps compared", "", 1), ("phi_rms_diff_deg", "phi rms difference", "deg", 1),
         ("lag_ms", "lag of B", "ms", 1), ("step_timing_diff_ms_mean", "step timing difference (mean)", "ms", 1))
_PAIRS = (("period_s", "period", "s"), ("amplitude_deg", "amplitude", "deg"), ("decay", "decay", ""),
          ("relocation_deg", "relocation", "deg"), ("apex_step_mm", "apex step", "mm"),
          ("step_length_mm", "step length", "mm"), ("event_lag_ms", "event lag", "ms"),
          ("final_displacement_m", "displacement", "m"))


def _f(x) -> str:
    return "-" if x is None else f"{x:.4g}"


def run(args) -> int:
    from twin.runs.compare import CompareConfig
    from twin.runs.report import write_report

    out = Path(args.out) if args.out else Path("runs") / time.strftime("compare-%Y%m%d-%H%M%S")
    if args.out is None:
        out.parent.mkdir(exist_ok=True)
    m = write_report(args.run_a, args.run_b, out, CompareConfig(source=args.source, align=args.align))
    o = m["overall"]
    if args.json:
        print(json.dumps(o))
        return 0
    print(f"report: {out / 'report.html'} (source {m['source']}, alignment {m['alignment']['mode']})")
    for k, label, unit, _ in _SHOW:
        print(f"  {label}: {_f(o.get(k))} {unit}")
    print(f"  {'':24s} {'A':>10s} {'B':>10s} {'B - A':>10s}")
    for k, label, unit in _PAIRS:
        name = f"{label} ({unit})" if unit else label
        print(f"  {name:24s} {_f(o.get(k + '_a')):>10s} {_f(o.get(k + '_b')):>10s} {_f(o.get(k + '_diff')):>10s}")
    return 0
