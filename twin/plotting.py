"""Figures in the style of the paper: Fig. 3 (annulus and leaves), Fig. 10 (contact trace and A'_i), Fig. 5
(period against dihedral angle). matplotlib with the Agg backend (no display needed); imports no pybullet."""
from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from twin.model.kinematics import ConeKinematics  # noqa: E402
from twin.model.planner import GaitPlan  # noqa: E402


def _circle(ax, r, **kw):
    t = np.linspace(0, 2 * math.pi, 400)
    ax.plot(r * np.cos(t), r * np.sin(t), **kw)


def plot_annulus(ax, kin: ConeKinematics, h: float, n_leaves: int = 12, phi_max: float | None = None):
    """Fig. 3(c)/(d): the annulus about A' and leaves of the foliation (each a rotation of one leaf)."""
    rho_in, rho_out = kin.annulus(h)
    _circle(ax, rho_in, color="tab:blue", lw=1.5, label="inner circle (G = B)")
    _circle(ax, rho_out, color="tab:green", lw=1.5, label="outer circle (G = C)")
    lim = kin.max_rocking_angle(h) if phi_max is None else phi_max
    lim = min(lim * 0.97, math.radians(170))
    leaf = kin.leaf(np.array([0.0, 0.0, h]), 0.0, -lim, lim, n=301)
    pts = leaf.contact
    for k in range(n_leaves):
        a = 2 * math.pi * k / n_leaves
        c, s = math.cos(a), math.sin(a)
        ax.plot(c * pts[:, 0] - s * pts[:, 1], s * pts[:, 0] + c * pts[:, 1], color="0.4", lw=0.7,
                label="leaves" if k == 0 else None)
    ax.plot([0], [0], "k+", ms=10, label="A'")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"annulus and leaves (AB {kin.ab:.2f} m, hee {h:.2f} m)")
    ax.legend(loc="upper right", fontsize=7)


def plot_steps(ax, plan: GaitPlan, n_steps: int | None = 4, relative: bool = True):
    """Fig. 10: contact trace of the first steps and the apex feet A'_i (relative to A'_1)."""
    steps = plan.steps if n_steps is None else plan.steps[:n_steps]
    o = plan.waypoints[0, :2] if relative else np.zeros(2)
    for s in steps:
        g = s.contact - o
        ax.plot(g[:, 0], g[:, 1], lw=1.5, label=f"step {s.index + 1}" if n_steps and n_steps <= 8 else None)
        ax.annotate("", xy=g[-1], xytext=g[-2], arrowprops=dict(arrowstyle="->", lw=1))
    w = plan.waypoints[: len(steps) + 1, :2] - o
    ax.plot(w[:, 0], w[:, 1], "ko", ms=4, label="A'_i")
    if n_steps and n_steps <= 8:
        for i, p in enumerate(w[: len(steps)]):
            ax.annotate(f"A'{i + 1}", p, textcoords="offset points", xytext=(4, 4), fontsize=7)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=7, loc="best")


def plan_figure(plan: GaitPlan, kin: ConeKinematics, path: str, title: str = "") -> None:
    """Annulus and leaves (Fig. 3), the first four steps (Fig. 10), and the whole plan drawn along its heading."""
    fig = plt.figure(figsize=(13, 9))
    gs = fig.add_gridspec(2, 2, height_ratios=[1.25, 1])
    plot_annulus(fig.add_subplot(gs[0, 0]), kin, plan.spec.hee)
    ax = fig.add_subplot(gs[0, 1])
    plot_steps(ax, plan, n_steps=4)
    ax.set_title("first four steps and A'_i, relative to A'_1 (cf. paper Fig. 10)")
    ax = fig.add_subplot(gs[1, :])
    # whole plan in the walking frame: x along the initial heading, y to its left
    h = plan.spec.heading
    c, s = math.cos(h), math.sin(h)
    o = plan.waypoints[0, :2]

    def walk(p):
        d = np.asarray(p)[..., :2] - o
        return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)

    g = walk(plan.contact_trace())
    ax.plot(g[:, 0], g[:, 1], color="tab:orange", lw=0.8, label="contact G")
    w = walk(plan.waypoints)
    ax.plot(w[:, 0], w[:, 1], "k.-", lw=0.6, ms=4, label="apex foot A'_i")
    ax.set_aspect("equal")
    ax.set_xlabel("along the heading (m)")
    ax.set_ylabel("left of the heading (m)")
    ax.set_title(f"whole plan: {len(plan.steps)} steps, displacement {plan.displacement:.3f} m "
                 f"({plan.step_forward * 1000:.1f} mm/step, sweep {math.degrees(plan.sweep):.2f} deg/step)")
    ax.legend(fontsize=8, loc="upper left")
    ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def period_figure(rows, path: str, measured=None) -> None:
    """Fig. 5: period against the dihedral angle. rows: (alpha_deg, planar_s, model3d_s[, twin_s])."""
    rows = np.asarray(rows, dtype=float)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.plot(rows[:, 0], rows[:, 1], "-", label="planar rocker, Eq. (2) linearised (R 0.35, a 0.15)")
    ax.plot(rows[:, 0], rows[:, 2], "-", label="3D rigid body, linearised (CAD inertia)")
    if rows.shape[1] > 3:
        ax.plot(rows[:, 0], rows[:, 3], "o", label="PyBullet twin, free rocking")
    if measured is not None:
        m = np.asarray(measured, dtype=float)
        ax.plot(m[:, 0], m[:, 1], "ks", label="measured")
    ax.set_xlabel("dihedral angle alpha = gamma (deg)")
    ax.set_ylabel("period of small oscillations (s)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
