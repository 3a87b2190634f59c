"""The comparison report of two runs (`rockwalk compare RUN_A RUN_B --out DIR`): metrics.json, overlay PNGs and a
self-contained report.html (the PNGs embedded as data URIs, no script, no external file: it opens from disk in
any browser with no server).

    metrics.json       twin.runs.compare's metrics (nan as null)
    rocking.png        phi of both runs against A's time (B shifted by the alignment), their difference below
    walk.png           both runs' apex paths and contact traces on the floor, the step turning points marked
    steps.png          per step: amplitude and arrival, step duration, step timing difference, apex step length
    report.html        the figures, the overall table and the per-step table

Matplotlib's Agg backend (no display).
"""
from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from twin.runs.compare import CompareConfig, compare_runs, jsonable  # noqa: E402
from twin.runs.folder import write_atomic  # noqa: E402

COLORS = ("k", "tab:red")


def _label(info: dict, which: str) -> str:
    w = info.get("world") or {}
    name = w.get("name") if isinstance(w, dict) else None
    kind = info.get("kind") or "run"
    return f"{which}: {Path(info['path']).name} ({kind}{', world: ' + name if name else ''})"


def plot_rocking(m: dict, path: Path) -> Path:
    oa, ob = m["_obs"]
    sa, sb = m["_steps"]
    off = m["alignment"]["offset_s"]
    fig, (ax, ad) = plt.subplots(2, 1, figsize=(11, 5.2), sharex=True, gridspec_kw={"height_ratios": [3, 1.3]})
    la, lb = _label(m["a"], "A"), _label(m["b"], "B")
    ax.plot(oa.t, np.degrees(oa.phi), color=COLORS[0], lw=1.0, label=la)
    ax.plot(ob.t - off, np.degrees(ob.phi), color=COLORS[1], lw=0.9, alpha=0.85, label=lb)
    ax.plot(sa.t_turn, np.degrees(np.sign(np.interp(sa.t_turn, oa.t, oa.phi)) * sa.arrival), "v", color=COLORS[0],
            ms=4)
    ax.plot(sb.t_turn - off, np.degrees(np.sign(np.interp(sb.t_turn, ob.t, ob.phi)) * sb.arrival), "^",
            color=COLORS[1], ms=4)
    ax.set_ylabel(f"phi ({m['source']}), deg")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"Rocking angle, B aligned to A ({m['alignment']['mode']}, offset {1e3 * off:.0f} ms); "
                 "markers: each step's turning point")
    ok = np.isfinite(ob.phi)
    d = oa.phi - np.interp(oa.t + off, ob.t[ok], ob.phi[ok], left=np.nan, right=np.nan)
    ad.plot(oa.t, np.degrees(d), color="tab:purple", lw=0.8)
    ad.axhline(0, color="gray", lw=0.6)
    ad.set_ylabel("A - B, deg")
    ad.set_xlabel("time (s, A's clock)")
    walk = oa.walk
    if walk.any():
        ax.set_xlim(float(oa.t[walk][0]) - 1.0, float(oa.t[walk][-1]) + 0.5)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_walk(m: dict, path: Path) -> Path:
    oa, ob = m["_obs"]
    sa, sb = m["_steps"]
    fig, ax = plt.subplots(figsize=(9, 5))
    for o, st, c, which in ((oa, sa, COLORS[0], "A"), (ob, sb, COLORS[1], "B")):
        w = o.walk
        ax.plot(o.contact[w, 0], o.contact[w, 1], color=c, lw=0.6, alpha=0.6, label=f"{which}: contact G")
        ax.plot(o.apex[w, 0], o.apex[w, 1], color=c, lw=1.4, ls="--", label=f"{which}: apex A'")
        ax.plot(st.centre[:, 0], st.centre[:, 1], "o", color=c, ms=3, label=f"{which}: disk centre at turning points")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"On the floor ({m['source']})")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_steps(m: dict, path: Path) -> Path:
    ps = m["per_step"]
    k = np.array([r["step"] for r in ps])

    def col(name):
        return np.array([r.get(name, math.nan) if r.get(name) is not None else math.nan for r in ps], dtype=float)

    fig, axs = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
    ax = axs[0, 0]
    for w, c in (("a", COLORS[0]), ("b", COLORS[1])):
        ax.plot(k, col(f"amplitude_deg_{w}"), "o-", color=c, ms=3, label=f"{w.upper()}: amplitude")
        ax.plot(k, col(f"arrival_deg_{w}"), "s:", color=c, ms=3, label=f"{w.upper()}: arrival")
    ax.set_ylabel("deg")
    ax.legend(fontsize=7)
    ax.set_title("amplitude (half-swing extreme), arrival (|phi| at the turning point)", fontsize=9)
    ax = axs[0, 1]
    for w, c in (("a", COLORS[0]), ("b", COLORS[1])):
        ax.plot(k, col(f"duration_s_{w}"), "o-", color=c, ms=3, label=w.upper())
    ax.set_ylabel("s")
    ax.set_title("step duration (half a rocking period)", fontsize=9)
    ax.legend(fontsize=7)
    ax = axs[1, 0]
    ax.plot(k, col("timing_diff_ms"), "o-", color="tab:purple", ms=3)
    ax.axhline(0, color="gray", lw=0.6)
    ax.set_ylabel("ms")
    ax.set_xlabel("step")
    ax.set_title("step timing difference (B later: positive)", fontsize=9)
    ax = axs[1, 1]
    for w, c in (("a", COLORS[0]), ("b", COLORS[1])):
        ax.plot(k, col(f"apex_step_mm_{w}"), "o-", color=c, ms=3, label=w.upper())
    ax.set_ylabel("mm")
    ax.set_xlabel("step")
    ax.set_title("apex displacement per step", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


#: the overall figures shown in the report's table: (key stem, label, unit)
TABLE = (("period_s", "rocking period", "s"), ("step_duration_s", "step duration", "s"),
         ("amplitude_deg", "amplitude (steady)", "deg"), ("arrival_deg", "arrival (steady)", "deg"),
         ("decay", "decay per half-swing", ""), ("relocation_deg", "relocation angle", "deg"),
         ("apex_step_mm", "apex step", "mm"), ("contact_step_mm", "contact step", "mm"),
         ("step_length_mm", "step length (centre, per step)", "mm"), ("heading_drift_deg", "heading drift", "deg"),
         ("event_lag_ms", "step zero after the turning point", "ms"),
         ("final_displacement_m", "displacement", "m"))
SINGLE = (("phi_rms_diff_deg", "phi rms difference", "deg"), ("theta_rms_diff_deg", "theta rms difference", "deg"),
          ("lag_ms", "lag of B (whole walk)", "ms"), ("step_timing_diff_ms_mean", "step timing difference, mean",
                                                     "ms"),
          ("step_timing_drift_ms_per_step", "step timing drift", "ms/step"),
          ("final_position_diff_m", "final position difference", "m"),
          ("apex_step_vector_diff_mm", "apex step vector difference", "mm"))


def _f(v, digits=4) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "&ndash;"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return html.escape(str(v))


def _img(path: Path, alt: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{data}"></figure>'


def render_html(m: dict, pngs: dict[str, Path]) -> str:
    j = jsonable(m)
    o = j["overall"]
    la, lb = _label(j["a"], "A"), _label(j["b"], "B")
    rows = "".join(f"<tr><td>{html.escape(lab)}</td><td>{unit}</td><td>{_f(o.get(k + '_a'))}</td>"
                   f"<td>{_f(o.get(k + '_b'))}</td><td>{_f(o.get(k + '_diff'))}</td></tr>" for k, lab, unit in TABLE)
    single = "".join(f"<tr><td>{html.escape(lab)}</td><td>{unit}</td><td colspan=3>{_f(o.get(k))}</td></tr>"
                     for k, lab, unit in SINGLE)
    cols = ("step", "t_a", "timing_diff_ms", "amplitude_deg_a", "amplitude_deg_b", "arrival_deg_a", "arrival_deg_b",
            "duration_s_a", "duration_s_b", "apex_step_mm_a", "apex_step_mm_b", "apex_step_diff_mm",
            "relocation_deg_a", "relocation_deg_b", "event_lag_ms_a", "event_lag_ms_b")
    head = "".join(f"<th>{c}</th>" for c in cols)
    body = "".join("<tr>" + "".join(f"<td>{_f(r.get(c))}</td>" for c in cols) + "</tr>" for r in j["per_step"])
    worlds = ""
    for which in ("a", "b"):
        w = j[which].get("world")
        if w:
            worlds += f"<p><b>{which.upper()}'s world</b> (differs from the twin): <code>" \
                      f"{html.escape(json.dumps(w))}</code></p>"
    figs = "".join(_img(p, name) for name, p in pngs.items())
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>rockwalk compare</title>
<style>
body{{font-family:sans-serif;max-width:1150px;margin:1em auto;color:#222}}
table{{border-collapse:collapse;font-size:13px;margin:0.5em 0}}
td,th{{border:1px solid #ccc;padding:2px 6px;text-align:right}} td:first-child{{text-align:left}}
img{{max-width:100%}} figure{{margin:0.5em 0}} code{{font-size:12px}}
</style></head><body>
<h1>Side by side: A against B</h1>
<p>{html.escape(la)}<br>{html.escape(lb)}</p>
<p>source: <b>{html.escape(j['source'])}</b> (true: the simulation's truth; est: the estimator's angles and the
commanded apex, what a live run has); alignment: {html.escape(j['alignment']['mode'])},
offset {_f(1e3 * j['alignment']['offset_s'])} ms; {o['steps_compared']} steps compared.</p>
{worlds}
<h2>Overall</h2>
<table><tr><th>figure</th><th>unit</th><th>A</th><th>B</th><th>B - A</th></tr>{rows}{single}</table>
<h2>Figures</h2>
{figs}
<h2>Step by step</h2>
<table><tr>{head}</tr>{body}</table>
<p>Made by <code>rockwalk compare</code> (twin/runs/compare.py, twin/runs/report.py).</p>
</body></html>
"""


def write_report(path_a, path_b, out, config: CompareConfig | None = None) -> dict:
    """Compare the runs and write the report folder `out` (module doc); returns the metrics (JSON-ready)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    m = compare_runs(path_a, path_b, config)
    pngs = {"rocking": plot_rocking(m, out / "rocking.png"), "walk": plot_walk(m, out / "walk.png"),
            "steps": plot_steps(m, out / "steps.png")}
    j = jsonable(m)
    write_atomic(out / "metrics.json", json.dumps(j, indent=2) + "\n")
    write_atomic(out / "report.html", render_html(m, pngs))
    return j


def chromium() -> str | None:
    """A Chromium (or Chrome) on PATH, or None."""
    import shutil

    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        exe = shutil.which(name)
        if exe:
            return exe
    return None


def render_in_chromium(report, png, *, width: int = 1280, height: int = 2400, timeout: float = 180.0) -> dict:
    """Open `report` (a report.html) in headless Chromium from disk, no server: a screenshot into `png` and the
    page's DOM as Chromium built it. Returns what it saw (the screenshot's size and contrast, the figures and
    tables in the DOM); RuntimeError if Chromium is missing or the page did not render (a blank screenshot, a
    figure of the file missing from the DOM)."""
    import re
    import subprocess

    import numpy as np
    from PIL import Image

    exe = chromium()
    if exe is None:
        raise RuntimeError("no chromium on PATH (Debian: apt-get install -y chromium)")
    report, png = Path(report), Path(png)
    url = report.resolve().as_uri()
    common = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", f"--window-size={width},{height}"]
    subprocess.run([*common, f"--screenshot={png}", url], check=True, capture_output=True, timeout=timeout)
    dom = subprocess.run([*common, "--dump-dom", url], check=True, capture_output=True, text=True,
                         timeout=timeout).stdout
    imgs_src = len(re.findall(r"<img\b", report.read_text()))
    imgs_dom = len(re.findall(r'<img\b[^>]*src="data:image/png;base64,', dom))
    a = np.asarray(Image.open(png).convert("L"), dtype=float)
    out = {"chromium": exe, "screenshot": str(png), "size": [int(a.shape[1]), int(a.shape[0])],
           "pixel_sd": float(a.std()), "dark_fraction": float(np.mean(a < 128)), "img_in_html": imgs_src,
           "img_in_dom": imgs_dom, "tables_in_dom": len(re.findall(r"<table\b", dom))}
    if out["pixel_sd"] < 5.0 or out["dark_fraction"] < 0.002:
        raise RuntimeError(f"the screenshot looks blank: {out}")
    if imgs_src == 0 or imgs_dom != imgs_src or out["tables_in_dom"] == 0:
        raise RuntimeError(f"Chromium's DOM lacks the report's figures or tables: {out}")
    return out


__all__ = ["chromium", "render_html", "render_in_chromium", "write_report"]
