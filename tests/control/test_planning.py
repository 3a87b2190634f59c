"""Where the controller plans its relocations (twin.control.config.ControllerConfig.planning): in the period of
the zero ("inline", the dry run's) or in a worker thread while the periods go on ("background", the live run's).
The plan is a function of the move and the held joints only, so both must make the same relocation; the
background one must not hold up the periods meanwhile."""
from __future__ import annotations

import pytest

from bridge.dry_run import DryRunConfig, run_dry
from twin.control.config import ControllerConfig
from twin.model.gait import GaitConfig
from twin.runs.folder import RunFolder


def _walk(tmp_path, planning: str):
    cfg = DryRunConfig(gait=GaitConfig(steps=3), predict=False, planning=planning)
    res = run_dry(cfg, tmp_path / planning, progress=False, plots=False)
    return res, RunFolder(tmp_path / planning)


def test_background_planning_makes_the_inline_relocation(tmp_path):
    inline, run_i = _walk(tmp_path, "inline")
    background, run_b = _walk(tmp_path, "background")
    ri, rb = inline.controller.relocations, background.controller.relocations
    assert len(ri) >= 2 and len(rb) >= 2
    # the first relocation: the same zero, the same target and path; its start the same unless the worker thread
    # was late for it (wall time against the twin's: a loaded machine), never earlier
    for key in ("index", "t_zero", "duration", "angle", "delta", "amplitude"):
        assert rb[0][key] == ri[0][key], key
    assert rb[0]["t_start"] >= ri[0]["t_start"]
    for key in ("apex_start", "apex_end", "pivot", "contact"):
        assert rb[0][key] == ri[0][key], key
    # inline, the relocation is logged in the period of its zero; in the background, in the period the plan is
    # taken up (its worker thread's timing: the same period or a later one), never after the move's start
    z_i = [e["t"] for e in run_i.events_of("zero_velocity")]
    rel_i = [e["t"] for e in run_i.events_of("relocation")]
    rel_b = [e["t"] for e in run_b.events_of("relocation")]
    assert rel_i[0] == z_i[0]
    assert run_b.events_of("zero_velocity")[0]["t"] <= rel_b[0] <= rb[0]["t_start"]
    assert background.controller.stopped_because == inline.controller.stopped_because == "steps"


def test_planning_mode_is_checked():
    assert ControllerConfig(planning="background").planning == "background"
    with pytest.raises(ValueError, match="planning"):
        ControllerConfig(planning="thread")
