"""compare: a run against itself is the same everywhere; against a "real" run with twice the damper, the
differences the damper makes show (each half-swing keeps less of the amplitude, the regulator relocates more),
and the report folder is complete and self-contained."""
from __future__ import annotations

import json
import re

import pytest

from twin.runs.compare import CompareConfig, compare_runs, jsonable
from twin.runs.report import chromium, render_in_chromium, write_report


def test_a_run_against_itself_differs_nowhere(twin_run):
    m = jsonable(compare_runs(twin_run, twin_run, CompareConfig(align="steps")))
    o = m["overall"]
    # the refined alignment finds the offset to a few microseconds (the correlation's parabola on a 1 ms grid)
    assert abs(m["alignment"]["offset_s"]) < 1e-5
    assert o["phi_rms_diff_deg"] == pytest.approx(0.0, abs=1e-4)
    assert abs(o["lag_ms"]) < 0.5 and abs(o["step_timing_diff_ms_mean"]) < 0.5
    assert o["final_position_diff_m"] == 0.0 and o["period_s_diff"] == 0.0


def test_twice_the_damping_shows_as_decay_and_regulation(damped_run, twin_run):
    m = jsonable(compare_runs(damped_run, twin_run, CompareConfig(source="true")))
    o = m["overall"]
    assert m["alignment"]["mode"] == "steps" and o["steps_compared"] >= 5
    # the damped world keeps less of each free half-swing (arrival over the last extreme)
    assert o["decay_a"] < o["decay_b"] - 0.1
    assert o["arrival_deg_a"] < o["arrival_deg_b"] - 1.0
    # and the controller answers the lost amplitude with larger relocations
    assert o["relocation_deg_a"] > o["relocation_deg_b"] + 1.0


def test_the_report_folder_is_self_contained(damped_run, twin_run, tmp_path):
    out = tmp_path / "report"
    j = write_report(damped_run, twin_run, out)
    for name in ("report.html", "metrics.json", "rocking.png", "walk.png", "steps.png"):
        assert (out / name).stat().st_size > 1000
    assert json.loads((out / "metrics.json").read_text())["overall"] == j["overall"]
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 3
    # nothing it needs from elsewhere: no link, script or image by address
    assert not re.search(r"(src|href)=\"(?!data:)", html) and "<script" not in html
    assert "damping 2x" in html and len(j["per_step"]) == j["overall"]["steps_compared"]


@pytest.mark.skipif(chromium() is None, reason="no chromium on PATH (apt-get install -y chromium)")
def test_the_report_renders_in_headless_chromium(damped_run, twin_run, tmp_path):
    """Opened from disk with no server, the report shows: a screenshot that is not blank, and Chromium's DOM holds
    each of its three figures (decoded data URIs) and its two tables."""
    out = tmp_path / "report"
    write_report(damped_run, twin_run, out)
    seen = render_in_chromium(out / "report.html", tmp_path / "shot.png", height=1600)
    assert seen["img_in_dom"] == 3 and seen["tables_in_dom"] == 2 and seen["size"] == [1280, 1600]
