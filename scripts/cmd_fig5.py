"""`rockwalk fig5`: period of small oscillations against the dihedral angle (paper Fig. 5)."""
from __future__ import annotations

import json
import math
import sys

from scripts import validate as v
from scripts.cli import UsageError

NAME = "fig5"
HELP = "period against dihedral angle: planar rocker (Eq. 2) and the 3D model (paper Fig. 5), optionally the twin"


def add_arguments(p) -> None:
    p.add_argument("--ab", type=v.number(0.0, lo_open=True, unit="m"), default=1.5,
                   help="apex distance from B along the rod, m (> 0, at most the rod length; default 1.5)")
    p.add_argument("--preset", default="cad_1p04kg", help="object preset (name or TOML path)")
    tilt = v.angle_deg(0.0, 90.0, lo_open=True, hi_open=True,
                       why="the dihedral angle at rest: 0 is lying flat, 90 the base upright")
    p.add_argument("--min-deg", type=tilt, default=11.0, help="smallest dihedral angle, deg, in (0, 90) (default 11)")
    p.add_argument("--max-deg", type=tilt, default=76.0, help="largest dihedral angle, deg, in (0, 90) (default 76)")
    p.add_argument("--n", type=v.count(2, 1000), default=27, help="number of angles, 2..1000 (default 27)")
    p.add_argument("--twin", action="store_true", help="also measure the PyBullet twin (slow: ~seconds per angle)")
    p.add_argument("--twin-every", type=v.count(1, 1000), default=4,
                   help="with --twin, measure every k-th angle, k >= 1 (default 4)")
    p.add_argument("--twin-damping", type=v.number(0.0, unit="N m s/rad", why="a damper only removes energy"),
                   default=0.0,
                   help="damper of the twin runs, N m s/rad, >= 0 (default 0: loss-free, like the linearised models; "
                        "at or above critical nothing rocks)")
    p.add_argument("--holder", choices=("cage", "pivot"), default="cage", help="how the twin holds the apex")
    p.add_argument("--plot", default=None, metavar="FILE.png", type=v.out_file(".png"),
                   help="write the figure (overwritten; the folder must exist)")
    p.add_argument("--table", default=None, metavar="FILE.txt", type=v.out_file(),
                   help="also write the printed table to FILE (overwritten; the folder must exist)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr for the twin runs")


def compute_rows(args, *, progress: bool = True) -> tuple[object, list[dict]]:
    """(preset, rows): for each angle the planar (Eq. 2) and 3D linearised periods and, every --twin-every-th
    angle with --twin, the twin's measured period."""
    import numpy as np

    from twin.model.dynamics import RockingModel, planar_period
    from twin.model.geometry import load_preset

    v.require(args.min_deg < args.max_deg, "--min-deg/--max-deg",
              f"need --min-deg < --max-deg, got {args.min_deg:g} and {args.max_deg:g} deg")
    try:
        pre = load_preset(args.preset)
    except (ValueError, OSError) as exc:
        raise UsageError("--preset", str(exc)) from None
    try:
        pre.geometry.check_ab(args.ab)
    except ValueError as exc:
        raise UsageError("--ab", str(exc)) from None
    angles = np.linspace(args.min_deg, args.max_deg, args.n)
    twin_at = [i for i in range(args.n) if args.twin and i % args.twin_every == 0]
    bar = None
    if twin_at and progress and not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=len(twin_at), desc="fig5 twin runs", unit="angle", file=sys.stderr, leave=False,
                   disable=None)  # None: only on a terminal
    rows = []
    try:
        for i, a in enumerate(angles):
            alpha = math.radians(a)
            m = RockingModel(pre, args.ab, args.ab * math.cos(alpha))
            row = {"tilt_deg": float(a), "planar_model_period_s": planar_period(alpha),
                   "model3d_period_s": m.linearised_period()}
            if i in twin_at:
                from twin.errors import MeasurementError
                from twin.experiments.free_rocking import measure_period  # the PyBullet free-rocking experiment

                try:
                    row["twin_period_s"] = measure_period(alpha, ab=args.ab, preset=args.preset,
                                                          damping=args.twin_damping, holder=args.holder)["period_s"]
                except MeasurementError as exc:
                    raise UsageError("--twin-damping", f"at {a:.2f} deg: {exc}") from None
                if bar is not None:
                    bar.set_postfix_str(f"{a:.1f} deg")
                    bar.update(1)
            rows.append(row)
    finally:
        if bar is not None:
            bar.close()
    return pre, rows


def table_lines(rows: list[dict], twin: bool) -> list[str]:
    """The printed table (what --table writes)."""
    lines = [f"{'tilt deg':>9s} {'planar s':>9s} {'3D s':>9s}" + (f" {'twin s':>9s}" if twin else "")]
    for r in rows:
        line = f"{r['tilt_deg']:9.2f} {r['planar_model_period_s']:9.4f} {r['model3d_period_s']:9.4f}"
        if twin:
            line += f" {r['twin_period_s']:9.4f}" if "twin_period_s" in r else f" {'':9s}"
        lines.append(line.rstrip() if not twin else line)
    return lines


def plot(rows: list[dict], twin: bool, path: str) -> None:
    import numpy as np

    from twin.plotting import period_figure

    table = [[r["tilt_deg"], r["planar_model_period_s"], r["model3d_period_s"], r.get("twin_period_s", np.nan)]
             for r in rows]
    period_figure(table if twin else [t[:3] for t in table], path)


def run(args) -> int:
    pre, rows = compute_rows(args)
    if args.plot:
        plot(rows, args.twin, args.plot)
    lines = table_lines(rows, args.twin)
    if args.table:
        with v.open_output(args.table, False, flag="--table") as fh:
            fh.write("\n".join(lines) + "\n")
    if args.json:
        print(json.dumps({"ab_m": args.ab, "preset": pre.name, "rows": rows}))
    else:
        print("\n".join(lines))
        if args.plot:
            print(f"plot: {args.plot}")
    return 0
