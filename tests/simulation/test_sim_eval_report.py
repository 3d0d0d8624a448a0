"""The handover evaluation's table and failure breakdown from known records (no simulation)."""

from __future__ import annotations

from llm_handover.evaluation.handover import (
    Record,
    build_report,
    gt_parts,
    hardware_pairs,
    markdown_report,
)
from llm_handover.simulation import SimulationConfig


def test_hardware_table_has_15_pairs_and_ground_truth():
    pairs = hardware_pairs()
    assert len(pairs) == 15
    assert sum(p.group == "unconventional" for p in pairs) == 3
    for p in pairs:
        humans, robots = gt_parts(p)
        assert humans and robots and humans[0] != robots[0]


def test_report_rates_and_breakdown():
    recs = []
    for i in range(5):
        recs.append(Record(f"mug_{i}", "mug", "drink", "conventional easy", True, True, None))
        recs.append(Record(f"mug_{i}", "mug", "drink", "conventional easy", False, i < 2,
                           None if i < 2 else "orientation", detail="upright 170 deg"))
    rep = build_report(recs, "gt", 5, SimulationConfig(), 1.0)
    assert rep["overall_hsr"] == {"constraints": 1.0, "paper_rule": 0.4}
    assert rep["failure_breakdown"]["paper_rule"]["orientation"] == 3
    assert sum(rep["failure_breakdown"]["constraints"].values()) == 0
    md = markdown_report(rep)
    assert "| conventional easy | mug | drink | 100% | 40% |" in md
    assert "mug_4" in md and "orientation" in md


def test_clutter_section_counts_disturbances_by_phase_and_refusals():
    from llm_handover.errors import TargetCoveredError
    from llm_handover.evaluation.handover import _upstream_failure

    def rec(i, ok, cause=None, shift=None, phase=None, carry=""):
        r = Record(f"clutter_{i:03d}_mug", "mug", "drink", "conventional easy", True, ok, cause, n_objects=3,
                   target_visible_fraction=1.0, target_iou=0.9, neighbour_shift_m=shift,
                   neighbour_disturbed_in=phase, carry_check=carry)
        return r

    recs = [rec(0, True, shift=0.0, carry="clear"), rec(1, True, shift=0.001, carry="lifted to 0.25 m (...)"),
            rec(2, False, "neighbour_disturbed", 0.05, "lift"), rec(3, True, shift=0.0)]
    covered = Record("clutter_004_stapler", "stapler", "staple", "conventional complex", True, False, None, n_objects=4,
                     target_visible_fraction=0.6, target_iou=None)
    _upstream_failure(covered, TargetCoveredError("another object lies on the stapler", 12))
    assert covered.cause == "target_covered"
    rep = build_report([*recs, covered], "pipeline", 1, SimulationConfig(), 1.0)
    cl = rep["clutter"]
    assert cl["n_simulated_with_neighbours"] == 4 and cl["neighbour_disturbed"] == 1
    assert cl["no_neighbour_collision_rate"] == 0.75 and cl["target_covered"] == 1
    assert cl["no_neighbour_collision_rate_strict"] == 3 / 5
    assert cl["disturbed_in"] == {"lift": 1} and cl["carry_lifted_higher"] == 1
    assert rep["failure_breakdown"]["constraints"]["target_covered"] == 1
    assert "refused because another object lies on the target: 1" in markdown_report(rep)


def test_clutter_section_counts_an_ambiguity_as_right_only_without_a_referring_phrase():
    from llm_handover.errors import AmbiguousTargetError
    from llm_handover.evaluation.handover import _clutter_record, _upstream_failure
    from llm_handover.io.scene import Scene

    recs = []
    for i, kind in enumerate((None, "side")):  # twins without a phrase / with "the mug on the left"
        meta = {"instances": [{"visible_fraction": 1.0}, {"visible_fraction": 1.0}],
                "referring": {"twins": [2], "kind": kind, "value": "left" if kind else None}}
        r = Record(f"clutter_{i:03d}_mug", "mug", "drink", "conventional easy", True, False, None)
        _clutter_record(r, Scene(frame=None, meta=meta))
        _upstream_failure(r, AmbiguousTargetError("two objects are about equally likely to be the mug"))
        recs.append(r)
    assert [r.ambiguity_is_right for r in recs] == [True, False]
    cl = build_report(recs, "pipeline", 1, SimulationConfig(), 1.0)["clutter"]
    assert cl["target_found"] == 0 and cl["right_or_correctly_ambiguous"] == 1
    assert cl["grounding_errors"]["AmbiguousTargetError"] == 2
