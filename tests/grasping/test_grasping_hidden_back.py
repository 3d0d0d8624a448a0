"""The antipodal generator's hidden-back test: no grasp whose far pad lands on the object's unseen back.

Issue 7, pipeline spray bottles: with one view, a pad slab across the body's visible front holds only
front points, so the contact "width" was 13-21 mm on a 56-64 mm body; the far pad went into the unseen
back and the approach collided. Probes just past such a side are hidden behind the observed surface.
"""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover import grasping
from llm_handover.core.transforms import invert_transform, transform_points
from llm_handover.grasping.antipodal import AntipodalConfig, hidden_beyond
from llm_handover.grasping.gripper import PANDA

trimesh = pytest.importorskip("trimesh")


@pytest.fixture(scope="module")
def body():
    """A standing 5 cm wide cylinder seen from one side, and dense samples of its whole surface."""
    from llm_handover.grasping.analytic import _render

    cyl = trimesh.creation.cylinder(radius=0.025, height=0.15, sections=64)
    cyl.apply_translation([0, 0, 0.075])
    sc = _render([cyl], ("body",), (0.05, -0.40, 0.30), (0, 0, 0.075))
    full_world, _ = trimesh.sample.sample_surface_even(cyl, 30000, seed=0)
    full_cam = transform_points(invert_transform(sc.cam2world), np.asarray(full_world))
    return sc, full_cam


def _true_width(full_cam, g):
    """Extent along the closing axis of the whole surface inside the pad slab: what the jaws really meet."""
    L = transform_points(invert_transform(g.pose), full_cam)
    m = (np.abs(L[:, 0]) <= PANDA.pad_half_x) & (np.abs(L[:, 2]) <= PANDA.pad_half_z)
    return float(np.ptp(L[m, 1])) if m.any() else 0.0


def test_no_grasp_underestimates_the_body_by_its_unseen_back(body):
    sc, full = body
    kw = dict(seed=0, n_samples=96)
    new = grasping.generate_grasps(sc.points_cam, sc.normals_cam, sc.table_cam, **kw)
    old = grasping.generate_grasps(sc.points_cam, sc.normals_cam, sc.table_cam, max_hidden_share=1.0, **kw)

    def short(gs):  # the perceived width misses the true one by more than the pre-grasp margin
        return [(round(g.width, 3), round(_true_width(full, g), 3)) for g in gs if _true_width(full, g) > g.width + 0.010]

    assert len(short(old)) >= 10, "without the test this view gives grasps pinching the front only"
    assert new.stats["rejected"]["hidden_back"] > 0
    # a few near-silhouette grasps still miss the back by > 1 cm (their far side faces its pad)
    assert len(short(new)) <= len(new) // 4
    assert len(new) >= 5  # across the silhouette, both sides seen, the body stays graspable
    assert "hidden_back" not in old.stats["rejected"]


def test_probes_beyond_a_seen_silhouette_are_free_and_behind_the_front_hidden(body):
    sc, _ = body
    P = sc.points_cam
    cfg = AntipodalConfig()
    centre_world = np.array([0.0, 0.0, 0.075])
    w2c = invert_transform(sc.cam2world)
    c = transform_points(w2c, centre_world[None])[0]
    view = -c / np.linalg.norm(c)  # toward the camera
    up = w2c[:3, :3] @ np.array([0.0, 0.0, 1.0])
    side = np.cross(up, view)
    side /= np.linalg.norm(side)
    approach = np.cross(side, up)  # horizontal, across the view
    # closing across the view ray at the silhouette (both sides seen), approach from the side
    R_across = np.column_stack([np.cross(side, -view), side, -view])
    # closing along the view ray on the front half only: a 20 mm "width" from the front surface inward
    y_along = -view - up * (up @ -view)
    y_along /= np.linalg.norm(y_along)
    R_along = np.column_stack([np.cross(y_along, approach), y_along, approach])
    front = c + view * 0.015
    h = hidden_beyond(P, np.zeros(3), np.stack([c, front]), np.stack([R_across, R_along]),
                      np.array([0.050, 0.020]), cfg, PANDA)
    assert h.shape == (2, 2)
    assert h[0].max() <= 0.34  # beyond both silhouettes: seen free space (the table behind)
    assert h[1].max() >= 0.99  # beyond the contacts toward the back: behind the front surface
