"""What the success rule admits (GT mode): the ceiling from best achievable clearance and constraint
feasibility, and the ``--pairs`` filter (known records, no simulation)."""

from __future__ import annotations

import pytest

from llm_handover.errors import InputError
from llm_handover.evaluation.handover import Record, build_report, markdown_report, rule_admits, select_pairs
from llm_handover.simulation import SimulationConfig


def _rec(sid, task, success, best, feasible, on=True):
    return Record(sid, "toothbrush", task, "conventional complex", on, success, None if success else "x",
                  best_clearance_m=best, plan_feasible=feasible)


def test_rule_admits_counts_the_possible_handovers_and_their_hsr():
    recs = [
        _rec("a", "brush teeth", True, 0.022, True),
        _rec("b", "brush teeth", False, 0.018, True),  # no grasp clears 2 cm
        _rec("c", "hammer", False, 0.07, False),  # constraints unsatisfiable
        _rec("d", "hammer", False, 0.05, True),  # admitted, failed
        _rec("e", "brush teeth", False, None, None),  # pipeline-mode record: not judged
        _rec("f", "brush teeth", True, 0.03, True, on=False),  # paper-rule run: not judged
    ]
    adm = rule_admits(recs, SimulationConfig())
    assert adm["n"] == 4 and adm["n_admitted"] == 2
    assert adm["hsr_admitted"] == pytest.approx(0.5) and adm["ceiling_hsr"] == pytest.approx(0.5)
    assert [r["scene_id"] for r in adm["no_grasp_clear"]] == ["b"]
    assert [r["scene_id"] for r in adm["constraints_unsatisfiable"]] == ["c"]
    md = markdown_report(build_report(recs, "gt", 5, SimulationConfig(), 1.0))
    assert "2 of 4 handovers are possible at all" in md and "best 18.0 mm" in md
    assert rule_admits([_rec("e", "t", False, None, None)], SimulationConfig()) is None


def test_select_pairs_filters_the_table_and_rejects_unknown_pairs():
    assert len(select_pairs(None)) == 15
    got = select_pairs("screwdriver,toothbrush/push pin into a hole")
    assert [(p.object, p.task) for p in got] == [("screwdriver", "screw"), ("screwdriver", "hammer"),
                                                 ("toothbrush", "push pin into a hole")]
    assert [p.object for p in select_pairs("spraying_bottle")] == ["spraying bottle"]
    with pytest.raises(InputError, match="not a pair of the table"):
        select_pairs("teapot")


def test_a_grasp_on_the_true_human_part_is_blamed_on_what_the_pipeline_saw():
    import numpy as np

    from llm_handover.evaluation.handover import on_true_human_part_cause

    body = np.array([[0.0, 0.0, 0.5], [0.01, 0.0, 0.5]])
    cap = np.array([[0.1, 0.0, 0.5]])
    assert on_true_human_part_cause([0.005, 0.0, 0.51], {"body": body, "cap": cap}, "body") == "human_part_blocked"
    # the pipeline saw the cap where the body is: a segmentation error
    assert on_true_human_part_cause([0.095, 0.0, 0.51], {"body": body, "cap": cap}, "body") == "part_segmentation"
    assert on_true_human_part_cause([0.0, 0.0, 0.5], {}, "body") == "part_segmentation"
