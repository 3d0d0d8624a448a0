"""Cluttered scenes: placement, per-instance ground truth, the scene folder and the single-object counterpart."""

from __future__ import annotations

import json

import numpy as np
import pytest

from llm_handover.datasets.clutter import ClutterConfig, make_clutter_scene, read_instance_image, write_clutter_scene
from llm_handover.errors import InputError


@pytest.fixture(scope="module")
def scene3():
    return make_clutter_scene(1, seed=9, config=ClutterConfig(n_objects=(3, 3), touch_p=1.0))


def test_instances_and_target_ground_truth(scene3):
    cs = scene3
    m = cs.gs.scene.meta
    assert m["clutter"]["n_objects"] == 3 and len(m["instances"]) == 3
    assert m["instances"][0]["target"] and m["instances"][0]["class"] == m["object"]
    # touch_p = 1: every distractor within 2 mm of an object placed before it
    assert all(p["touching"] and p["gap_m"] <= 0.002 for p in m["clutter"]["placements"])
    # the target's mask is instance 1 of the instance image; visible pixels match the records
    assert np.array_equal(cs.gs.scene.object_mask.data, cs.instance_image == 1)
    for r in m["instances"]:
        assert r["pixels"] == int((cs.instance_image == r["id"]).sum()) <= r["unoccluded_pixels"]
    union = np.zeros_like(cs.instance_image, bool)
    for mk in cs.gs.scene.part_masks.values():
        union |= mk.data
    assert np.array_equal(union, cs.gs.scene.object_mask.data)


def test_scene_folder_and_simulation_neighbours(scene3, tmp_path):
    from llm_handover.simulation.execute import as_sim_object

    d = write_clutter_scene(scene3, tmp_path / "s")
    assert np.array_equal(read_instance_image(d), scene3.instance_image)
    meta = json.loads((d / "meta.json").read_text())
    for r in meta["instances"][1:]:
        assert any((d / r["mesh_dir"]).glob("*.ply"))
    sim = as_sim_object(d)
    assert len(sim.neighbours) == 2 and {n.object_class for n in sim.neighbours} == {r["class"] for r in meta["instances"][1:]}


def test_alone_is_the_same_target_without_distractors(scene3):
    solo = make_clutter_scene(1, seed=9, config=ClutterConfig(n_objects=(3, 3), touch_p=1.0), alone=True)
    assert solo.gs.scene.meta["object"] == scene3.gs.scene.meta["object"]
    assert np.allclose(solo.gs.object2world, scene3.gs.object2world)
    assert np.allclose(solo.gs.scene.frame.cam2world, scene3.gs.scene.frame.cam2world)
    assert len(solo.gs.scene.meta["instances"]) == 1
    # nothing occludes the target when it is alone
    assert solo.gs.scene.object_mask.area >= scene3.gs.scene.object_mask.area


def test_bad_config_is_refused():
    with pytest.raises(InputError, match="n_objects"):
        ClutterConfig(n_objects=(1, 3))


def test_target_pixel_argument():
    from llm_handover.core.text import parse_target_pixel

    assert parse_target_pixel("320,240") == (320, 240)
    assert parse_target_pixel(None) is None
    with pytest.raises(InputError, match="--target-pixel must be two integers"):
        parse_target_pixel("320", "--target-pixel")
    with pytest.raises(InputError, match="target_pixel '-1,4' is outside the image"):
        parse_target_pixel("-1,4")


def test_a_twin_scene_carries_a_true_referring_phrase():
    """Scene 23 of seed 8181 holds two hammers; the phrase written for the target holds by ground truth."""
    from llm_handover.datasets.clutter import make_clutter_scene

    cs = make_clutter_scene(23, seed=8181)
    m = cs.gs.scene.meta
    ref = m["referring"]
    assert ref["twins"] and all(m["instances"][k - 1]["class"] == m["object"] for k in ref["twins"])
    assert [ref["kind"], ref["value"]] in ref["holds"]
    cols = {k: np.nonzero(cs.instance_image == k)[1].mean() for k in (1, *ref["twins"])}
    if ["side", "right"] in ref["holds"]:
        assert all(cols[1] > cols[k] for k in ref["twins"])
    assert ref["noun_phrase"] == "hammer" if ref["kind"] is None else ref["value"] in ref["noun_phrase"]
