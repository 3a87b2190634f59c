"""The figures the README and docs quote are what the code gives now (scripts/make_figures.py).

- every number marked `<!--fig NAME.KEY:FMT-->` in a Markdown file equals docs/figures/figures.json's value
  formatted with FMT;
- figures.json holds, for every fast (model-only) figure, what the code computes now, and the committed tables
  (docs/figures/*.txt) are the code's tables;
- the slow figure (Fig. 5 with the twin) has its model columns recomputed and its twin column as recorded.
A claim cannot go stale: change the code and this fails until `python -m scripts.make_figures` is re-run and the
prose still reads true.
"""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from scripts import make_figures as mf

ROOT = Path(__file__).resolve().parents[2]
MARKER = mf.MARKER  # the marker syntax, one definition (scripts/make_figures.py rewrites what it marks)
# figures computed twice by the same code on one machine agree to the last bit; across machines (another BLAS,
# another CPU) the quadratures may differ in the last digits, far below every printed figure
REL = 1e-9


_markdown_files = mf.markdown_files


def _marks_in(text: str):
    """(figure, key, format, the number written right before the marker) for each marker in `text`."""
    out = []
    for m in MARKER.finditer(text):
        if text[max(0, m.start() - 1):m.start()] == "`":
            continue  # the marker shown as code (docs/ARCHITECTURE.md explains the syntax)
        num = mf.NUMBER_BEFORE.search(text[:m.start()])
        out.append((m.group(1), m.group(2), m.group(3), num.group(0) if num else None))
    return out


def _markers():
    return [(path.relative_to(ROOT).as_posix(), *mark) for path in _markdown_files()
            for mark in _marks_in(path.read_text())]


@pytest.fixture(scope="module")
def record():
    rec = mf.load_record()
    assert rec, "docs/figures/figures.json is missing: run python -m scripts.make_figures"
    return rec


@pytest.fixture(scope="module")
def fast_results():
    return {name: fig.make(False) for name, fig in mf.FIGURES.items() if not fig.slow}


def _close(a, b) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b))
    if isinstance(a, float) or isinstance(b, float):
        return math.isclose(float(a), float(b), rel_tol=REL, abs_tol=1e-12)
    return a == b


def test_every_registered_figure_is_recorded(record):
    assert sorted(record) == sorted(mf.FIGURES)
    for name, entry in record.items():
        for f in entry["files"]:
            assert (ROOT / f).is_file(), f"{name}: {f} listed but missing"


def test_fast_figures_are_current(record, fast_results):
    for name, res in fast_results.items():
        assert _close(mf._json_ready(res.values), record[name]["values"]), \
            f"{name}: the code gives other figures than docs/figures/figures.json: run python -m scripts.make_figures"
        if res.table is not None:
            assert (mf.FIG_DIR / f"{name}.txt").read_text() == res.table, f"{name}.txt is stale"


def test_readme_and_docs_numbers_are_the_recorded_figures(record):
    marks = _markers()
    assert len([m for m in marks if m[0] == "README.md"]) >= 10  # the README's quoted figures are marked
    bad = []
    for path, fig, key, fmt, shown in marks:
        if fig not in record or key not in record[fig]["values"]:
            bad.append(f"{path}: unknown figure value {fig}.{key}")
            continue
        want = format(record[fig]["values"][key], fmt)
        if shown != want:
            bad.append(f"{path}: {fig}.{key} is {want} now, the text says {shown}")
    assert bad == []


def test_fig5_table_model_columns_are_the_code_and_twin_column_the_record(record, fast_results):
    model_rows = fast_results["fig5_model"].values["rows"]
    twin = {r["tilt_deg"]: r["twin_period_s"] for r in record["fig5_period"]["values"]["twin_rows"]}
    rows = []
    for r in model_rows:
        row = dict(r)
        if r["tilt_deg"] in twin:
            row["twin_period_s"] = twin[r["tilt_deg"]]
        rows.append(row)
    from scripts.cmd_fig5 import table_lines

    assert (mf.FIG_DIR / "fig5_period.txt").read_text() == "\n".join(table_lines(rows, True)) + "\n"
    # and the recorded twin error figures follow from the recorded periods
    errs = [100 * (twin[r["tilt_deg"]] / r["model3d_period_s"] - 1) for r in model_rows if r["tilt_deg"] in twin]
    v = record["fig5_period"]["values"]
    assert v["twin_error_pct_abs_max"] == pytest.approx(max(abs(e) for e in errs), rel=REL)
    assert v["twin_error_pct_min"] == pytest.approx(min(errs), rel=REL)
    assert v["twin_error_pct_max"] == pytest.approx(max(errs), rel=REL)


def test_marker_parser_reads_the_number_before_it():
    text = ("walks **1.189<!--fig plan_row1.displacement_m:.3f--> m** and 7.5<!--fig plan_row1.leaf_gap_mm:.1f--> mm, "
            "within +1.44<!--fig fig5_period.twin_error_pct_worst:+.2f--> %; bare <!--fig a.b:.1f-->; "
            "as code `<!--fig NAME.KEY:FMT-->`")
    assert _marks_in(text) == [("plan_row1", "displacement_m", ".3f", "1.189"), ("plan_row1", "leaf_gap_mm", ".1f", "7.5"),
                               ("fig5_period", "twin_error_pct_worst", "+.2f", "+1.44"), ("a", "b", ".1f", None)]


def test_fill_text_rewrites_the_number_before_each_marker_from_the_record():
    rec = {"f": {"values": {"a": 1.23456, "n": 7}}}
    text = ("x 9.999<!--fig f.a:.3f--> m, -3<!--fig f.n:d--> steps, `<!--fig f.a:.1f-->` shown as code, "
            "2.0<!--fig f.zz:.1f--> unknown")
    new, missing = mf.fill_text(text, rec)
    assert new == ("x 1.235<!--fig f.a:.3f--> m, 7<!--fig f.n:d--> steps, `<!--fig f.a:.1f-->` shown as code, "
                   "2.0<!--fig f.zz:.1f--> unknown")
    assert missing == ["f.zz"]
    assert [m[3] for m in _marks_in(new)] == ["1.235", "7", "2.0"]
