"""``--grounding ask``: the evaluations run the service's exchange -- by name, and after an
AmbiguousTargetError the person points (the oracle pixel) and the pipeline runs again."""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover.core.catalog import ObjectTask
from llm_handover.core.types import Mask
from llm_handover.errors import AmbiguousTargetError, ConfigError, NoFeasibleGraspError
from llm_handover.io.scene import Scene


def _cluttered_case():
    from llm_handover.evaluation.grasps import CaseData

    m = np.zeros((40, 60), bool)
    m[10:30, 20:50] = True
    scene = Scene(frame=None, meta={"object": "mug", "instances": [{"visible_fraction": 1.0}] * 2}, object_mask=Mask(m))
    return CaseData("clutter_000_mug", "mug", scene, {}, neighbours_cam=np.zeros((1, 3)),
                    neighbours_visible_cam=np.zeros((1, 3)))


@pytest.fixture
def calls(monkeypatch):
    """Every run_pipeline call's target pixel; the first (by name) answers AmbiguousTargetError, the one
    with a pixel a typed failure of its own (so the test needs no scene to grasp)."""
    import llm_handover.pipeline as P

    seen = []

    def fake(scene, text, object_name=None, config=None, reasoner=None):
        seen.append(config.target_pixel)
        if config.target_pixel is None:
            raise AmbiguousTargetError("two objects are about equally likely to be the mug")
        raise NoFeasibleGraspError("no grasp", reason="after_pointing")

    monkeypatch.setattr(P, "run_pipeline", fake)
    return seen


@pytest.mark.parametrize("grounding", ["pipeline", "ask"])
def test_eval_grasps_asks_the_person_to_point_only_in_ask_mode(calls, grounding):
    from llm_handover.evaluation.grasps import oracle_target_pixel, run_e2e_case

    case = _cluttered_case()
    out = run_e2e_case(case, ObjectTask("mug", "drink", "conventional easy"), "handle", ["llm"], None,
                       grounding=grounding)
    if grounding == "pipeline":
        assert calls == [None] and not out[0].asked
        assert "AmbiguousTargetError" in out[0].reason
    else:  # asked, then run again with the pixel of the true target the person points at
        assert calls == [None, oracle_target_pixel(case.scene.object_mask.data)]
        assert out[0].asked and out[0].reason == "pipeline failed: no_feasible_grasp: after_pointing"


def test_eval_grasps_counts_the_asked_runs():
    from llm_handover.evaluation.grasps import Outcome, clutter_summary

    o = [Outcome("c", "mug", "drink", "conventional easy", "e2e", "llm", ok, "ok" if ok else "off_object: 0",
                 "handle", target_iou=0.9, asked=asked) for ok, asked in ((True, True), (True, False), (False, False))]
    s = clutter_summary(o)
    assert s["asked"] == 1 and s["success"] == 2


def test_eval_handover_rejects_an_unknown_grounding():
    from llm_handover.evaluation.handover import evaluate

    with pytest.raises(ConfigError, match="ask"):
        evaluate(mode="pipeline", grounding="guess", pairs=[ObjectTask("mug", "drink", "conventional easy")], per_task=1)


def test_eval_handover_report_counts_right_by_name_apart_from_the_asked():
    from llm_handover.evaluation.handover import Record, build_report
    from llm_handover.simulation import SimulationConfig

    recs = []
    for i, asked in enumerate((False, True)):
        r = Record(f"clutter_{i:03d}_mug", "mug", "drink", "conventional easy", True, True, None, n_objects=2,
                   target_visible_fraction=1.0, target_iou=0.9, asked=asked)
        recs.append(r)
    cl = build_report(recs, "pipeline", 1, SimulationConfig(), 1.0)["clutter"]
    assert cl["target_found"] == 2 and cl["asked"] == 1 and cl["right_by_name"] == 1


@pytest.mark.parametrize("grounding", ["pipeline", "ask"])
def test_eval_handover_asks_the_person_to_point_only_in_ask_mode(calls, monkeypatch, grounding):
    from types import SimpleNamespace

    import llm_handover.simulation as S
    from llm_handover.evaluation import handover as H

    monkeypatch.setattr(S, "as_sim_object", lambda loaded: None)
    H._PIPELINE_CACHE.clear()
    case = _cluttered_case()
    pair = ObjectTask("mug", "drink", "conventional easy")
    rec = H.run_pipeline_case(H.Case(pair, case.name, lambda: None), SimpleNamespace(scene=case.scene), True,
                              None, None, 0, grounding=grounding)
    assert rec.n_objects == 2 and not rec.success
    if grounding == "pipeline":
        assert calls == [None] and not rec.asked and rec.cause == "object_grounding"
    else:
        assert len(calls) == 2 and calls[1] is not None
        assert rec.asked and rec.cause == "no_diverse_grasps"
