"""Object segmentation: the depth backend on analytic scenes and real captures, gt, errors, factory."""

from __future__ import annotations

import numpy as np
import pytest
from perception_scenes import Prim, hammer, mug, render

from llm_handover.core.types import RGBDFrame
from llm_handover.errors import (
    BackendUnavailableError,
    ConfigError,
    EmptyMaskError,
    InputError,
    NoTableError,
    ObjectNotFoundError,
)
from llm_handover.perception.object_segmentation import (
    OBJECT_SEGMENTERS,
    object_from_mask,
    segment_object,
    visible_share_of,
)


def test_depth_backend_finds_the_object_and_the_table(hammer_scene):
    seg = segment_object(hammer_scene.frame, "hammer")
    assert seg.mask.iou(hammer_scene.object_mask) > 0.97
    assert seg.backend == "depth" and seg.n_candidates == 1
    # the table normal in the world frame is +z and the plane passes through z = 0
    R, t = hammer_scene.frame.cam2world[:3, :3], hammer_scene.frame.cam2world[:3, 3]
    assert np.dot(R @ seg.table.normal, [0, 0, 1]) > 0.999
    origin_world_in_cam = R.T @ (np.zeros(3) - t)
    assert abs(seg.table.signed_distance(origin_world_in_cam[None])[0]) < 2e-3
    # cloud arrays are parallel and the pixels are where the points project
    n = len(seg.points_cam)
    assert seg.pixels.shape == (n, 2) and seg.normals_cam.shape == (n, 3) and seg.colors.shape == (n, 3)
    uv = hammer_scene.frame.intrinsics.project(seg.points_cam)
    assert np.abs(uv[:, ::-1] - seg.pixels).max() < 1e-6
    assert np.allclose(np.linalg.norm(seg.normals_cam, axis=1), 1.0)
    assert np.all(np.einsum("ij,ij->i", seg.normals_cam, seg.points_cam) <= 1e-9)  # facing the camera
    assert seg.heights.min() > 0.0
    assert len(seg.scene_points_cam) > 50 and seg.visible_share == 1.0


def test_several_objects_target_nearest_the_image_centre_deterministically():
    prims = hammer(0.0) + [
        Prim("box", (0.05, 0.05, 0.05), (0.0, 0.17, 0.025), (200, 30, 30), "x", obj=1),
        Prim("box", (0.05, 0.05, 0.05), (0.2, -0.15, 0.025), (30, 200, 30), "x", obj=2),
    ]
    sc = render(prims, meta={"object": "hammer"})
    a = segment_object(sc.frame)
    b = segment_object(sc.frame)
    assert a.n_candidates == 3
    assert "nearest the image centre" in a.chosen_by
    assert a.mask.iou(sc.object_mask) > 0.95
    assert np.array_equal(a.mask.data, b.mask.data)
    # the other boxes show up as scene points for collision checks
    far = np.linalg.norm(a.scene_points_cam - a.points_cam.mean(0), axis=1)
    assert (a.table.signed_distance(a.scene_points_cam) > 0.02).sum() > 5 and far.max() > 0.1


def test_noisy_depth_still_segments():
    sc = render(mug(), eye=(0.0, -0.3, 0.45), noise_m=0.001, seed=3)
    seg = segment_object(sc.frame)
    assert seg.mask.iou(sc.object_mask) > 0.9


def test_gt_backend_and_object_from_mask(hammer_scene):
    seg = segment_object(hammer_scene.frame, backend="gt", scene=hammer_scene)
    assert seg.mask.iou(hammer_scene.object_mask) == 1.0 and seg.backend == "gt"
    seg2 = object_from_mask(hammer_scene.frame, hammer_scene.object_mask)
    assert len(seg2.points_cam) == len(seg.points_cam)
    with pytest.raises(InputError, match="object_mask.png"):
        segment_object(hammer_scene.frame, backend="gt", scene=None)


def test_unknown_backend_lists_names(hammer_scene):
    with pytest.raises(ConfigError) as e:
        segment_object(hammer_scene.frame, backend="sam9")
    for name in OBJECT_SEGMENTERS:
        assert name in str(e.value)
    with pytest.raises(ConfigError, match="unknown depth-segmenter option"):
        segment_object(hammer_scene.frame, voxel=3)


# ---------------------------------------------------------------------------------------------- bad input
def test_no_table_plane():
    sc = render([Prim("box", (0.3, 0.3, 0.3), (0.0, 0.0, 0.15), (200, 0, 0), "b")], table=False, eye=(0.5, -0.6, 0.9))
    rng = np.random.default_rng(0)
    depth = sc.frame.depth_m.copy()
    # a jumble of depths without any dominant plane
    depth = np.where(depth > 0, depth, 0).astype(np.float32)
    depth[:] = rng.uniform(0.3, 1.5, depth.shape).astype(np.float32)
    fr = RGBDFrame(color=sc.frame.color, depth_m=depth, intrinsics=sc.frame.intrinsics)
    with pytest.raises(NoTableError, match="largest plane"):
        segment_object(fr)


def test_nothing_above_the_table():
    sc = render([], meta={})
    with pytest.raises(ObjectNotFoundError, match="nothing stands above the table"):
        segment_object(sc.frame)


def test_depth_all_invalid(hammer_scene):
    fr = RGBDFrame(
        color=hammer_scene.frame.color, depth_m=np.zeros(hammer_scene.frame.shape, np.float32), intrinsics=hammer_scene.frame.intrinsics
    )
    with pytest.raises(EmptyMaskError, match="no valid pixel"):
        segment_object(fr)


def test_object_mask_without_depth(hammer_scene):
    depth = hammer_scene.frame.depth_m.copy()
    depth[hammer_scene.object_mask.data] = 0
    fr = RGBDFrame(color=hammer_scene.frame.color, depth_m=depth, intrinsics=hammer_scene.frame.intrinsics)
    with pytest.raises(EmptyMaskError, match="no pixel with valid depth"):
        object_from_mask(fr, hammer_scene.object_mask)


def test_object_cut_by_the_border_warns_with_visible_share(caplog):
    sc = render(hammer(0.0, offset=(-0.2, 0.0)), meta={"object": "hammer"})
    assert sc.object_mask.data[:, 0].any()  # the handle leaves the image on the left
    with caplog.at_level("WARNING"):
        seg = segment_object(sc.frame)
    assert 0.0 < seg.visible_share < 1.0
    assert any("cut by the image border (left)" in w for w in seg.warnings)
    assert "cut by the image border" in caplog.text


def test_visible_share_of_hand_made_masks():
    m = np.zeros((50, 50), bool)
    m[10:20, 10:30] = True
    assert visible_share_of(m) == (1.0, [])
    m2 = np.zeros((50, 50), bool)
    m2[10:20, 0:20] = True
    share, sides = visible_share_of(m2)
    assert sides == ["left"] and 0.3 < share < 0.9


def test_langsam_without_weights_names_what_to_provide(hammer_scene, monkeypatch):
    monkeypatch.delenv("LLM_HANDOVER_GDINO_DIR", raising=False)
    monkeypatch.delenv("LLM_HANDOVER_SAM_CHECKPOINT", raising=False)
    with pytest.raises(BackendUnavailableError) as e:
        segment_object(hammer_scene.frame, "hammer", backend="langsam")
    msg = str(e.value)
    assert "LLM_HANDOVER_GDINO_DIR" in msg and "LLM_HANDOVER_SAM_CHECKPOINT" in msg and "will not download" in msg


def test_langsam_with_missing_files_says_which(hammer_scene, tmp_path):
    with pytest.raises(BackendUnavailableError, match="does not exist"):
        segment_object(
            hammer_scene.frame, "hammer", backend="langsam", gdino_dir=str(tmp_path / "gd"), sam_checkpoint=str(tmp_path / "sam.pth")
        )


# ---------------------------------------------------------------------------------------------- real data
@pytest.mark.realdata
@pytest.mark.parametrize("name", ["mug_2", "pan_1"])
def test_real_captures_depth_iou(real_rgbd, name):
    from llm_handover.io.scene import load_scene

    sc = load_scene(real_rgbd / name)
    seg = segment_object(sc.frame, sc.object_name)
    assert seg.mask.iou(sc.object_mask) >= 0.9


@pytest.mark.realdata
def test_real_capture_without_mask_runs(real_rgbd):
    from llm_handover.io.scene import load_scene

    sc = load_scene(real_rgbd / "mug_1")
    seg = segment_object(sc.frame, "mug")
    r0, c0, r1, c1 = seg.mask.bbox()
    # the blue mug sits around rows 130-280, cols 340-500 of this capture
    assert 100 < r0 < 160 and 250 < r1 < 310 and 320 < c0 < 370 and 470 < c1 < 530


def _spoon_with_dropout(seed: int = 0):
    """A thin flat object (a spoon lying on the table) whose depth is mostly missing, as on a shiny
    surface: random blobs of depth survive, none of them the minimum cluster size on its own."""
    sc = render([Prim("box", (0.12, 0.03, 0.012), (0.0, 0.0, 0.006), (200, 200, 210), "handle")],
                meta={"object": "spoon"}, noise_m=0.0003, seed=seed)
    rng = np.random.default_rng(seed)
    from scipy import ndimage

    m = sc.object_mask.data
    keep = ndimage.binary_dilation(rng.random(m.shape) < 0.007, iterations=2)  # small 5x5 islands
    depth = sc.frame.depth_m.copy()
    depth[ndimage.binary_dilation(m, iterations=2) & ~keep] = 0.0
    fr = RGBDFrame(color=sc.frame.color, depth_m=depth, intrinsics=sc.frame.intrinsics, cam2world=sc.frame.cam2world)
    return sc, fr


def test_thin_object_with_mostly_missing_depth_is_found_from_fragments():
    sc, fr = _spoon_with_dropout()
    m = sc.object_mask.data
    valid = fr.valid_depth
    assert (m & valid).sum() < 0.35 * m.sum()  # the scene really is mostly depth-less on the object
    seg = segment_object(fr, "spoon")
    assert seg.mask.iou(sc.object_mask) > 0.8
    assert seg.heights.min() > 0.0


def _screwdriver_with_shiny_shaft(seed: int = 0):
    """A handle with full depth and a thin shiny shaft beside it whose depth survives only in small
    islands (each far below the minimum cluster size), as the generator's steel shafts do."""
    sc = render([Prim("cyl_x", (0.014, 0.10), (-0.04, 0.0, 0.014), (200, 60, 40), "handle"),
                 Prim("cyl_x", (0.003, 0.09), (0.055, 0.0, 0.014), (150, 150, 155), "shaft")],
                meta={"object": "screwdriver"}, noise_m=0.0003, seed=seed)
    from scipy import ndimage

    rng = np.random.default_rng(seed)
    shaft = sc.part_masks["shaft"].data
    keep = ndimage.binary_dilation(rng.random(shaft.shape) < 0.03, iterations=1)
    depth = sc.frame.depth_m.copy()
    depth[ndimage.binary_dilation(shaft, iterations=1) & ~keep & ~sc.part_masks["handle"].data] = 0.0
    fr = RGBDFrame(color=sc.frame.color, depth_m=depth, intrinsics=sc.frame.intrinsics, cam2world=sc.frame.cam2world)
    return sc, fr


def test_fragments_of_a_shiny_shaft_join_the_object():
    sc, fr = _screwdriver_with_shiny_shaft()
    shaft = sc.part_masks["shaft"].data
    assert 0 < (shaft & fr.valid_depth).sum() < 0.4 * shaft.sum()  # the shaft's depth is mostly lost
    on_shaft = lambda seg: int(shaft[seg.pixels[:, 0], seg.pixels[:, 1]].sum())  # noqa: E731
    without = segment_object(fr, "screwdriver", join_fragments=False)
    joined = segment_object(fr, "screwdriver")
    assert on_shaft(without) < 0.3 * on_shaft(joined)  # speckle removal used to drop the shaft's points
    assert on_shaft(joined) > 0.35 * (shaft & fr.valid_depth).sum()
    assert joined.mask.iou(sc.object_mask) > without.mask.iou(sc.object_mask)


def test_empty_table_with_depth_holes_still_finds_nothing():
    sc = render([], meta={}, noise_m=0.0003, seed=1)
    rng = np.random.default_rng(1)
    depth = sc.frame.depth_m.copy()
    from scipy import ndimage

    holes = ndimage.binary_dilation(rng.random(depth.shape) < 0.002, iterations=4)
    depth[holes] = 0.0
    fr = RGBDFrame(color=sc.frame.color, depth_m=depth, intrinsics=sc.frame.intrinsics)
    with pytest.raises(ObjectNotFoundError, match="nothing stands above the table"):
        segment_object(fr)


def test_label_medians_equal_ndimage_median():
    from scipy import ndimage

    from llm_handover.perception.object_segmentation import _label_medians

    rng = np.random.default_rng(3)
    labels, n = ndimage.label(rng.random((60, 80)) < 0.4)
    values = rng.normal(size=labels.shape)
    want = np.asarray(ndimage.median(values, labels, np.arange(1, n + 1)))
    assert n > 20 and np.array_equal(_label_medians(values, labels, n), want)
