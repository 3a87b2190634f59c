"""The physics bound on walking speed at one geometry: the ideal plan's speed over (hee, amplitude).

The ideal gait (twin.model.planner, `rockwalk plan`): passive loss-free steps with the apex held still, the
relocation teleported by the ICRA chord rule. Its speed is the step's forward advance over the step's duration
(a half period of the 3D rigid body released at rest at +phi0, twin.model.dynamics.RockingModel.step_duration):

    v_ideal(hee, phi0) = step_forward / step_duration

No real gait of this rule beats it: a relocation that takes time, loses energy (the damper) or comes late only
lengthens the step or shortens the advance. Beside it the table gives what the relocation asks of the arm: the
chord the apex moves each step (|G_end - G_start|) and the mean apex speed to move it in `--move-fraction` of
the step (the relocation has to fit around the zero crossing). The leaf limit (the contact reaching C, or the leaf
turning singular) caps the amplitude geometrically; the controller's supervisor calls a fall at |phi| > 40 deg.

    python benchmarks/speed_bound.py [--ab 1.35] [--plot docs/figures/sweep_speed_bound.png] [--json]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from twin.model.dynamics import RockingModel  # noqa: E402
from twin.model.geometry import load_preset  # noqa: E402
from twin.model.planner import GaitPlanner, GaitSpec  # noqa: E402


def point(planner, preset, ab: float, hee: float, rock: float, steps: int) -> dict:
    plan = planner.plan(GaitSpec(ab=ab, hee=hee, rock=rock, steps=steps))
    t = RockingModel(preset, ab, hee).step_duration(rock)
    chord = float(np.linalg.norm(plan.steps[0].contact_end - plan.steps[0].contact_start))
    return {"hee_m": hee, "rock_deg": math.degrees(rock), "step_forward_m": plan.step_forward, "step_s": t,
            "ideal_cm_s": 100 * plan.step_forward / t, "displacement_m": plan.displacement, "chord_m": chord}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ab", type=float, default=1.35)
    ap.add_argument("--hee", type=float, nargs="+", default=[1.10, 1.15, 1.20, 1.26, 1.30, 1.33])
    ap.add_argument("--rock-deg", type=float, nargs="+", default=[10, 14, 17, 20, 23, 26, 30, 35, 40, 45])
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--move-fraction", type=float, default=0.6, help="share of a step the relocation may take")
    ap.add_argument("--twin-factor", type=float, default=0.43,
                    help="the twin's measured speed over the ideal (0.43 at 14 deg, docs/sweep.md)")
    ap.add_argument("--plot", default=None)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    t0, c0 = time.perf_counter(), time.process_time()
    preset = load_preset("cad_1p04kg")
    planner = GaitPlanner(preset.geometry)
    kin = planner.kinematics(args.ab)
    rows, limits = [], {}
    for hee in args.hee:
        lim = math.degrees(kin.max_rocking_angle(hee))
        limits[hee] = lim
        for r in args.rock_deg:
            if r >= min(lim, 40.0):
                continue
            rows.append(point(planner, preset, args.ab, hee, math.radians(r), args.steps))
    for row in rows:
        row["apex_mean_m_s"] = row["chord_m"] / (args.move_fraction * row["step_s"])
        row["twin_estimate_cm_s"] = args.twin_factor * row["ideal_cm_s"]
    best = max(rows, key=lambda r: r["ideal_cm_s"])
    if args.json:
        print(json.dumps({"ab_m": args.ab, "leaf_limit_deg": limits, "rows": rows, "best": best}))
    else:
        print(f"AB {args.ab} m, {args.steps} steps; ideal = step advance / passive step time (loss-free, "
              f"teleported relocation)")
        print("leaf limit (deg): " + ", ".join(f"hee {h:.2f}: {v:.1f}" for h, v in limits.items())
              + "; the supervisor's fall limit |phi| 40 deg")
        print(f"{'hee m':>6} {'rock':>5} {'adv cm':>7} {'step s':>7} {'ideal cm/s':>10} {'x0.43':>6} "
              f"{'chord m':>8} {'apex m/s':>8}")
        for r in rows:
            print(f"{r['hee_m']:6.2f} {r['rock_deg']:5.0f} {100 * r['step_forward_m']:7.2f} {r['step_s']:7.3f} "
                  f"{r['ideal_cm_s']:10.2f} {r['twin_estimate_cm_s']:6.2f} {r['chord_m']:8.3f} "
                  f"{r['apex_mean_m_s']:8.3f}")
        print(f"best ideal: {best['ideal_cm_s']:.2f} cm/s at hee {best['hee_m']:.2f} m, {best['rock_deg']:.0f} deg")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        for hee in args.hee:
            rs = [r for r in rows if r["hee_m"] == hee]
            ax.plot([r["rock_deg"] for r in rs], [r["ideal_cm_s"] for r in rs], "o-", ms=3, label=f"hee {hee:.2f} m")
        ax.axhline(3.0, color="r", ls="--", lw=1, label="issue's 3 cm/s")
        ax.axhline(1.10, color="k", ls=":", lw=1, label="paper's best row 1.10 cm/s")
        ax.set_xlabel("amplitude phi0 (deg)")
        ax.set_ylabel("ideal speed (cm/s)")
        ax.set_title(f"Ideal (passive, teleported) speed at AB {args.ab} m")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=110)
        print(f"wrote {args.plot}", file=sys.stderr)
    print(f"wall {time.perf_counter() - t0:.1f} s, cpu {time.process_time() - c0:.1f} s, load "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
