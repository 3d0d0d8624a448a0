"""Construction-time validation of the core types, and their error messages."""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover.core import (
    CameraIntrinsics,
    Grasp,
    HandoverPlan,
    LabelledPointCloud,
    Mask,
    PartMask,
    RGBDFrame,
    TablePlane,
    geometry_from_points,
)
from llm_handover.core.geometry import backproject
from llm_handover.core.transforms import (
    check_transform,
    invert_transform,
    look_at,
    matrix_from_axis_angle,
    rotation_between,
    transform_points,
)
from llm_handover.errors import EmptyMaskError, InputError

INTR = CameraIntrinsics(fx=385.0, fy=385.0, cx=320.0, cy=240.0, width=640, height=480)


def test_intrinsics_validate_and_roundtrip():
    assert CameraIntrinsics.from_dict(INTR.to_dict()) == INTR
    assert INTR.K[0, 2] == 320.0 and INTR.shape == (480, 640)
    with pytest.raises(InputError, match="fx must be a finite positive"):
        CameraIntrinsics(fx=-1, fy=1, cx=1, cy=1, width=2, height=2)
    with pytest.raises(InputError, match="cx = 700.0 lies outside the image"):
        CameraIntrinsics(fx=1, fy=1, cx=700, cy=1, width=640, height=480)
    with pytest.raises(InputError, match="missing keys \\['cy'\\]"):
        CameraIntrinsics.from_dict({"fx": 1, "fy": 1, "cx": 1, "width": 2, "height": 2})


def test_frame_checks_shapes_dtypes_and_units():
    color = np.zeros((480, 640, 3), np.uint8)
    depth = np.full((480, 640), 0.5, np.float32)
    f = RGBDFrame(color, depth, INTR)
    assert f.shape == (480, 640) and not f.depth_m.flags.writeable
    with pytest.raises(InputError, match="must be registered"):
        RGBDFrame(color, depth[:, :320], INTR)
    with pytest.raises(InputError, match="float metres"):
        RGBDFrame(color, (depth * 1000).astype(np.uint16), INTR)
    with pytest.raises(InputError, match="uint8"):
        RGBDFrame(color.astype(np.float32), depth, INTR)
    with pytest.raises(InputError, match="intrinsics say 320x240"):
        RGBDFrame(color, depth, CameraIntrinsics(300, 300, 160, 120, 320, 240))
    nan_depth = depth.copy()
    nan_depth[0, 0] = np.nan
    assert RGBDFrame(color, nan_depth, INTR).depth_m[0, 0] == 0.0  # NaN -> missing


def test_transform_checks():
    with pytest.raises(InputError, match="4x4"):
        check_transform(np.eye(3))
    bad = np.eye(4)
    bad[:3, :3] *= 2
    with pytest.raises(InputError, match="not orthonormal"):
        check_transform(bad, "cam2world")
    refl = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(InputError, match="reflection"):
        check_transform(refl)
    R = matrix_from_axis_angle([0, 0, 1], 0.3)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [1, 2, 3]
    pts = np.random.default_rng(0).normal(size=(5, 3))
    back = transform_points(invert_transform(T), transform_points(T, pts))
    np.testing.assert_allclose(back, pts, atol=1e-12)
    a, b = np.array([1.0, 0, 0]), np.array([0, -1.0, 0])
    np.testing.assert_allclose(rotation_between(a, b) @ a, b, atol=1e-12)
    np.testing.assert_allclose(rotation_between(a, -a) @ a, -a, atol=1e-12)


def test_look_at_is_opencv_camera():
    cam2world = look_at([0.0, -0.5, 0.5], [0.0, 0.0, 0.0])
    z = cam2world[:3, 2]
    np.testing.assert_allclose(z, np.array([0, 0.5, -0.5]) / np.linalg.norm([0, 0.5, -0.5]), atol=1e-12)
    assert cam2world[2, 1] < 0  # image y (down) points toward world -z


def test_mask_and_partmask():
    m = Mask.from_array(np.array([[0, 255], [0, 0]], np.uint8), name="head")
    assert m.area == 1 and m.bbox() == (0, 1, 0, 1)
    with pytest.raises(InputError, match="must be bool"):
        Mask(np.zeros((2, 2), np.uint8))
    with pytest.raises(EmptyMaskError, match="'x' is empty"):
        Mask(np.zeros((2, 2), bool), "x").bbox()
    assert PartMask("shaft+tip", m).names == ("shaft", "tip")
    with pytest.raises(InputError, match="score must be in"):
        PartMask("a", m, score=2.0)


def test_grasp_frame_and_width():
    g = Grasp(pose=np.eye(4), width=0.05, score=0.7)
    np.testing.assert_array_equal(g.approach, [0, 0, 1])
    np.testing.assert_array_equal(g.closing, [0, 1, 0])
    with pytest.raises(InputError, match="metres, not mm"):
        Grasp(pose=np.eye(4), width=50.0)
    with pytest.raises(InputError, match="frame must be one of"):
        Grasp(pose=np.eye(4), width=0.01, frame="base")
    T = np.eye(4)
    T[:3, 3] = [0, 0, 1]
    assert Grasp(np.eye(4), 0.01).transformed(T, "world").center[2] == 1.0
    plan = HandoverPlan(grasp=g, gripper2world=np.eye(4), constraints=["upright"])
    assert plan.constraints == ("upright",)


def test_labelled_cloud_and_geometry():
    rng = np.random.default_rng(1)
    # a 0.3 m rod along x plus a head
    rod = np.column_stack([rng.uniform(0, 0.3, 500), rng.normal(0, 0.005, 500), rng.normal(0, 0.005, 500)])
    g = geometry_from_points(rod, "handle")
    assert abs(abs(g.axis[0]) - 1) < 1e-3 and 0.29 < g.length <= 0.3 + 1e-9
    np.testing.assert_allclose(g.center, rod.mean(0))
    cloud = LabelledPointCloud(points=rod, labels=np.zeros(500, int), label_names=("handle",),
                               pixels=np.zeros((500, 2), int))
    assert len(cloud.points_of("handle")) == 500
    with pytest.raises(InputError, match="labels must lie in"):
        LabelledPointCloud(points=rod, labels=np.full(500, 3), label_names=("handle",))
    with pytest.raises(InputError, match="no label 'blade'"):
        cloud.indices_of("blade")
    with pytest.raises(EmptyMaskError):
        geometry_from_points(np.zeros((0, 3)), "tip")


def test_backproject_plane_analytic():
    depth = np.full((480, 640), 0.8, np.float32)
    pts, px = backproject(depth, INTR)
    assert pts.shape == (480 * 640, 3)
    np.testing.assert_allclose(pts[:, 2], 0.8)
    i = np.flatnonzero((px[:, 0] == 240) & (px[:, 1] == 320))[0]
    np.testing.assert_allclose(pts[i], [0, 0, 0.8])
    uv = INTR.project(pts[:10])
    np.testing.assert_allclose(uv[:, 0], px[:10, 1], atol=1e-9)


def test_table_plane():
    t = TablePlane(normal=[0, 0, 1.0], offset=-0.1, frame="world")
    np.testing.assert_allclose(t.signed_distance(np.array([[0, 0, 0.3]])), [0.2])
    with pytest.raises(InputError, match="unit 3-vector"):
        TablePlane(normal=[0, 0, 2.0], offset=0)


def test_check_transform_accepts_and_rejects_as_allclose_and_det_would():
    """check_transform's fast tests (no np.allclose / np.linalg.det) decide as those do."""
    from scipy.spatial.transform import Rotation

    from llm_handover.core.transforms import check_rotation, check_transform
    from llm_handover.errors import InputError

    rng = np.random.default_rng(2)
    for R in Rotation.random(200, random_state=4).as_matrix():
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, rng.normal(size=3)
        B = T.copy()
        k = int(rng.integers(4))
        if k == 0:
            B[3, int(rng.integers(4))] += float(rng.choice([5e-7, 3e-6]))
        elif k == 1:
            B[:3, 0] *= -1
        elif k == 2:
            B[:3, :3] *= 1 + float(rng.choice([3e-5, 2e-4]))
        want_ok = (np.allclose(B[3], [0, 0, 0, 1], atol=1e-6) and np.abs(B[:3, :3] @ B[:3, :3].T - np.eye(3)).max() <= 1e-4
                   and np.linalg.det(B[:3, :3]) >= 0)
        try:
            check_transform(B, "g")
            ok = True
        except InputError:
            ok = False
        assert ok == want_ok, B
        assert np.array_equal(check_transform(T), T)
    with pytest.raises(InputError, match="g rotation block is a reflection"):
        check_transform(np.diag([1.0, 1.0, -1.0, 1.0]), "g")
    with pytest.raises(InputError, match="R is not orthonormal"):
        check_rotation(np.eye(3) * 1.01, "R")
