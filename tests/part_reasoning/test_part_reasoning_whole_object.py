"""Issue 7: the whole visible object as one piece (a mug lying with its handle hidden behind its body) must
not be labelled with every part, and a lying bottle's cap is not expected to be its highest part."""

from __future__ import annotations

import pytest
from part_reasoning_scenes import render

from llm_handover.core.types import PartMask
from llm_handover.llm.offline.part_refinement import Layout, assign
from llm_handover.part_reasoning import refine_parts

MUG_PARTS = ["body", "handle", "rim"]
#: a mug body lying on its side, seen from above: 10 cm long, 8 cm across (compact, no handle in view)
LYING_MUG = (("body", -0.05, 0.05, 0.04, "cyl", 0.0),)


@pytest.fixture(scope="module")
def lying_mug():
    return render(LYING_MUG)


def test_a_compact_whole_object_does_not_claim_its_hidden_handle(lying_mug):
    whole = PartMask("handle", lying_mug.object_mask, score=0.5, source="geometric:chain")  # a tentative name
    r = refine_parts(lying_mug.frame, lying_mug.object_mask, [whole], "mug", MUG_PARTS)
    names = [p.name for p in r.parts]
    assert names == ["body+rim"], names
    assert "handle" not in "+".join(names)
    assert r.unidentified == ["handle"]
    step = [s for s in r.report if s.step == "missing" and s.part == "handle"]
    assert step and "hidden" in step[0].why
    assert r.mask_of("body+rim").mask.iou(lying_mug.object_mask) > 0.95


def test_a_tall_mug_lying_on_its_side_is_still_compact():
    """A mug 11 cm tall and 7 cm across (elongation ~1.6, a generated mug of the seed-11 set lying with its
    handle underneath) is still a compact object whose unseen handle is hidden, not merged into the body."""
    tall = render((("body", -0.055, 0.055, 0.035, "cyl", 0.0),))
    whole = PartMask("handle", tall.object_mask, score=0.5, source="geometric:chain")
    r = refine_parts(tall.frame, tall.object_mask, [whole], "mug", MUG_PARTS)
    assert [p.name for p in r.parts] == ["body+rim"] and r.unidentified == ["handle"]


def test_an_elongated_whole_object_keeps_the_merged_label():
    """A tool-like piece (16 cm long, 3 cm across) whose parts cannot be told apart stays one merged label:
    only a compact object's grip would stick out as its own piece."""
    rod = render((("handle", -0.08, 0.08, 0.015, "cyl", 0.0),))
    whole = PartMask("handle", rod.object_mask, score=0.5, source="geometric:chain")
    r = refine_parts(rod.frame, rod.object_mask, [whole], "screwdriver", ["handle", "shaft", "tip"])
    assert [p.name for p in r.parts] == ["handle+shaft+tip"] and not r.unidentified


# a bottle lying on its side (table frame: z up): its cap is at the end of the axis and no higher than
# the body, whose top is the highest point of the object
OBJECT = {"center": [0.0, 0.0, 0.03], "bounds_min": [-0.08, -0.031, 0.0], "bounds_max": [0.08, 0.031, 0.066],
          "axis": [1.0, 0.0, 0.0], "length": 0.16, "width": 0.062, "height_min": 0.0, "height_max": 0.066}
TABLE = {"normal": [0.0, 0.0, 1.0], "offset": 0.0, "frame": "world", "object_axis_to_up_cos": 0.12,
         "object_pose": "lying"}
CAP = {"name": "c0", "center": [0.067, 0.0, 0.025], "fraction_of_object": 0.176, "axial_min": 0.803,
       "axial_max": 1.0, "axial_center": 0.921, "length": 0.038, "width": 0.032, "thickness": 0.025,
       "height_center": 0.025, "height_max": 0.049}
BODY = {"name": "c1", "center": [-0.013, 0.0, 0.033], "fraction_of_object": 0.824, "axial_min": 0.0,
        "axial_max": 0.818, "axial_center": 0.418, "length": 0.13, "width": 0.061, "thickness": 0.031,
        "height_center": 0.033, "height_max": 0.066}


def test_a_lying_bottles_cap_is_named_by_its_place_not_its_height():
    layout = Layout(OBJECT, TABLE, ["cap", "neck", "body"], [])
    assert layout.lying_elongated
    low, high = dict(CAP, height_max=0.02), dict(CAP, height_max=0.066)
    assert layout.cost("cap", low) == pytest.approx(layout.cost("cap", high))  # no height cue when lying
    # the cap's place (the end of the axis, small) and the segmenter's tentative name decide, not its height
    assert assign(layout, [dict(CAP, segmenter_label="cap"), BODY], ["cap", "neck", "body"]) == ["cap", "body"]


def test_standing_objects_keep_the_top_part_height_cue():
    standing = dict(TABLE, object_axis_to_up_cos=0.97, object_pose="upright")
    layout = Layout(OBJECT, standing, ["cap", "neck", "body"], [])
    assert not layout.lying_elongated
    low, high = dict(CAP, height_max=0.02), dict(CAP, height_max=0.066)
    assert layout.cost("cap", low) > layout.cost("cap", high) + 0.2


# a spray bottle standing on the table (z up, 26 cm): two small clusters at its head -- the nozzle and the
# top of the shroud -- and, in another view, one hanging under the head (the trigger seen)
SPRAY = {"center": [0.0, 0.0, 0.12], "bounds_min": [-0.04, -0.03, 0.0], "bounds_max": [0.05, 0.03, 0.26],
         "axis": [0.0, 0.0, 1.0], "length": 0.26, "width": 0.07, "height_min": 0.0, "height_max": 0.26}
STANDING = {"normal": [0.0, 0.0, 1.0], "offset": 0.0, "frame": "world", "object_axis_to_up_cos": 0.99,
            "object_pose": "upright"}
HEAD_TOP = {"name": "c2", "center": [0.03, 0.0, 0.245], "fraction_of_object": 0.05, "axial_min": 0.93,
            "axial_max": 1.0, "axial_center": 0.965, "length": 0.02, "width": 0.02, "thickness": 0.015,
            "height_center": 0.245, "height_max": 0.258}
UNDER_HEAD = dict(HEAD_TOP, name="c3", center=[0.035, 0.0, 0.2], axial_min=0.7, axial_max=0.86, axial_center=0.78,
                  height_center=0.2, height_max=0.222)


def test_a_trigger_is_not_the_top_of_a_standing_spray_bottle():
    layout = Layout(SPRAY, STANDING, ["nozzle", "trigger", "body"], [])
    assert layout.cost("trigger", HEAD_TOP) > layout.cost("trigger", UNDER_HEAD) + 0.2
    # a cluster at the very top is left without the trigger's name rather than given it
    assert layout.cost("trigger", HEAD_TOP) > 0.55  # NONE_COST
    # lying on its side, height says nothing about the trigger
    lying = Layout(SPRAY, dict(STANDING, object_axis_to_up_cos=0.1, object_pose="lying"), ["nozzle", "trigger", "body"], [])
    assert lying.cost("trigger", HEAD_TOP) == pytest.approx(lying.cost("trigger", UNDER_HEAD))


# a screwdriver lying on the table, seen as two pieces of about equal size: which end is the handle?
SCREWDRIVER_OBJ = {"center": [0.0, 0.0, 0.012], "bounds_min": [-0.105, -0.014, 0.0], "bounds_max": [0.105, 0.014, 0.03],
                   "axis": [1.0, 0.0, 0.0], "length": 0.21, "width": 0.027, "height_min": 0.0, "height_max": 0.03}
LYING = {"normal": [0.0, 0.0, 1.0], "offset": 0.0, "frame": "world", "object_axis_to_up_cos": 0.1, "object_pose": "lying"}
THICK_END = {"name": "c0", "center": [-0.06, 0.0, 0.015], "fraction_of_object": 0.54, "axial_min": 0.0, "axial_max": 0.4,
             "axial_center": 0.2, "length": 0.08, "width": 0.021, "thickness": 0.009, "height_center": 0.015,
             "height_max": 0.03}
THIN_END = {"name": "c1", "center": [0.045, 0.0, 0.005], "fraction_of_object": 0.45, "axial_min": 0.4, "axial_max": 1.0,
            "axial_center": 0.72, "length": 0.13, "width": 0.007, "thickness": 0.003, "height_center": 0.005,
            "height_max": 0.01}


def test_a_shaft_is_the_thin_piece_even_when_the_segmenter_called_it_the_handle():
    """Session 7, seed-21 screwdriver_00_p1: both orientations of the axis fit handle/shaft equally, and the
    geometric stage's wrong tentative "handle" on the thin piece decided it. A connector is thin."""
    layout = Layout(SCREWDRIVER_OBJ, LYING, ["handle", "shaft", "tip"], [])
    assert layout.cost("shaft", THICK_END) > layout.cost("shaft", THIN_END) + 0.15
    labels = assign(layout, [dict(THICK_END, segmenter_label="tip"), dict(THIN_END, segmenter_label="handle")],
                    ["handle", "shaft", "tip"])
    assert labels == ["handle", "shaft"]
