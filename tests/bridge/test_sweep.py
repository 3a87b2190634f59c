"""The sweep's pieces without a cluster: the sweep file and its runs, the output folder (resume, refusal of
another sweep's folder, a torn last line), the perturbed world, the robust objective, gait files written back.
The engine on a real Dask cluster: tests/bridge/test_sweep_engine.py."""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math

import numpy as np
import pytest

from bridge.sweep.design import RunSpec, specs, sweep_from_dict
from bridge.sweep.optimise import draw_cases, robust_value
from bridge.sweep.perturbation import Perturbation, world_scene
from bridge.sweep.store import RESULTS, ResultStore, good, read_results
from twin.model.gait import dump_gait, gait_names, load_gait
from twin.model.geometry import load_preset, load_preset_file
from twin.sim.scene_config import SceneConfig


def _cfg(**over):
    raw = {"sweep": {"gait": "default", "steps": 2}, "parameters": {"rock": [0.2, 0.25], "move.timing": [0.0, 0.1,
                                                                                                       0.2]},
           "perturbations": {"seed": [0, 1]}}
    for k, v in over.items():
        raw[k] = v
    return sweep_from_dict(raw)


def test_grid_is_every_combination_under_every_case_with_stable_ids():
    runs = specs(_cfg())
    assert len(runs) == 2 * 3 * 2
    assert len({r.run_id for r in runs}) == len(runs)
    combos = {(r.params["rock"], r.params["move.timing"], r.case_values["seed"]) for r in runs}
    assert len(combos) == 12
    r = next(r for r in runs if r.params == {"rock": 0.25, "move.timing": 0.1} and r.case_values["seed"] == 1)
    assert r.gait["rock"] == 0.25 and r.gait["move"]["timing"] == 0.1 and r.gait["steps"] == 2
    assert [s.run_id for s in specs(_cfg())] == [s.run_id for s in runs]  # the same file, the same runs
    assert RunSpec.from_dict(r.to_dict()) == r


def test_random_design_is_reproducible_and_within_its_ranges():
    par = {"rock": {"lo": 0.2, "hi": 0.3}, "move.path": ["arc", "chord"]}
    a = specs(_cfg(sweep={"gait": "default", "design": "random", "samples": 5, "seed": 3}, parameters=par))
    b = specs(_cfg(sweep={"gait": "default", "design": "random", "samples": 5, "seed": 3}, parameters=par))
    c = specs(_cfg(sweep={"gait": "default", "design": "random", "samples": 5, "seed": 4}, parameters=par))
    assert [r.params for r in a] == [r.params for r in b] != [r.params for r in c]
    assert all(0.2 <= r.params["rock"] <= 0.3 for r in a)


def test_digest_follows_what_the_run_runs_with():
    runs = specs(_cfg())
    other = specs(_cfg(sweep={"gait": "default", "steps": 4}))
    assert all(a.run_id == b.run_id and a.digest != b.digest for a, b in zip(runs, other))
    moved = specs(_cfg(sweep={"gait": "default", "steps": 2, "start_xy": [-0.8, -0.15]}))
    assert all(a.digest != b.digest and b.start_xy == [-0.8, -0.15] for a, b in zip(runs, moved))
    # the digest of a run without a start is what it was before the field existed (old folders still resume)
    body = {k: v for k, v in dataclasses.asdict(runs[0]).items() if k not in ("run_id", "point", "case", "start_xy")}
    assert body["gait"].pop("start_xy") is None  # nor the gait's own start (GaitConfig.start_xy) when it has none
    assert runs[0].digest == hashlib.sha1(json.dumps(body, sort_keys=True, default=str).encode()).hexdigest()[:12]


def test_start_xy_reaches_the_dry_run():
    from bridge.sweep.worker import dry_run_config

    run = specs(_cfg(sweep={"gait": "default", "steps": 2, "start_xy": [-0.8, -0.15]}))[0]
    assert dry_run_config(run).start_xy == (-0.8, -0.15)
    assert dry_run_config(specs(_cfg())[0]).start_xy is None
    # a gait with its own start: a different run (its digest), the start reaching the dry run through the gait
    own = specs(_cfg(sweep={"gait": "fast", "steps": 2}))[0]
    from twin.model.gait import load_gait

    assert tuple(own.gait["start_xy"]) == load_gait("fast").start_xy == (-0.92, -0.15)


@pytest.mark.parametrize("raw, words", [
    ({"parameters": {"rockk": [0.2]}}, "no field 'rockk'"),
    ({"parameters": {"move.speed": [1.0]}}, "no field 'speed'"),
    ({"parameters": {"scene.dampingg": [0.1]}}, "SceneConfig has no field"),
    ({"parameters": {"rock": 0.2}}, "non-empty list"),
    ({"perturbations": {"mass": [1.0]}}, "unknown key"),
    ({"perturbations": {"damping_scale": [-1.0]}}, "damping_scale"),
    ({"sweep": {"timeout": 0.0}}, "timeout"),
    ({"sweep": {"design": "latin"}}, "design"),
    ({"sweep": {"start_xy": [0.1]}}, "start_xy"),
    ({"sweep": {"start_xy": ["a", 0.0]}}, "start_xy"),
    ({"table": {}}, "unknown table"),
])
def test_bad_sweep_files_are_refused_naming_the_key(raw, words):
    with pytest.raises(ValueError, match=words):
        sweep_from_dict(raw)


def _row(spec, speed=1.0):
    return {"status": "ok", "speed_cm_s": speed, "fell": False, "amplitude_held": True, "stopped_because": "steps",
            "steps": 2, "wall_s": 1.0}


def test_store_resumes_with_the_runs_it_has_no_row_for(tmp_path):
    cfg = _cfg()
    runs = specs(cfg)
    out = tmp_path / "sw"
    with ResultStore(out, {"kind": "sweep"}, runs, list(cfg.parameters)) as st:
        for s in runs[:5]:
            st.record(s, 1, _row(s))
    with ResultStore(out, {"kind": "sweep"}, runs, list(cfg.parameters)) as st:
        assert [s.run_id for s in st.pending()] == [s.run_id for s in runs[5:]]
    rows = read_results(out)
    assert [r["run_id"] for r in rows] == [s.run_id for s in runs[:5]]
    assert rows[0]["param.rock"] == 0.2 and rows[0]["fell"] is False and good(rows[0])


def test_store_retries_a_failed_run_on_resume_numbering_its_attempts_on(tmp_path):
    cfg = _cfg()
    runs = specs(cfg)
    out = tmp_path / "sw"
    hung = {"status": "hung", "message": "no result within 1 s of wall time (killed)"}
    with ResultStore(out, {"kind": "sweep"}, runs, list(cfg.parameters)) as st:
        st.record(runs[0], 1, _row(runs[0]))
        for n in (1, 2):
            st.attempt(runs[1], n, hung)
        st.record(runs[1], 2, hung)
        st.attempt(runs[2], 1, {"status": "failed", "message": "exit code 1"})  # killed before its retry
    with ResultStore(out, {"kind": "sweep"}, runs, list(cfg.parameters)) as st:
        todo = [s.run_id for s in st.pending()]
        assert runs[1].run_id in todo and runs[2].run_id in todo and runs[0].run_id not in todo
        assert st.failed() == [runs[1].run_id]
        assert st.tries == {runs[1].run_id: 2, runs[2].run_id: 1}
        st.attempt(runs[1], 3, _row(runs[1]))
        st.record(runs[1], 3, _row(runs[1]))  # the retry walked: its row replaces the hung one
    rows = read_results(out)
    assert [r["run_id"] for r in rows] == [runs[0].run_id, runs[1].run_id]  # still one row per run
    assert rows[1]["status"] == "ok" and rows[1]["attempts"] == 3
    with ResultStore(out, {"kind": "sweep"}, runs, list(cfg.parameters)) as st:
        assert runs[1].run_id not in [s.run_id for s in st.pending()] and st.failed() == []
        assert st.tries[runs[1].run_id] == 3


def test_store_drops_a_torn_last_line_and_refuses_another_sweep(tmp_path):
    cfg = _cfg()
    runs = specs(cfg)
    out = tmp_path / "sw"
    with ResultStore(out, {"kind": "sweep"}, runs, list(cfg.parameters)) as st:
        for s in runs[:2]:
            st.record(s, 1, _row(s))
    path = out / RESULTS
    path.write_text(path.read_text() + "p0002-c00,2,0,ok,1,0.2")  # the machine went down mid-write
    with ResultStore(out, {"kind": "sweep"}, runs, list(cfg.parameters)) as st:
        assert len(st.rows) == 2 and len(st.pending()) == len(runs) - 2
    assert path.read_text().endswith("\n")
    other = specs(_cfg(sweep={"gait": "default", "steps": 4}))
    with pytest.raises(ValueError, match="different sweep"):
        ResultStore(out, {"kind": "sweep"}, other, list(cfg.parameters))


def test_perturbed_world_has_the_asked_mass_properties(tmp_path):
    nominal = SceneConfig()
    p = Perturbation(damping_scale=1.2, ab_offset=-0.02, mass_scale=1.1, inertia_scale=0.9, com_shift=0.015)
    w = world_scene(nominal, 1.35, p, tmp_path)
    assert w.ab == pytest.approx(1.33) and w.damping == pytest.approx(1.2 * nominal.damping)
    a, b = load_preset(nominal.preset), load_preset_file(w.preset)
    assert b.geometry == a.geometry
    assert b.mass.mass == pytest.approx(1.1 * a.mass.mass)
    np.testing.assert_allclose(b.mass.inertia_matrix, 0.99 * a.mass.inertia_matrix, rtol=1e-12)
    moved = b.mass.com_vec - a.mass.com_vec  # along the rod, towards the apex
    np.testing.assert_allclose(moved, 0.015 * a.geometry.rod_direction, atol=1e-12)
    assert world_scene(nominal, 1.35, Perturbation(), None) == dataclasses.replace(nominal, ab=1.35)
    with pytest.raises(ValueError, match="folder"):
        world_scene(nominal, 1.35, Perturbation(mass_scale=1.1), None)
    with pytest.raises(ValueError, match="mass_scale"):
        Perturbation(mass_scale=0.0)


def test_robust_value_is_the_worst_case_with_bad_cases_at_zero():
    rows = [{"status": "ok", "speed_cm_s": s, "fell": False, "amplitude_held": True, "stopped_because": "steps"}
            for s in (2.0, 1.5, 3.0)]
    assert robust_value(rows, 0.0) == (1.5, 0)
    assert robust_value(rows, 0.5) == (2.0, 0)
    rows[2] = dict(rows[2], fell=True)
    assert robust_value(rows, 0.0) == (0.0, 1)


def test_drawn_cases_start_nominal_and_differ_by_seed():
    a, b = draw_cases(3, 0, 100), draw_cases(3, 1, 200)
    assert a[0]["damping_scale"] == 1.0 and a[0]["mass_scale"] == 1.0 and a[0]["seed"] == 100
    assert [c["seed"] for c in b] == [200, 201, 202]
    assert a[1]["damping_scale"] != b[1]["damping_scale"]


@pytest.mark.parametrize("name", gait_names())
def test_gait_written_back_loads_equal(tmp_path, name):
    g = load_gait(name)
    g2 = g.with_(rock=0.3, move=dataclasses.replace(g.move, timing=0.123456789))
    path = tmp_path / "g.toml"
    path.write_text(dump_gait(g2, "a header\nof two lines"))
    assert load_gait(path) == g2
    assert path.read_text().startswith("# a header\n# of two lines\n")
    assert f"# {math.degrees(0.3):.3f} deg" in path.read_text()


def test_violation_is_zero_only_for_a_good_run_and_grows_with_the_miss():
    from bridge.sweep.optimise import violation

    rock, tol = math.radians(14.0), math.radians(1.0)
    ok = {"status": "ok", "speed_cm_s": 1.0, "fell": False, "amplitude_held": True, "stopped_because": "steps",
          "steps": 16, "amplitude_deg_mean": 14.2, "amplitude_deg_sd": 0.5}
    assert violation(ok, rock, 16, tol) == 0.0
    off = dict(ok, amplitude_held=False, amplitude_deg_mean=16.0, amplitude_deg_sd=1.5)
    assert violation(off, rock, 16, tol) == pytest.approx((2.0 - 1.0) + (1.5 - 1.0))
    further = dict(off, amplitude_deg_mean=18.0)
    assert violation(further, rock, 16, tol) > violation(off, rock, 16, tol)
    fell = dict(ok, fell=True, stopped_because="fall", steps=4)
    assert violation(fell, rock, 16, tol) == pytest.approx(10.0 + 10.0 * 12 / 16)
    assert violation({"status": "hung"}, rock, 16, tol) > violation(fell, rock, 16, tol)
