"""Re-selection after a failed motion check: the selector's next-best candidate, its re-planned handover
pose, and ``simulate_result`` trying candidates until one can be executed."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from llm_handover.errors import InputError
from llm_handover.pipeline import (
    PipelineConfig,
    next_selection,
    run_pipeline,
    simulate_result,
    with_selection,
)


@pytest.fixture(scope="module")
def hammer_run(tmp_path_factory):
    from llm_handover.datasets import make_scene

    gen = make_scene("hammer", instance=1, pose=0, seed=3)
    run_dir = tmp_path_factory.mktemp("run")
    res = run_pipeline(gen.scene, "Hand me the hammer, I want to hit a nail", None, PipelineConfig(), run_dir=run_dir)
    return gen, res, run_dir


def test_next_selection_is_the_selectors_ranking_without_the_tried(hammer_run):
    _, res, _ = hammer_run
    # nothing tried: the selector's own choice (it is deterministic)
    assert next_selection(res, []).index == res.selection.index
    tried = [res.selection.index]
    while (nxt := next_selection(res, tried)) is not None:
        assert nxt.index not in tried and 0 <= nxt.index < len(res.candidates)
        assert nxt.grasp is res.candidates[nxt.index]
        assert nxt.part != "handle"  # never a grasp on the person's part
        tried.append(nxt.index)
    # it stops when only grasps on the handle are left, before the candidates run out
    assert 2 <= len(tried) < len(res.candidates)
    from llm_handover.selection.features import candidate_features

    feats = candidate_features(list(res.candidates), {}, res.part_points_cam)
    left = [i for i in range(len(res.candidates)) if i not in tried]
    assert any(feats[i].nearest_part == "handle" for i in left)


def test_with_selection_replans_the_handover_for_the_new_grasp(hammer_run):
    _, res, _ = hammer_run
    nxt = next_selection(res, [res.selection.index])
    out = with_selection(res, nxt)
    assert out.grasp is res.candidates[nxt.index] and out.selection.index == nxt.index
    cam2world = np.asarray(res.cam2world)
    grasp_world = out.grasp.transformed(cam2world, "world")
    assert np.allclose(np.asarray(out.handover.grasp.pose), np.asarray(grasp_world.pose))
    # the object rides rigidly in the hand: the handover pose moves the new grasp, not the old one
    assert not np.allclose(np.asarray(out.handover.grasp.pose), np.asarray(res.handover.grasp.pose))
    with pytest.raises(InputError, match="out of range"):
        with_selection(res, replace(nxt, index=len(res.candidates)))


def test_simulate_result_reselects_after_a_motion_failure(hammer_run, monkeypatch):
    import llm_handover.pipeline.execute as X
    from llm_handover.simulation import SimulationResult

    gen, res, run_dir = hammer_run
    first = res.selection.index
    executed = []
    collides = "the approach to the grasp collides: panda_hand penetrates the table"

    def fake_simulate_once(result, scene, out_dir, config=None):
        executed.append(result.selection.index)
        if result.selection.index == first:
            return SimulationResult(False, "motion_failure", 0.0, float("nan"), float("nan"), message=collides), {}
        return SimulationResult(True, None, 2.0, 0.05, 10.0), {}

    monkeypatch.setattr(X, "simulate_once", fake_simulate_once)
    out = simulate_result(res, gen.scene, run_dir)
    assert executed[0] == first and len(executed) == 2 and executed[1] != first
    assert out.selection.index == executed[1] and out.simulation.result.success
    assert out.to_json()["simulation"]["reselections"] == [{"index": first, "motion_failure": collides}]
    doc = json.loads((run_dir / "result.json").read_text())
    assert doc["grasp"]["index"] == executed[1] and doc["simulation"]["reselections"][0]["index"] == first

    # a budget of none: the failure stands
    executed.clear()
    out0 = simulate_result(res, gen.scene, None, max_reselections=0)
    assert executed == [first] and out0.simulation.result.failure_cause == "motion_failure"
    assert out0.simulation.reselections == ()


def test_execute_with_reselection_without_replanning_keeps_the_plan(hammer_run):
    from llm_handover.pipeline import execute_with_reselection

    _, res, _ = hammer_run
    first = res.selection.index
    seen = []

    def execute(r):
        seen.append(r.selection.index)
        return "collides" if r.selection.index == first else "ok"

    done, outcome, rejected = execute_with_reselection(
        res, execute, lambda o: "the approach collides" if o == "collides" else None, replan=False)
    assert outcome == "ok" and seen[0] == first and done.selection.index == seen[1] != first
    assert rejected == [{"index": first, "motion_failure": "the approach collides"}]
    assert done.handover is res.handover  # the caller plans the handover itself
