"""Stage-(a) part segmenters: geometric on analytic tools, gt, gt-degraded corruptions, vlpart, geometry."""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover.core.types import Mask, PartMask
from llm_handover.errors import BackendUnavailableError, ConfigError, InputError
from llm_handover.perception.object_segmentation import segment_object
from llm_handover.perception.parts import (
    ERROR_KINDS,
    PART_SEGMENTERS,
    DegradeConfig,
    degrade_parts,
    part_geometries,
    resolve_part_names,
    segment_parts,
)


@pytest.fixture(scope="module")
def hammer_seg(hammer_scene):
    return segment_object(hammer_scene.frame, "hammer")


def _best(parts, gt):
    return max((p.mask.iou(gt) for p in parts), default=0.0)


def test_geometric_splits_a_hammer_at_the_cross_section_jump(hammer_scene, hammer_seg):
    parts = segment_parts(hammer_scene.frame, hammer_seg, "hammer", backend="geometric")
    assert len(parts) == 2
    for name in ("handle", "head"):
        assert _best(parts, hammer_scene.part_masks[name]) > 0.9
    named = {p.name: p for p in parts}
    assert set(named) == {"handle", "head"}  # tentative names from general cues
    assert named["handle"].mask.iou(hammer_scene.part_masks["handle"]) > 0.9
    assert all(p.source.startswith("geometric") for p in parts)
    # masks tile the object mask and stay inside it
    union = np.zeros(hammer_scene.frame.shape, bool)
    for p in parts:
        assert not (p.mask.data & ~hammer_seg.mask.data).any()
        assert not (union & p.mask.data).any()
        union |= p.mask.data
    assert np.array_equal(union, hammer_seg.mask.data)


def test_geometric_finds_a_mug_handle_as_a_protrusion(mug_scene):
    seg = segment_object(mug_scene.frame, "mug")
    parts = segment_parts(mug_scene.frame, seg, "mug", backend="geometric")
    prot = [p for p in parts if p.source == "geometric:protrusion"]
    assert len(prot) == 1 and prot[0].name == "handle"
    assert prot[0].mask.iou(mug_scene.part_masks["handle"]) > 0.6
    assert _best(parts, mug_scene.part_masks["body"]) > 0.9


def test_geometric_is_deterministic_and_rejects_unknown_options(hammer_scene, hammer_seg):
    a = segment_parts(hammer_scene.frame, hammer_seg, "hammer", backend="geometric")
    b = segment_parts(hammer_scene.frame, hammer_seg, "hammer", backend="geometric")
    assert [p.name for p in a] == [p.name for p in b]
    assert all(np.array_equal(x.mask.data, y.mask.data) for x, y in zip(a, b))
    with pytest.raises(ConfigError, match="unknown geometric part option"):
        segment_parts(hammer_scene.frame, hammer_seg, "hammer", backend="geometric", slices=3)


def test_gt_backend_returns_ground_truth(hammer_scene, hammer_seg):
    parts = segment_parts(hammer_scene.frame, hammer_seg, "hammer", backend="gt", scene=hammer_scene)
    assert [p.name for p in parts] == ["handle", "head"]
    assert all(p.mask.iou(hammer_scene.part_masks[p.name]) == 1.0 for p in parts)
    with pytest.raises(InputError, match="parts/<part>.png"):
        segment_parts(hammer_scene.frame, hammer_seg, "hammer", backend="gt", scene=None)


def _toy_parts():
    a = np.zeros((40, 60), bool)
    b = np.zeros((40, 60), bool)
    c = np.zeros((40, 60), bool)
    a[10:30, 5:20] = True
    b[10:30, 20:40] = True
    c[10:30, 40:55] = True
    return [PartMask(n, Mask(m, n)) for n, m in (("handle", a), ("shaft", b), ("tip", c))]


@pytest.mark.parametrize("kind", ERROR_KINDS)
def test_each_corruption_kind(kind):
    parts = _toy_parts()
    cfg = DegradeConfig.from_kwargs(kinds=kind, **{f"p_{kind}": 1.0}, spill_px=4)
    out, log = degrade_parts(parts, np.random.default_rng(0), cfg)
    assert len(log) == 1 and log[0].startswith(kind)
    obj = np.logical_or.reduce([p.mask.data for p in parts])
    if kind == "miss":
        assert len(out) == 2
    elif kind == "merge":
        assert len(out) == 2 and any(p.mask.area > 20 * 30 for p in out)
    elif kind == "mislabel":
        names = [p.name for p in out]
        assert len(out) == 3 and len(set(names)) == 2
    else:
        assert any((p.mask.data & ~obj).any() for p in out)  # spills outside the object


def test_gt_degraded_is_seeded_per_scene(hammer_scene, hammer_seg):
    cfg = {"p_miss": 0.5, "p_merge": 0.5, "p_mislabel": 0.5, "p_spill": 0.5}
    runs = [
        segment_parts(hammer_scene.frame, hammer_seg, "hammer", backend="gt-degraded", scene=hammer_scene, seed=s, **cfg)
        for s in (0, 0, 1, 2, 3, 4, 5)
    ]
    sig = [tuple((p.name, p.mask.area) for p in r) for r in runs]
    assert sig[0] == sig[1]
    assert len(set(sig)) > 1  # different seeds corrupt differently
    clean = segment_parts(hammer_scene.frame, hammer_seg, "hammer", backend="gt-degraded", scene=hammer_scene,
                          p_miss=0, p_merge=0, p_mislabel=0, p_spill=0)
    assert [(p.name, p.mask.area) for p in clean] == [(n, hammer_scene.part_masks[n].area) for n in ("handle", "head")]
    with pytest.raises(ConfigError, match="unknown corruption kind"):
        segment_parts(hammer_scene.frame, hammer_seg, "hammer", backend="gt-degraded", scene=hammer_scene, kinds="explode")


def test_vlpart_without_weights_names_what_to_provide(hammer_scene, hammer_seg, monkeypatch):
    for v in ("LLM_HANDOVER_VLPART_CONFIG", "LLM_HANDOVER_VLPART_CHECKPOINT", "LLM_HANDOVER_CLIP_CHECKPOINT"):
        monkeypatch.delenv(v, raising=False)
    with pytest.raises(BackendUnavailableError) as e:
        segment_parts(hammer_scene.frame, hammer_seg, "hammer", backend="vlpart")
    msg = str(e.value)
    assert "LLM_HANDOVER_VLPART_CHECKPOINT" in msg and "checkpoint=PATH" in msg and "will not download" in msg


def test_unknown_part_backend_and_names(hammer_scene, hammer_seg):
    with pytest.raises(ConfigError) as e:
        segment_parts(hammer_scene.frame, hammer_seg, "hammer", backend="sam-parts")
    assert all(n in str(e.value) for n in PART_SEGMENTERS)
    with pytest.raises(InputError, match="no part names"):
        resolve_part_names("teapot", None)
    assert resolve_part_names("teapot", ["lid", "spout"]) == ["lid", "spout"]


def test_part_geometries_in_world_frame(hammer_scene, hammer_seg):
    parts = segment_parts(hammer_scene.frame, hammer_seg, "hammer", backend="gt", scene=hammer_scene)
    geo = part_geometries(hammer_scene.frame, hammer_seg, parts)
    assert set(geo) == {"object", "handle", "head"}
    assert all(g.frame == "world" for g in geo.values())
    h, hd = geo["handle"], geo["head"]
    # handle: along world x, 0.22 m long (visible surface), centred at x = -0.11; head at x = +0.015
    assert abs(abs(h.axis[0]) - 1.0) < 0.02 and 0.19 < h.length < 0.23
    assert abs(h.center[0] + 0.11) < 0.01 and abs(hd.center[0] - 0.015) < 0.01
    assert hd.bounds_max[2] == pytest.approx(0.03, abs=3e-3) and h.bounds_min[2] > -2e-3
    assert geo["object"].n_points == len(hammer_seg.points_cam)


def test_geometric_open_vessel_gets_a_rim_band_and_a_closed_one_none(cup_scene, mug_scene):
    seg = segment_object(cup_scene.frame, "mug")
    parts = segment_parts(cup_scene.frame, seg, "mug", ["body", "rim"], backend="geometric")
    band = [p for p in parts if p.source == "geometric:band"]
    assert len(band) == 1 and band[0].name == "rim"  # the inner wall is visible: an open cavity
    assert band[0].mask.iou(cup_scene.part_masks["rim"]) > 0.4
    body = [p for p in parts if p.name == "body"]
    assert body and body[0].mask.iou(cup_scene.part_masks["body"]) > 0.5
    # a closed cylinder (the mug scene's body has a lid) shows no inner wall: no band
    seg_m = segment_object(mug_scene.frame, "mug")
    parts_m = segment_parts(mug_scene.frame, seg_m, "mug", backend="geometric")
    assert not [p for p in parts_m if p.source == "geometric:band"]


def test_geometric_splits_stacked_parts_into_height_layers():
    from perception_scenes import render, stacked

    scene = render(stacked(), eye=(0.25, -0.3, 0.45), meta={"object": "stapler", "parts": ["base", "upper arm"]})
    seg = segment_object(scene.frame, "stapler")
    parts = segment_parts(scene.frame, seg, "stapler", ["base", "upper arm"], backend="geometric")
    layers = {p.name: p for p in parts if p.source == "geometric:layer"}
    assert set(layers) == {"base", "upper arm"}  # the lower level is the base, the higher the upper part
    for name, p in layers.items():
        assert p.mask.iou(scene.part_masks[name]) > 0.6, name
