"""Plots of a run folder (PNG, matplotlib's Agg backend: no display needed).

    rocking.png   the rocking angle against time, true and estimated, with the step zeros and the relocations
                  (the paper's Fig. 8)
    walk.png      the contact trace and the apex path on the floor, against the ideal chord-rule plan and the
                  model's prediction of the controller's gait (the paper's Fig. 10)
    steps.png     amplitude, step length and relocation angle per step
"""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from twin.runs.folder import RunFolder  # noqa: E402


def _walk_mask(run: RunFolder) -> np.ndarray:
    ph = run.signals.get("phase", [])
    return np.array([p in ("walk", "swing-up") for p in ph], dtype=bool)


def plot_rocking(run: RunFolder, path: Path) -> Path:
    s = run.signals
    t = s["t"]
    fig, ax = plt.subplots(figsize=(10, 3.6))
    if "true_phi" in s:
        ax.plot(t, np.degrees(s["true_phi"]), color="k", lw=1.0, label="true (twin)")
    ax.plot(t, np.degrees(s["est_phi"]), color="tab:blue", lw=0.8, alpha=0.8, label="estimated (UKF)")
    for e in run.events_of("relocation"):
        ax.axvspan(e["t_start"], e["t_start"] + e.get("duration", 0.4), color="tab:orange", alpha=0.15, lw=0)
    zs = run.events_of("zero_velocity")
    if zs:
        ax.plot([z["t_zero"] for z in zs], [math.degrees(z["phi"]) for z in zs], "v", color="tab:red", ms=4,
                label="step zero (forecast)")
    rock = run.config.get("gait", {}).get("rock")
    if rock:
        for sgn in (1, -1):
            ax.axhline(sgn * math.degrees(rock), color="gray", ls=":", lw=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("rocking angle phi (deg)")
    ax.set_title("Rocking angle (cf. paper Fig. 8); shaded: relocations")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_walk(run: RunFolder, path: Path, *, ideal=None, predicted=None) -> Path:
    s = run.signals
    fig, ax = plt.subplots(figsize=(9, 5))
    m = _walk_mask(run)
    if "true_contact_x" in s:
        ax.plot(s["true_contact_x"][m], s["true_contact_y"][m], color="tab:green", lw=0.8, label="contact G (twin)")
        ax.plot(s["true_apex_x"][m], s["true_apex_y"][m], color="tab:red", lw=1.0, label="apex A (twin)")
    rel = run.events_of("relocation")
    if rel:
        w = np.array([r["apex_end"] for r in rel])
        ax.plot(w[:, 0], w[:, 1], ".", color="darkred", ms=3, label="commanded apex after each relocation")
    if ideal is not None:
        ax.plot(ideal.waypoints[:, 0], ideal.waypoints[:, 1], "--", color="gray", lw=0.8, label="ideal plan: apex")
        tr = ideal.contact_trace()
        ax.plot(tr[:, 0], tr[:, 1], ":", color="gray", lw=0.6, label="ideal plan: contact")
    if predicted is not None and len(predicted.apex_trace):
        ax.plot(predicted.apex_trace[:, 0], predicted.apex_trace[:, 1], color="tab:purple", lw=0.7, alpha=0.8,
                label="predicted (3D model): apex")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("The walk on the floor (cf. paper Fig. 10)")
    ax.legend(loc="best", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_steps(run: RunFolder, path: Path) -> Path:
    summ = run.summary or {}
    rel = run.events_of("relocation")
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    amps = summ.get("amplitudes_deg") or []
    rock = run.config.get("gait", {}).get("rock")
    ax = axes[0]
    if amps:
        ax.plot(range(1, len(amps) + 1), amps, "o-", ms=3, label="true |phi| at the step zero")
    est = [math.degrees(z["amplitude"]) for z in run.events_of("zero_velocity") if z.get("phase") == "walk"]
    if est:
        ax.plot(range(1, len(est) + 1), est, "x", ms=4, label="estimated")
    if rock:
        r = math.degrees(rock)
        ax.axhspan(r - 1, r + 1, color="tab:green", alpha=0.15, label="commanded +- 1 deg")
    ax.set_ylabel("amplitude (deg)")
    ax.legend(fontsize=7)
    ax = axes[1]
    sl = summ.get("step_length_mm") or []
    if sl:
        ax.plot(range(2, len(sl) + 2), sl, "o-", ms=3)
    ax.set_ylabel("step length (mm)\n(half a pair)")
    ax = axes[2]
    if rel:
        ax.plot([r["index"] for r in rel], [math.degrees(r["delta"]) for r in rel], "o-", ms=3, label="delta")
        ax.plot([r["index"] for r in rel], [math.degrees(r["turn"]) for r in rel], "s", ms=3, label="turn")
    ax.set_ylabel("relocation (deg)")
    ax.set_xlabel("step")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_run(run_dir: str | Path, *, ideal=None, predicted=None) -> list[Path]:
    run_dir = Path(run_dir)
    run = RunFolder(run_dir)
    return [plot_rocking(run, run_dir / "rocking.png"),
            plot_walk(run, run_dir / "walk.png", ideal=ideal, predicted=predicted),
            plot_steps(run, run_dir / "steps.png")]


__all__ = ["plot_rocking", "plot_run", "plot_steps", "plot_walk"]
