"""`rockwalk fig5`: period of small oscillations against the dihedral angle (paper Fig. 5)."""
from __future__ import annotations

import json
import math

NAME = "fig5"
HELP = "period against dihedral angle: planar rocker (Eq. 2) and the 3D model (paper Fig. 5), optionally the twin"


def add_arguments(p) -> None:
    p.add_argument("--ab", type=float, default=1.5, help="apex distance from B along the rod, m (default 1.5)")
    p.add_argument("--preset", default="cad_1p04kg")
    p.add_argument("--min-deg", type=float, default=11.0)
    p.add_argument("--max-deg", type=float, default=76.0)
    p.add_argument("--n", type=int, default=27, help="number of angles")
    p.add_argument("--twin", action="store_true", help="also measure the PyBullet twin (slow: ~seconds per angle)")
    p.add_argument("--twin-every", type=int, default=4, help="with --twin, measure every k-th angle")
    p.add_argument("--twin-damping", type=float, default=0.0,
                   help="damper of the twin runs, N m s/rad (default 0: loss-free, like the linearised models)")
    p.add_argument("--holder", choices=("cage", "pivot"), default="cage", help="how the twin holds the apex")
    p.add_argument("--plot", default=None, metavar="FILE.png")
    p.add_argument("--json", action="store_true")


def run(args) -> int:
    import numpy as np

    from twin.model.dynamics import RockingModel, planar_period
    from twin.model.geometry import load_preset

    if not (0 < args.min_deg < args.max_deg < 90):
        raise ValueError("need 0 < --min-deg < --max-deg < 90")
    if args.n < 2:
        raise ValueError("--n must be at least 2")
    pre = load_preset(args.preset)
    rows = []
    for i, a in enumerate(np.linspace(args.min_deg, args.max_deg, args.n)):
        alpha = math.radians(a)
        m = RockingModel(pre, args.ab, args.ab * math.cos(alpha))
        row = {"tilt_deg": float(a), "planar_model_period_s": planar_period(alpha),
               "model3d_period_s": m.linearised_period()}
        if args.twin and i % args.twin_every == 0:
            from twin.experiments.free_rocking import measure_period  # the PyBullet free-rocking experiment

            row["twin_period_s"] = measure_period(alpha, ab=args.ab, preset=args.preset, damping=args.twin_damping,
                                                  holder=args.holder)["period_s"]
        rows.append(row)
    if args.plot:
        from twin.plotting import period_figure

        table = [[r["tilt_deg"], r["planar_model_period_s"], r["model3d_period_s"], r.get("twin_period_s", np.nan)]
                 for r in rows]
        period_figure(table if args.twin else [t[:3] for t in table], args.plot)
    if args.json:
        print(json.dumps({"ab_m": args.ab, "preset": pre.name, "rows": rows}))
    else:
        print(f"{'tilt deg':>9s} {'planar s':>9s} {'3D s':>9s}" + (f" {'twin s':>9s}" if args.twin else ""))
        for r in rows:
            line = f"{r['tilt_deg']:9.2f} {r['planar_model_period_s']:9.4f} {r['model3d_period_s']:9.4f}"
            if args.twin:
                line += f" {r['twin_period_s']:9.4f}" if "twin_period_s" in r else f" {'':9s}"
            print(line)
        if args.plot:
            print(f"plot: {args.plot}")
    return 0
