"""Where the dry run's walk and the 3D model's prediction part (issue 9's 10 % target), step by step.

    python benchmarks/bench_prediction_gap.py [--walk row1] [--run RUN_DIR] [--oracle]

Dry-runs the walk (or reads a run folder written by `rockwalk sim --out`) and measures from its truth columns and
events, against the prediction of the same gait (twin.model.prediction):
- no-slip at the floor: the contact's path on the floor over each held swing against R |dphi| (1 = rolling);
- the relocation's pivot (the controller's contact at the zero) against the true contact, radial (along G -> A')
  and lateral (along the rim, signed by the move's sense), and its parts: the heading psi at the zero and the
  apex found from the ring;
- the forward distance each relocation loses by turning A about the pivot instead of the true contact (the
  lateral error makes the arc push A radially: the no-slip contact cannot follow, the object is pushed back);
- the apex foot's and the disk centre's displacement (they differ when the rod slides through the ring's 25.5 mm
  clearance and the object's tilt drifts), the tilt drift, and the prediction's displacement.
`--oracle` also runs the walk with the controller's pivot replaced by the true contact (a diagnosis only: the
controller never sees the truth otherwise), which bounds what a perfect contact estimate would give.
Prints the load average and the CPU time; nothing is asserted.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402


def analyse(run: Path) -> dict:
    from twin.model.gait import rotate_about
    from twin.model.geometry import load_preset
    from twin.model.kinematics import ConeKinematics
    from twin.runs.folder import read_signals

    ev = [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines() if line.strip()]
    rel = [e for e in ev if e["event"] == "relocation"]
    zv = {round(e["t_zero"], 6): e for e in ev if e["event"] == "zero_velocity"}
    t_rel = next(e["t"] for e in ev if e["event"] == "release")
    sig = read_signals(run / "signals.csv")
    t = sig["t"]

    def at(name, tt):
        return float(np.interp(tt, t, sig[name]))

    def xy(name, tt):
        return np.array([at(name + "_x", tt), at(name + "_y", tt)])

    cfg = json.loads(json.dumps(__import__("tomllib").loads((run / "config.toml").read_text())))
    geom = load_preset(cfg["scene"].get("preset", "cad_1p04kg")).geometry
    hee = cfg["gait"]["hee"]
    rows, roll = [], []
    for k, r in enumerate(rel):
        tz = r["t_zero"]
        g, a = xy("true_contact", tz), xy("true_apex", tz)
        u = (a - g) / np.linalg.norm(a - g)
        n = np.array([-u[1], u[0]])
        s = math.copysign(1.0, r["angle"])
        kin = ConeKinematics(geom, r.get("ab_tracked", cfg["gait"]["ab"]))
        z = zv.get(round(tz, 6))
        psi_t, phi_t = at("true_psi", tz), at("true_phi", tz)
        lat = (lambda p: 1e3 * s * ((np.asarray(p[:2]) - g) @ n))
        true_apex = np.array([a[0], a[1], hee])
        c_psi = kin.configuration(true_apex, z["psi"], phi_t).contact if z else np.full(3, math.nan)
        end_true = rotate_about(np.asarray(r["apex_start"]), g, r["angle"])
        loss = (np.asarray(r["apex_end"]) - end_true)[:2]
        rows.append({"pivot_radial_mm": 1e3 * (np.asarray(r["pivot"]) - g) @ u, "pivot_lateral_mm": lat(r["pivot"]),
                     "apex_lateral_mm": lat(r["apex_start"]), "psi_lateral_mm": lat(c_psi),
                     "psi_err_deg": math.degrees(z["psi"] - psi_t) * s if z else math.nan, "loss": loss})
        if k + 1 < len(rel):  # the held swing after this move: the contact's floor path against R |dphi|
            m = (t >= r["t_start"] + r["duration"] + 0.02) & (t <= rel[k + 1]["t_zero"])
            i = np.nonzero(m)[0]
            if len(i) > 3:
                path = np.sum(np.hypot(np.diff(sig["true_contact_x"][i]), np.diff(sig["true_contact_y"][i])))
                roll.append(path / (geom.rim_radius * np.sum(np.abs(np.diff(sig["true_phi"][i])))))
    t_end = max(e["t"] for e in ev if e["event"] == "zero_velocity")
    apex_d = xy("true_apex", t_end) - xy("true_apex", t_rel)
    centre_d = xy("true_centre", t_end) - xy("true_centre", t_rel)
    heading = apex_d / np.linalg.norm(apex_d)
    late = rows[3:] if len(rows) > 3 else rows
    mean = (lambda key: float(np.nanmean([r[key] for r in late])))
    tilt = sig["true_theta"][(t >= t_rel) & (t <= t_end)]
    summary = json.loads((run / "summary.json").read_text())
    return {"rolling_ratio": float(np.mean(roll)) if roll else math.nan,
            "rolling_ratio_sd": float(np.std(roll)) if roll else math.nan,
            "pivot_radial_mm": mean("pivot_radial_mm"), "pivot_lateral_mm": mean("pivot_lateral_mm"),
            "apex_lateral_mm": mean("apex_lateral_mm"), "psi_lateral_mm": mean("psi_lateral_mm"),
            "psi_err_deg": mean("psi_err_deg"),
            "loss_mm_per_move": 1e3 * float(np.mean([r["loss"] @ heading for r in late])),
            "loss_total_m": float(sum(r["loss"] @ heading for r in rows)),
            "apex_displacement_m": float(np.linalg.norm(apex_d)), "centre_displacement_m": float(np.linalg.norm(centre_d)),
            "tilt_drift_deg": math.degrees(float(np.mean(tilt[-400:]) - np.mean(tilt[:400]))) if len(tilt) > 800 else math.nan,
            "displacement_m": summary["displacement_m"], "predicted_displacement_m": summary["predicted_displacement_m"],
            "amplitude_deg_mean": summary["amplitude_deg_mean"], "amplitude_deg_sd": summary["amplitude_deg_sd"]}


def run_walk(name: str, out: Path, oracle: bool) -> None:
    from bridge import walks

    if not oracle:
        walks.run_walk(name, 40, out)
        return
    import twin.control.controller as ctl
    import twin.sim.scene as scene_mod

    box = {}
    enter, on_zero, conf = scene_mod.Scene.__enter__, ctl.RockWalkController._on_zero, ctl.RockWalkController._configuration

    def enter_(self):
        box["scene"] = self
        return enter(self)

    def on_zero_(self, ev, now):
        self._oracle = True
        try:
            on_zero(self, ev, now)
        finally:
            self._oracle = False

    def conf_(self, apex_w, psi, phi):
        c = conf(self, apex_w, psi, phi)
        if getattr(self, "_oracle", False):
            tr = box["scene"].truth()
            c = dataclasses.replace(c, contact=np.array([tr["true_contact_x"], tr["true_contact_y"], c.contact[2]]))
        return c

    scene_mod.Scene.__enter__, ctl.RockWalkController._on_zero = enter_, on_zero_
    ctl.RockWalkController._configuration = conf_
    try:
        walks.run_walk(name, 40, out)
    finally:
        scene_mod.Scene.__enter__, ctl.RockWalkController._on_zero = enter, on_zero
        ctl.RockWalkController._configuration = conf


def show(title: str, r: dict) -> None:
    print(f"{title}:")
    print(f"  no-slip: contact path / (R |dphi|) over the held swings {r['rolling_ratio']:.4f} +- "
          f"{r['rolling_ratio_sd']:.4f} (1 = rolling; 8 ms samples)")
    print(f"  pivot - true contact (steps 4..): radial {r['pivot_radial_mm']:+.1f} mm, lateral {r['pivot_lateral_mm']:+.1f}"
          f" mm (signed by the move's sense); lateral from the heading at the zero {r['psi_lateral_mm']:+.1f} mm "
          f"(psi error {r['psi_err_deg']:+.2f} deg, signed), from the apex {r['apex_lateral_mm']:+.1f} mm")
    print(f"  forward distance lost to the pivot error: {r['loss_mm_per_move']:+.2f} mm a move, "
          f"{r['loss_total_m']:+.3f} m in all")
    print(f"  displacement: apex foot {r['apex_displacement_m']:.3f} m, disk centre {r['centre_displacement_m']:.3f} m "
          f"(tilt drift {r['tilt_drift_deg']:+.2f} deg); summary {r['displacement_m']:.3f} m against predicted "
          f"{r['predicted_displacement_m']:.3f} m ({100 * (r['displacement_m'] / r['predicted_displacement_m'] - 1):+.1f} %)"
          f"; amplitude {r['amplitude_deg_mean']:.2f} +- {r['amplitude_deg_sd']:.2f} deg")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--walk", default="row1", help="a walk of bridge.walks (default row1)")
    ap.add_argument("--run", type=Path, help="analyse this run folder instead of dry-running the walk")
    ap.add_argument("--oracle", action="store_true", help="also run with the true contact as the pivot")
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f}")
    c0, w0 = time.process_time(), time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        if args.run is not None:
            show(str(args.run), analyse(args.run))
        else:
            run_walk(args.walk, Path(tmp) / "run", False)
            show(f"{args.walk} (the controller's pivot)", analyse(Path(tmp) / "run"))
        if args.oracle:
            run_walk(args.walk, Path(tmp) / "oracle", True)
            show(f"{args.walk}, the true contact as the pivot (diagnosis)", analyse(Path(tmp) / "oracle"))
    print(f"wall {time.perf_counter() - w0:.0f} s, CPU {time.process_time() - c0:.0f} s, "
          f"load average {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
