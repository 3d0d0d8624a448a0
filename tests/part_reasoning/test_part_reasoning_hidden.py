"""part_reasoning.hidden: a part the camera did not see, placed from its layout where the view is occluded."""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover.core.geometry import backproject
from llm_handover.core.transforms import angle_between_deg
from llm_handover.core.geometry import robust_circle
from llm_handover.core.types import CameraIntrinsics, TablePlane
from llm_handover.errors import InputError
from llm_handover.part_reasoning.hidden import (
    HIDDEN_PART_LAYOUTS,
    _largest_circular_run,
    free_space_contradicted,
    hypothesize_hidden_part,
)


def test_robust_circle_recovers_a_partial_noisy_arc_and_ignores_outliers():
    rng = np.random.default_rng(0)
    th = rng.uniform(0.2, 2.4, 300)  # ~125 deg of arc, one side of a body as a camera sees it
    xy = np.column_stack([0.03 + 0.04 * np.cos(th), -0.01 + 0.04 * np.sin(th)]) + rng.normal(0, 0.0005, (300, 2))
    xy[:10] += 0.03  # a few stray points (a handle)
    c, r, _ = robust_circle(xy)
    assert np.allclose(c, [0.03, -0.01], atol=0.002)
    assert r == pytest.approx(0.04, abs=0.002)
    with pytest.raises(InputError):
        robust_circle(xy[:2])


def test_largest_circular_run_wraps_around():
    ok = np.array([1, 1, 0, 1, 0, 0, 1, 1, 1], bool)
    assert _largest_circular_run(ok) == (6, 5)  # 6, 7, 8, 0, 1
    assert _largest_circular_run(np.zeros(4, bool)) is None
    assert _largest_circular_run(np.ones(4, bool)) == (0, 4)


def test_free_space_contradicts_only_points_the_view_passes_through():
    K = CameraIntrinsics(fx=100.0, fy=100.0, cx=20.0, cy=20.0, width=40, height=40)
    depth = np.full((40, 40), 1.0)
    depth[:, :5] = 0.0  # invalid depth on the left
    pts = np.array([[0.0, 0.0, 0.5],  # in front of the wall: the camera saw the wall through it
                    [0.0, 0.0, 1.2],  # behind the wall: hidden
                    [0.0, 0.0, 0.995],  # on the wall (within the margin)
                    [5.0, 0.0, 1.0],  # outside the image
                    [-0.17, 0.0, 1.0 - 0.5],  # on invalid depth
                    [0.0, 0.0, -1.0]])  # behind the camera
    assert free_space_contradicted(pts, depth, K, 0.01).tolist() == [True, False, False, False, False, False]


def _mug_scene(instance: int, pose: int, seed: int):
    from llm_handover.datasets import make_scene

    gen = make_scene("mug", instance=instance, pose=pose, seed=seed)
    f = gen.scene.frame
    points = {n: backproject(f.depth_m, f.intrinsics, m)[0] for n, m in gen.scene.part_masks.items()
              if n != "handle" and m.area}
    R = np.asarray(f.cam2world)[:3, :3]
    up_cam = R.T @ gen.object2world[:3, 2]
    handle_dir_cam = R.T @ gen.object2world[:3, 0]  # the generated mugs' handles stick out along object +x
    T = np.asarray(f.cam2world)
    table = TablePlane(normal=T[2, :3], offset=float(T[2, 3]))  # the world's z = 0 in the camera frame
    return gen, f, points, up_cam, handle_dir_cam, table


@pytest.fixture(scope="module")
def hidden_handle_mug():
    gen, f, points, up_cam, handle_dir_cam, table = _mug_scene(0, 0, 0)
    assert gen.meta["part_visibility"]["handle"] == 0  # the handle is entirely behind the body
    return gen, f, points, up_cam, handle_dir_cam, table


def test_hidden_mug_handle_is_placed_behind_the_body(hidden_handle_mug):
    _, f, points, up_cam, handle_dir_cam, table = hidden_handle_mug
    hidden, why = hypothesize_hidden_part("mug", "handle", points, up_cam, f.depth_m, f.intrinsics, table)
    assert hidden is not None, why
    assert angle_between_deg(hidden.direction_cam, handle_dir_cam) < 20.0
    assert 20.0 <= hidden.sector_deg <= 180.0
    # the most likely place and the whole region are where the camera saw no free space
    assert not free_space_contradicted(hidden.points_cam, f.depth_m, f.intrinsics, 0.01).mean() > 0.1
    assert len(hidden.region_cam) > len(hidden.points_cam)
    # the region is off the camera's side of the body: farther from the camera than the body's centre line
    body = np.vstack(list(points.values()))
    assert np.linalg.norm(hidden.points_cam.mean(axis=0)) > np.linalg.norm(body.mean(axis=0))
    assert hidden.radius_m == pytest.approx(0.0423, abs=0.006)  # the generated body's radius
    d = hidden.to_dict()
    assert d["name"] == "handle" and d["sector_deg"] == pytest.approx(hidden.sector_deg, abs=0.1)


def test_the_side_the_camera_sees_is_contradicted(hidden_handle_mug):
    _, f, points, up_cam, _, table = hidden_handle_mug
    hidden, _ = hypothesize_hidden_part("mug", "handle", points, up_cam, f.depth_m, f.intrinsics, table)
    # the same template turned to face the camera: the view passes through it
    c = hidden.center_line_cam + 0.5 * hidden.height_m * hidden.axis_cam
    mirrored = 2 * (c + (hidden.points_cam - c) @ np.outer(hidden.axis_cam, hidden.axis_cam)) - hidden.points_cam
    assert free_space_contradicted(mirrored, f.depth_m, f.intrinsics, 0.01).mean() > 0.3


def test_no_hypothesis_without_a_layout_an_axis_or_a_body(hidden_handle_mug):
    _, f, points, up_cam, _, table = hidden_handle_mug
    assert ("knife", "handle") not in HIDDEN_PART_LAYOUTS
    h, why = hypothesize_hidden_part("knife", "handle", points, up_cam, f.depth_m, f.intrinsics, table)
    assert h is None and "no layout" in why
    h, why = hypothesize_hidden_part("mug", "handle", points, None, f.depth_m, f.intrinsics, table)
    assert h is None and "axis" in why
    h, why = hypothesize_hidden_part("mug", "handle", {"rim": points["rim"][:10]}, up_cam, f.depth_m, f.intrinsics, table)
    assert h is None and "body points" in why
    # an empty view (no depth anywhere) leaves every azimuth open: too little to place it
    h, why = hypothesize_hidden_part("mug", "handle", points, up_cam, np.zeros_like(f.depth_m), f.intrinsics, None)
    assert h is None and "too wide" in why


def test_a_spray_trigger_is_placed_under_the_nozzle_and_not_presented():
    """A spray bottle's trigger hangs under its nozzle: with the nozzle and body perceived (ground-truth
    masks here) the region covers the true trigger; it is kept clear of, not turned to the person."""
    from scipy.spatial import cKDTree

    from llm_handover.core.transforms import transform_points
    from llm_handover.datasets import make_scene

    gen = make_scene("spraying bottle", instance=0, pose=0, seed=0)
    f = gen.scene.frame
    points = {n: backproject(f.depth_m, f.intrinsics, m)[0] for n, m in gen.scene.part_masks.items()
              if n != "trigger" and m.area}
    hidden, why = hypothesize_hidden_part("spraying bottle", "trigger", points, None, f.depth_m, f.intrinsics, None)
    assert hidden is not None and not hidden.present and not hidden.to_dict()["presented"], why
    world = transform_points(gen.object2world, np.asarray(gen.part_meshes["trigger"].vertices))
    trigger_cam = transform_points(np.linalg.inv(np.asarray(f.cam2world)), world)
    d, _ = cKDTree(hidden.region_cam).query(trigger_cam)
    assert np.mean(d < 0.01) > 0.9
    assert np.linalg.norm(hidden.region_cam.mean(axis=0) - trigger_cam.mean(axis=0)) < 0.02
    assert 0.015 < hidden.radius_m < 0.08  # the bottle's body, not the nozzle's distance from its axis
    # without its anchor there is nothing to hang it from
    h, why = hypothesize_hidden_part("spraying bottle", "trigger", {"body": points["body"]}, None, f.depth_m,
                                     f.intrinsics, None)
    assert h is None and "nozzle" in why
