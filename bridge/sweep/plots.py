"""A sweep's plots, from its results.csv: the speed over two parameters and where the object fell.

- `speed_map.png`: each point of the design at (x, y) = two of its parameters, coloured by its robust speed
  (the worst case over the perturbation cases of the good runs); a point with any bad case (fall, amplitude
  not held, stopped early, failed) is drawn hollow, so the map shows where speed is safe; every point is labelled
  with its worst-case speed;
- `fall_map.png`: the same points coloured by the fraction of their cases that fell (0 white .. 1 red), with
  invalid points (refused before any motion: out of reach, no regulation) marked x.

With one parameter both are curves against it. Radian parameters are shown in degrees (the axis says so).
"""
from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

from bridge.sweep.store import good, read_results

ANGLE_PARAMS = {"rock", "heading", "turn_per_pair", "regulator.delta_min", "regulator.delta_max",
                "regulator.integral_limit", "steering.max_turn"}


def _axis(name: str):
    if name in ANGLE_PARAMS:
        return (lambda v: math.degrees(v)), f"{name} (deg)"
    unit = {"hee": "m", "ab": "m", "move.duration": "s", "move.timing": "s", "scene.damping": "N m s/rad"}.get(name)
    return (lambda v: v), (f"{name} ({unit})" if unit else name)


def per_point(rows: list[dict]) -> dict[int, dict]:
    """Point -> {params, robust speed (worst good case; nan if any case is bad), fall fraction, invalid, n}."""
    groups: dict[int, list[dict]] = defaultdict(list)
    for r in rows:
        groups[int(r["point"])].append(r)
    out = {}
    for p, rs in groups.items():
        params = {k[len("param."):]: v for k, v in rs[0].items() if k.startswith("param.")}
        all_good = all(good(r) for r in rs)
        speeds = [r["speed_cm_s"] for r in rs if r.get("speed_cm_s") is not None]
        out[p] = {"params": params, "robust_speed": min(speeds) if all_good and speeds else math.nan,
                  "min_speed": min(speeds) if speeds else math.nan,
                  "fall_fraction": sum(1 for r in rs if r.get("fell") is True) / len(rs),
                  "invalid": any(r["status"] == "invalid" for r in rs), "failed": any(r["status"] in ("failed", "hung")
                                                                                     for r in rs),
                  "n": len(rs)}
    return out


def plot_sweep(folder: str | Path, x: str | None = None, y: str | None = None) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    rows = read_results(folder)
    if not rows:
        return []
    pts = per_point(rows)
    names = [k[len("param."):] for k in rows[0] if k.startswith("param.")]
    numeric = [n for n in names if all(isinstance(p["params"].get(n), (int, float)) and
                                       not isinstance(p["params"].get(n), bool) for p in pts.values())]
    x = x or (numeric[0] if numeric else None)
    y = y or next((n for n in numeric if n != x), None)
    written = []
    for kind in ("speed", "fall"):
        fig, ax = plt.subplots(figsize=(6.4, 4.8))
        if x is None:
            vals = [p["robust_speed"] if kind == "speed" else p["fall_fraction"] for p in pts.values()]
            ax.bar(range(len(vals)), [0 if math.isnan(v) else v for v in vals])
            ax.set_xlabel("point")
        elif y is None:
            fx, lx = _axis(x)
            ps = sorted(pts.values(), key=lambda p: p["params"][x])
            xs = [fx(p["params"][x]) for p in ps]
            if kind == "speed":
                ax.plot(xs, [p["min_speed"] for p in ps], "o--", color="0.6", label="worst case, any")
                ax.plot(xs, [p["robust_speed"] for p in ps], "o-", label="worst case, all cases good")
                ax.set_ylabel("speed (cm/s)")
                ax.legend()
            else:
                ax.plot(xs, [p["fall_fraction"] for p in ps], "o-", color="tab:red")
                ax.set_ylabel("fraction of cases that fell")
            ax.set_xlabel(lx)
        else:
            fx, lx = _axis(x)
            fy, ly = _axis(y)
            X = [fx(p["params"][x]) for p in pts.values()]
            Y = [fy(p["params"][y]) for p in pts.values()]
            if kind == "speed":
                good_pts = [(a, b, p["robust_speed"]) for a, b, p in zip(X, Y, pts.values())
                            if not math.isnan(p["robust_speed"])]
                bad_pts = [(a, b, p["min_speed"]) for a, b, p in zip(X, Y, pts.values())
                           if math.isnan(p["robust_speed"])]
                vmax = max([s for *_, s in good_pts + bad_pts if not math.isnan(s)], default=1.0)
                if good_pts:
                    sc = ax.scatter(*zip(*[(a, b) for a, b, _ in good_pts]), c=[s for *_, s in good_pts], s=90,
                                    cmap="viridis", vmin=0, vmax=vmax, edgecolors="k")
                    fig.colorbar(sc, ax=ax, label="robust speed (cm/s)")
                if bad_pts:
                    ax.scatter(*zip(*[(a, b) for a, b, _ in bad_pts]), s=90, facecolors="none", edgecolors="0.4",
                               label="a case fell, lost its amplitude or stopped")
                    ax.legend(loc="best", fontsize=8)
                for a, b, sp in good_pts + bad_pts:  # each point's worst-case speed, cm/s
                    if not math.isnan(sp):
                        ax.annotate(f"{sp:.2f}", (a, b), textcoords="offset points", xytext=(0, 9), ha="center",
                                    fontsize=7)
                ax.set_title("speed (cm/s): worst case over the perturbations")
            else:
                sc = ax.scatter(X, Y, c=[p["fall_fraction"] for p in pts.values()], cmap="Reds", vmin=0, vmax=1,
                                s=90, edgecolors="k")
                fig.colorbar(sc, ax=ax, label="fraction of cases that fell")
                inv = [(a, b) for a, b, p in zip(X, Y, pts.values()) if p["invalid"]]
                if inv:
                    ax.scatter(*zip(*inv), marker="x", color="k", s=60, label="refused (reach, regulation)")
                    ax.legend(loc="best", fontsize=8)
                ax.set_title("fall regions")
            ax.set_xlabel(lx)
            ax.set_ylabel(ly)
        fig.tight_layout()
        path = folder / f"{kind}_map.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    return written


__all__ = ["per_point", "plot_sweep"]
