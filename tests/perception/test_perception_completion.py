"""Mirror completion of the unseen back (perception.completion) on z-buffered synthetic views."""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover.core.transforms import invert_transform, look_at, transform_points
from llm_handover.core.types import CameraIntrinsics, TablePlane
from llm_handover.errors import ConfigError, InputError
from llm_handover.perception.completion import CompletionConfig, mirror_completion

K = CameraIntrinsics(fx=300.0, fy=300.0, cx=160.0, cy=120.0, width=320, height=240)


def _cylinder(radius=0.03, height=0.15, n=60000, seed=0):
    """Surface samples (world, table at z = 0) and outward normals of a standing closed cylinder."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(0, height, n)
    side = np.c_[radius * np.cos(a), radius * np.sin(a), z]
    side_n = np.c_[np.cos(a), np.sin(a), np.zeros(n)]
    r = radius * np.sqrt(rng.uniform(0, 1, n // 4))
    b = rng.uniform(0, 2 * np.pi, n // 4)
    top = np.c_[r * np.cos(b), r * np.sin(b), np.full(n // 4, height)]
    return np.vstack([side, top]), np.vstack([side_n, np.tile([0.0, 0.0, 1.0], (n // 4, 1))])


def _plate(n=40000, seed=0):
    """A 12 x 3 cm plate 4 mm thick lying on the table (its top and outward normals)."""
    rng = np.random.default_rng(seed)
    top = np.c_[rng.uniform(-0.06, 0.06, n), rng.uniform(-0.015, 0.015, n), np.full(n, 0.004)]
    return top, np.tile([0.0, 0.0, 1.0], (n, 1))


def _view(obj_w, obj_n, eye):
    """Z-buffered depth of the table (z = 0) and the object from a camera at ``eye``; the object's
    visible points and normals in the camera frame; the table plane in the camera frame."""
    cam2world = look_at(np.asarray(eye, float), np.array([0.0, 0.0, 0.05]))
    w2c = invert_transform(cam2world)
    g = np.linspace(-0.5, 0.5, 600)
    table_w = np.c_[np.repeat(g, len(g)), np.tile(g, len(g)), np.zeros(len(g) ** 2)]
    depth = np.zeros((K.height, K.width))
    owner = -np.ones((K.height, K.width), int)
    pts = np.vstack([table_w, obj_w])
    P = transform_points(w2c, pts)
    front = P[:, 2] > 0.05
    u = np.round(K.fx * P[:, 0] / np.where(front, P[:, 2], 1) + K.cx).astype(int)
    v = np.round(K.fy * P[:, 1] / np.where(front, P[:, 2], 1) + K.cy).astype(int)
    ok = front & (u >= 0) & (u < K.width) & (v >= 0) & (v < K.height)
    order = np.argsort(-P[:, 2])  # far to near: the nearest point of each pixel writes last
    order = order[ok[order]]
    depth[v[order], u[order]] = P[order, 2]
    owner[v[order], u[order]] = order
    seen = owner[owner >= len(table_w)] - len(table_w)
    seen = np.unique(seen)
    R = w2c[:3, :3]
    normal_c = R @ np.array([0.0, 0.0, 1.0])
    table = TablePlane(normal_c, -float(normal_c @ w2c[:3, 3]), "cam")
    _view.mask = owner >= len(table_w)
    return transform_points(w2c, obj_w[seen]), obj_n[seen] @ R.T, depth, table, w2c


def _dist_to_cylinder(Pw, radius=0.03, height=0.15):
    r = np.linalg.norm(Pw[:, :2], axis=1)
    side = np.abs(r - radius)
    top = np.where(r <= radius, np.abs(Pw[:, 2] - height), np.inf)
    return np.minimum(side, top)


def test_a_standing_cylinder_gets_its_back_where_the_camera_could_not_see():
    Pw, Nw = _cylinder()
    P, N, depth, table, w2c = _view(Pw, Nw, eye=(0.45, 0.0, 0.35))
    c = mirror_completion(P, N, table, depth, K, object_mask=_view.mask)
    assert c.applied, c.reason
    assert c.n_observed == len(P) and c.n_added > 0.3 * len(P)
    added_w = transform_points(invert_transform(w2c), c.points_cam[c.n_observed:])
    assert np.median(_dist_to_cylinder(added_w)) < 0.006
    # the back: the side facing away from the camera (world -x), with normals facing out of it
    back = added_w[:, 0] < -0.01
    assert back.mean() > 0.5
    n_added_w = c.normals_cam[c.n_observed:] @ invert_transform(w2c)[:3, :3].T
    assert np.mean(n_added_w[back, 0] < 0) > 0.9
    d = c.to_dict()
    assert d["applied"] and d["n_added"] == c.n_added and len(d["plane_normal_cam"]) == 3


def test_a_flat_plate_on_the_table_is_not_completed():
    """Every mirrored copy of a plate's top lies over table the camera saw: no plane is consistent."""
    Pw, Nw = _plate()
    P, N, depth, table, _ = _view(Pw, Nw, eye=(0.45, 0.1, 0.35))
    c = mirror_completion(P, N, table, depth, K, object_mask=_view.mask)
    assert not c.applied and c.n_added == 0
    assert len(c.points_cam) == len(P)
    assert "depth image" in c.reason or "adds little" in c.reason


def test_no_completion_without_a_table_or_when_looking_straight_down():
    Pw, Nw = _cylinder()
    P, N, depth, table, _ = _view(Pw, Nw, eye=(0.45, 0.0, 0.35))
    assert not mirror_completion(P, N, None, depth, K).applied
    P2, N2, depth2, table2, _ = _view(Pw, Nw, eye=(0.001, 0.0, 0.6))
    c = mirror_completion(P2, N2, table2, depth2, K)
    assert not c.applied and "underside" in c.reason


def test_bad_inputs_raise_typed_errors():
    Pw, Nw = _cylinder(n=4000)
    P, N, depth, table, _ = _view(Pw, Nw, eye=(0.45, 0.0, 0.35))
    with pytest.raises(InputError):
        mirror_completion(P, N[:-1], table, depth, K)
    with pytest.raises(InputError):
        mirror_completion(P, N, table, depth[None], K)
    with pytest.raises(InputError):
        mirror_completion(P, N, table, depth, K, object_mask=np.zeros((3, 3), bool))
    with pytest.raises(ConfigError):
        CompletionConfig(angles_deg=())
    with pytest.raises(ConfigError):
        CompletionConfig(max_violation=1.5)
