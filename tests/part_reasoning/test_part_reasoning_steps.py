"""Each step of the 3D part reasoning on hand-made clouds with a known answer."""

from __future__ import annotations

import numpy as np
import pytest
from part_reasoning_scenes import render

from llm_handover.core.types import Mask, PartMask
from llm_handover.errors import EmptyMaskError, InputError
from llm_handover.llm.chat import FunctionModel
from llm_handover.llm.reasoner import LLMReasoner
from llm_handover.part_reasoning import PartReasoningConfig, refine_parts

NAMES = ["handle", "shaft", "tip"]


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def _no_llm() -> LLMReasoner:
    """A reasoner that fails the test if it is ever asked (cases geometry must settle)."""

    def fn(request):
        raise AssertionError("this case must be settled by geometry, but the reasoner was asked")

    return LLMReasoner(FunctionModel(fn, name="must-not-be-called"), retries=0)


# ------------------------------------------------------------------------------------------------ step 1(i)
def test_spilled_mask_is_trimmed_to_the_object(screwdriver):
    from scipy import ndimage

    spilled = ndimage.binary_dilation(screwdriver.gt["handle"].data, iterations=2)
    assert (spilled & ~screwdriver.object_mask.data).sum() > 50  # it really spills onto the table
    parts = [PartMask("handle", Mask(spilled)), screwdriver.part("shaft"), screwdriver.part("tip")]
    r = refine_parts(screwdriver.frame, screwdriver.object_mask, parts, "screwdriver", NAMES, _no_llm())
    handle = r.mask_of("handle").mask.data
    assert not (handle & ~screwdriver.object_mask.data).any()
    assert _iou(handle, screwdriver.gt["handle"].data) > 0.97
    steps = r.steps("refine.spill")
    assert len(steps) == 1 and steps[0].part == "handle" and "trimmed" in steps[0].change
    assert steps[0].decided_by == "geometry" and r.n_llm_calls == 0


def test_mask_mostly_outside_the_object_is_rejected(screwdriver):
    shifted = np.roll(screwdriver.gt["handle"].data, 60, axis=0)  # moved onto the table
    parts = [PartMask("handle", Mask(shifted)), screwdriver.part("shaft"), screwdriver.part("tip")]
    r = refine_parts(screwdriver.frame, screwdriver.object_mask, parts, "screwdriver", NAMES, _no_llm())
    assert any(s.change == "rejected the mask" and s.part == "handle" for s in r.steps("refine.spill"))
    # the handle then comes back as the only missing part with the only cluster: geometry, no call
    assert _iou(r.mask_of("handle").mask.data, screwdriver.gt["handle"].data) > 0.95
    assert r.n_llm_calls == 0


# ------------------------------------------------------------------------------------------------ step 2
def test_one_cluster_for_two_missing_parts_gets_a_merged_label(screwdriver):
    r = refine_parts(screwdriver.frame, screwdriver.object_mask, [screwdriver.part("handle")], "screwdriver",
                     NAMES, _no_llm())
    assert sorted(r.part_names) == ["handle", "shaft+tip"]
    assert _iou(r.mask_of("shaft+tip").mask.data, screwdriver.union("shaft", "tip")) > 0.9
    (step,) = r.steps("missing")
    assert step.part == "shaft+tip" and step.decided_by == "geometry" and "cannot tell" in step.why
    assert r.unidentified == [] and r.n_llm_calls == 0
    assert "shaft+tip" in r.geometries and r.geometries["shaft+tip"].frame == "world"


def test_one_missing_part_and_one_cluster_is_assigned_without_asking(screwdriver):
    parts = [screwdriver.part("handle"), screwdriver.part("shaft")]
    r = refine_parts(screwdriver.frame, screwdriver.object_mask, parts, "screwdriver", NAMES, _no_llm())
    assert _iou(r.mask_of("tip").mask.data, screwdriver.gt["tip"].data) > 0.8
    assert r.steps("missing")[0].decided_by == "geometry" and r.n_llm_calls == 0


UNIFORM_TIP = (("handle", -0.10, 0.0, 0.015, "cyl", 0.0), ("shaft", 0.0, 0.075, 0.004, "cyl", 0.0),
               ("tip", 0.075, 0.095, 0.004, "cyl", 0.0))


def test_no_cluster_left_means_unidentified():
    sc = render(UNIFORM_TIP)  # the tip continues the shaft with the same cross-section: nothing to split at
    merged = PartMask("shaft", Mask(sc.union("shaft", "tip")))  # the segmenter merged tip into shaft
    r = refine_parts(sc.frame, sc.object_mask, [sc.part("handle"), merged], "screwdriver", NAMES, _no_llm())
    assert r.unidentified == ["tip"]
    (step,) = r.steps("missing")
    assert step.part == "tip" and step.change == "left unidentified" and step.decided_by == "geometry"


def test_mask_merging_a_missing_part_is_split_where_its_cross_section_changes(screwdriver):
    merged = PartMask("handle", Mask(screwdriver.union("handle", "shaft")))  # shaft merged into the handle
    r = refine_parts(screwdriver.frame, screwdriver.object_mask, [merged, screwdriver.part("tip")], "screwdriver", NAMES)
    (step,) = [s for s in r.steps("missing") if s.change.startswith("split")]
    assert step.decided_by.startswith("missing_parts#1") and "cross-section" in step.why
    assert _iou(r.mask_of("handle").mask.data, screwdriver.gt["handle"].data) > 0.85
    assert _iou(r.mask_of("shaft").mask.data, screwdriver.gt["shaft"].data) > 0.6
    assert r.unidentified == [] and r.n_llm_calls == 1


def test_several_clusters_go_to_the_reasoner_which_uses_the_layout(screwdriver):
    r = refine_parts(screwdriver.frame, screwdriver.object_mask, [screwdriver.part("shaft")], "screwdriver", NAMES)
    assert r.n_llm_calls == 1
    assert _iou(r.mask_of("handle").mask.data, screwdriver.gt["handle"].data) > 0.95
    assert _iou(r.mask_of("tip").mask.data, screwdriver.gt["tip"].data) > 0.8
    assert {s.decided_by for s in r.steps("missing")} == {"missing_parts#1 (offline)"}
    assert r.calls[0]["kind"] == "missing_parts" and len(r.calls[0]["query"]["clusters"]) == 2


# ------------------------------------------------------------------------------------------------ step 1(ii)
def test_duplicate_label_is_resolved_to_the_missing_part(screwdriver):
    parts = [screwdriver.part("handle"), screwdriver.part("shaft"), screwdriver.part("tip", label="shaft")]
    r = refine_parts(screwdriver.frame, screwdriver.object_mask, parts, "screwdriver", NAMES)
    assert r.n_llm_calls == 1 and r.calls[0]["kind"] == "part_refinement"
    assert _iou(r.mask_of("tip").mask.data, screwdriver.gt["tip"].data) > 0.95
    assert _iou(r.mask_of("shaft").mask.data, screwdriver.gt["shaft"].data) > 0.95
    (step,) = r.steps("refine.duplicate")
    assert step.part == "tip" and "'shaft' -> 'tip'" in step.change and step.decided_by.startswith("part_refinement#1")


def test_overlap_of_rigid_parts_is_a_contradiction_that_gets_resolved(screwdriver):
    shaft = screwdriver.gt["shaft"].data
    cols = np.nonzero(shaft.any(axis=0))[0]
    far_half = shaft.copy()
    far_half[:, : (cols[0] + cols[-1]) // 2] = False
    tip_mask = screwdriver.gt["tip"].data | far_half  # the "tip" mask swallowed half of the shaft
    parts = [screwdriver.part("handle"), screwdriver.part("shaft"), PartMask("tip", Mask(tip_mask))]
    r = refine_parts(screwdriver.frame, screwdriver.object_mask, parts, "screwdriver", NAMES)
    (step,) = r.steps("refine.overlap")
    assert step.decided_by.startswith("part_refinement#") and "cannot overlap" in step.why
    final = [p.mask.data for p in r.parts]
    for a in range(len(final)):
        for b in range(a + 1, len(final)):
            assert not (final[a] & final[b]).any()


def test_region_parts_may_overlap_and_rigid_parts_may_not():
    from llm_handover.llm.offline.part_refinement import solve_dict

    def mask(label, axial, frac, mid):
        return {"id": mid, "label": label, "name": label, "center": [0, 0, 0.05 if label == "rim" else 0.03],
                "axial_center": axial, "fraction_of_object": frac, "height_max": 0.1 if label == "rim" else 0.09}

    obj = {"name": "object", "center": [0, 0, 0.05], "bounds_min": [-.05, -.05, 0], "bounds_max": [.05, .05, .1],
           "length": 0.1, "width": 0.09, "height_min": 0.0, "height_max": 0.1}
    table = {"normal": [0, 0, 1], "offset": 0.0, "frame": "world", "object_axis_to_up_cos": 1.0, "object_pose": "upright"}
    q = {"object_name": "mug", "part_names": ["body", "handle", "rim"], "object": obj, "table": table,
         "question": "overlap", "masks": [mask("rim", 0.95, 0.1, "contested"), mask("body", 0.5, 0.7, "other")],
         "parts": [], "missing_parts": ["handle"], "overlap_fraction": 0.9}
    assert solve_dict(q)["contradiction"] is False  # a rim is a region of the body
    q2 = dict(q, object_name="pan", part_names=["handle", "body"], missing_parts=[],
              masks=[mask("handle", 0.6, 0.3, "contested"), mask("body", 0.6, 0.7, "other")])
    a = solve_dict(q2)
    assert a["contradiction"] is True and a["labels"][0] in ("handle", "body")


# ------------------------------------------------------------------------------------------------ step 3
LONG_TIP = (("handle", -0.10, 0.0, 0.015, "cyl", 0.0), ("shaft", 0.0, 0.065, 0.004, "cyl", 0.0),
            ("tip", 0.065, 0.095, 0.0045, "flat", 0.0))


def test_significant_cluster_becomes_a_new_part():
    sc = render(LONG_TIP)
    parts = [sc.part("handle"), sc.part("shaft")]
    # the part list of this run names only handle and shaft (e.g. from task reasoning)
    r = refine_parts(sc.frame, sc.object_mask, parts, "screwdriver", ["handle", "shaft"])
    (step,) = r.steps("unlabelled")
    assert step.part == "tip" and step.change.startswith("added new part")
    assert step.decided_by.startswith("cluster_labelling#1")
    assert _iou(r.mask_of("tip").mask.data, sc.gt["tip"].data) > 0.8
    assert r.n_llm_calls == 1


def test_significant_cluster_continuing_a_part_extends_it(screwdriver):
    handle = screwdriver.gt["handle"].data.copy()
    cols = np.nonzero(handle.any(axis=0))[0]
    handle[:, cols[0] + (cols[-1] - cols[0]) * 2 // 3:] = False  # the segmenter found two thirds of the handle
    parts = [PartMask("handle", Mask(handle)), screwdriver.part("shaft"), screwdriver.part("tip")]
    r = refine_parts(screwdriver.frame, screwdriver.object_mask, parts, "screwdriver", NAMES)
    (step,) = r.steps("unlabelled")
    assert step.part == "handle" and step.change.startswith("extended")
    assert _iou(r.mask_of("handle").mask.data, screwdriver.gt["handle"].data) > 0.95
    assert r.n_llm_calls <= 1


def test_tiny_cluster_is_ignored_without_asking(screwdriver):
    handle = screwdriver.gt["handle"].data.copy()
    rows, cols = np.nonzero(handle)
    r0, c0 = int(rows.mean()), int(cols.min())
    handle[r0 - 4 : r0 + 4, c0 : c0 + 8] = False  # a small bite out of the handle's end, ~2% of the object
    parts = [PartMask("handle", Mask(handle)), screwdriver.part("shaft"), screwdriver.part("tip")]
    r = refine_parts(screwdriver.frame, screwdriver.object_mask, parts, "screwdriver", NAMES, _no_llm())
    assert r.n_llm_calls == 0
    assert all(s.decided_by == "geometry" for s in r.report)
    assert any("ignored" in s.change for s in r.steps("unlabelled")) or not r.steps("unlabelled")


# ------------------------------------------------------------------------------------------------ report, inputs
def test_report_records_every_change_and_the_call_that_decided_it(screwdriver):
    r = refine_parts(screwdriver.frame, screwdriver.object_mask, [screwdriver.part("shaft")], "screwdriver", NAMES)
    d = r.to_dict()
    assert d["n_llm_calls"] == 1 and d["calls"][0]["id"] == "missing_parts#1 (offline)"
    assert {s["decided_by"] for s in d["report"]} <= {"geometry", "missing_parts#1 (offline)"}
    md = r.report_markdown()
    assert "| missing | handle |" in md and "Reasoner calls: 1" in md
    assert set(d["timings_ms"]) == {"total", "reasoner", "geometry"}


def test_bad_inputs_raise_typed_errors(screwdriver):
    small = PartMask("handle", Mask(np.zeros((10, 10), bool) | True))
    with pytest.raises(InputError, match="mask is"):
        refine_parts(screwdriver.frame, screwdriver.object_mask, [small], "screwdriver", NAMES)
    with pytest.raises(EmptyMaskError, match="valid depth"):
        refine_parts(screwdriver.frame, Mask(np.zeros(screwdriver.frame.shape, bool)), [], "screwdriver", NAMES)
    with pytest.raises(InputError, match="duplicates"):
        refine_parts(screwdriver.frame, screwdriver.object_mask, [], "screwdriver", ["tip", "tip"])
    from llm_handover.errors import ConfigError

    with pytest.raises(ConfigError, match="spill_reject_fraction"):
        PartReasoningConfig(spill_reject_fraction=0.0)


def _toothbrush_query(cluster_width: float, cluster_thickness: float) -> dict:
    """A lying toothbrush (handle 0.31-1.0 of the axis, brush head 0-0.15) and one unlabelled cluster
    between them (0.145-0.313) touching both; numbers as the camera measures them (metres)."""
    obj = {"name": "object", "center": [0.012, -0.046, 0.01], "bounds_min": [-0.092, -0.061, 0.0],
           "bounds_max": [0.085, -0.03, 0.019], "axis": [0.99, -0.12, -0.02], "length": 0.178, "width": 0.0157,
           "height_min": 0.0, "height_max": 0.019}
    table = {"normal": [0, 0, 1], "offset": 0.0, "frame": "world", "object_axis_to_up_cos": 0.02,
             "object_pose": "lying"}
    handle = {"name": "handle", "center": [0.029, -0.048, 0.01], "axis": [0.99, -0.12, -0.03], "length": 0.123,
              "width": 0.0136, "thickness": 0.0034, "fraction_of_object": 0.82, "axial_min": 0.31,
              "axial_max": 1.0, "axial_center": 0.685, "height_center": 0.0097, "height_max": 0.0125}
    head = {"name": "brush head", "center": [-0.077, -0.036, 0.013], "axis": [0.99, -0.03, -0.17],
            "length": 0.027, "width": 0.0129, "thickness": 0.0073, "fraction_of_object": 0.087, "axial_min": 0.0,
            "axial_max": 0.15, "axial_center": 0.088, "height_center": 0.013, "height_max": 0.019}
    cluster = {"name": "u0", "id": "u0", "center": [-0.052, -0.038, 0.01], "axis": [0.99, -0.12, 0.05],
               "length": 0.030, "width": cluster_width, "thickness": cluster_thickness,
               "fraction_of_object": 0.086, "axial_min": 0.145, "axial_max": 0.313, "axial_center": 0.229,
               "height_center": 0.0097, "height_max": 0.0116,
               "touches": [{"part": "handle", "distance": 0.001}, {"part": "brush head", "distance": 0.001}],
               "touches_clusters": [], "segmenter_label": None}
    return {"object_name": "toothbrush", "part_names": ["handle", "brush head"], "object": obj, "table": table,
            "labelled_parts": [handle, head], "clusters": [cluster], "new_part_candidates": []}


def test_a_thin_neck_before_a_compact_head_is_the_handles():
    """With no connector among the parts, a grip runs up to the compact working end: the thin, flat neck
    between a toothbrush's handle and its brush head joins the handle (the head is only where the bristles
    are). A cluster as wide as the object there is not a grip's continuation and joins the head."""
    from llm_handover.llm.offline.cluster_labelling import solve_dict
    from llm_handover.llm.offline.part_refinement import Layout

    neck = solve_dict(_toothbrush_query(0.0083, 0.0027))
    assert neck["labels"][0]["part"] == "handle", neck["reasoning"]
    wide = solve_dict(_toothbrush_query(0.02, 0.009))
    assert wide["labels"][0]["part"] == "brush head", wide["reasoning"]
    q = _toothbrush_query(0.0083, 0.0027)
    assert Layout(q["object"], q["table"], q["part_names"], q["labelled_parts"]).long_grip
    # a connector (a screwdriver's shaft) keeps the grip at its end of the axis
    assert not Layout(q["object"], q["table"], ["handle", "shaft", "tip"], q["labelled_parts"]).long_grip


def test_the_whole_object_seen_as_one_piece_is_cut_where_its_cross_section_changes():
    """Nothing labelled and the whole object one cluster (DBSCAN radius wide enough to join a knife's
    handle and blade): the piece is cut where its cross-section changes (a round handle, a flat blade)
    and the reasoner names the two sides from their layout, instead of one merged 'handle+blade'."""
    from part_reasoning_scenes import render

    from llm_handover.part_reasoning import PartReasoningConfig

    knife = render((("handle", -0.09, 0.0, 0.011, "cyl", 0.0), ("blade", 0.0, 0.12, 0.012, "flat", 0.0)))
    r = refine_parts(knife.frame, knife.object_mask, [], "knife", ["handle", "blade"], None,
                     config=PartReasoningConfig(dbscan_eps_m=0.02))
    assert sorted(r.part_names) == ["blade", "handle"] and r.unidentified == []
    for name in ("handle", "blade"):
        assert _iou(r.mask_of(name).mask.data, knife.union(name)) > 0.9
    cut = r.steps("missing")[0]
    assert cut.change.startswith("cut the one unlabelled piece in two") and "factor" in cut.why
