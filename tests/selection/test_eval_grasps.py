"""`eval grasps` on a couple of generated scenes: both halves, the table, the files."""

from __future__ import annotations

import json

import pytest

from llm_handover.evaluation import grasps as E


def test_eval_grasps_small_run(tmp_path):
    pytest.importorskip("llm_handover.datasets")
    res = E.run_eval(tmp_path, data=None, classes=["hammer", "toothbrush"], instances=1, poses=1, seed=0,
                     end_to_end=True)
    gt = res["ground_truth_inputs"]
    assert set(gt) == set(E.GT_METHODS)
    # hammer: 1 conventional easy case; toothbrush: 1 conventional complex + 1 unconventional
    assert gt["llm"]["all"]["n"] == 3
    assert gt["llm"]["conventional easy"]["n"] == 1 and gt["llm"]["unconventional"]["n"] == 1
    if res["end_to_end"]:
        assert set(res["end_to_end"]) == set(E.E2E_METHODS)
        assert res["end_to_end"]["llm"]["all"]["n"] == 3
    md = (tmp_path / "grasps.md").read_text()
    assert "Ground-truth inputs" in md and "LLM-nG" in md and "| Ours (LLM) |" in md
    js = json.loads((tmp_path / "grasps.json").read_text())
    assert js["kind"] == "grasps" and js["outcomes"]
    for o in js["outcomes"]:
        assert o["reason"] == "ok" or not o["success"]
    assert (tmp_path / "grasps.png").exists()


def test_human_part_labels_cover_the_paper_pairs():
    table, source = E.load_human_parts()
    from llm_handover.core.catalog import CLASS_PARTS, PAPER_PAIRS

    for p in PAPER_PAIRS:
        assert table[(p.object, p.task)] in CLASS_PARTS[p.object]
    assert source


def test_edgegrasp_only_row_scores_the_generators_best_grasp(tmp_path, monkeypatch):
    """The EdgeGrasp-only row takes what ``edgegrasp_best`` returns (here a stand-in: the antipodal
    generator's best, so no parameters are needed) and scores it; no grasp is a counted failure."""
    pytest.importorskip("llm_handover.datasets")
    from llm_handover import grasping
    from llm_handover.errors import NoFeasibleGraspError

    calls = []

    def stand_in(points, normals, table, seed=0, key=None):
        calls.append(key)
        return grasping.generate_grasps(points, normals, table, seed=seed).best

    monkeypatch.setattr(E, "edgegrasp_best", stand_in)
    res = E.run_eval(tmp_path / "a", data=None, classes=["hammer"], instances=1, poses=1, seed=0, end_to_end=True,
                     gt_methods=("planner", E.EDGEGRASP_ONLY), e2e_methods=("llm", E.EDGEGRASP_ONLY))
    row = res["ground_truth_inputs"][E.EDGEGRASP_ONLY]["all"]
    assert row["n"] == 1 and sorted(c[1] for c in calls) == ["e2e", "gt"]
    assert res["end_to_end"][E.EDGEGRASP_ONLY]["all"]["n"] == 1
    assert "EdgeGrasp only" in (tmp_path / "a" / "grasps.md").read_text()

    def none(*a, **k):
        raise NoFeasibleGraspError("stand-in: nothing", reason="vn_edgegrasp_low_score")

    monkeypatch.setattr(E, "edgegrasp_best", none)
    res = E.run_eval(tmp_path / "b", data=None, classes=["hammer"], instances=1, poses=1, seed=0, end_to_end=False,
                     gt_methods=("planner", E.EDGEGRASP_ONLY))
    out = [o for o in res["outcomes"] if o["method"] == E.EDGEGRASP_ONLY]
    assert len(out) == 1 and not out[0]["success"] and out[0]["reason"] == "no_feasible_grasp: vn_edgegrasp_low_score"


def test_eval_grasps_request_carries_the_referring_phrase_only_in_clutter():
    """A cluttered scene with two of the target's class: the request names which one, as ``eval
    handover`` does, and the task parser reads the phrase back; otherwise the request is the bare task."""
    from llm_handover.core.catalog import ObjectTask
    from llm_handover.reasoning import referring_from_task

    pair = ObjectTask(object="mug", task="drink coffee", group="conventional easy")
    assert E.task_text(pair) == "drink coffee"
    assert E.task_text(pair, {"referring": {"kind": None, "noun_phrase": "mug"}}) == "drink coffee"
    meta = {"referring": {"kind": "side", "value": "left", "noun_phrase": "mug on the left"}}
    text = E.task_text(pair, meta)
    assert "mug on the left" in text and "drink coffee" in text
    ref = referring_from_task(text, "mug")
    assert ref is not None and (ref.kind, ref.value) == ("side", "left")
