"""The antipodal generator's facing test: no grasp whose one contact side faces away from its pad.

Issue 7's slips of a standing bottle and two spray bottles in pipeline mode: with one view, the visible
face of the object (a bottle's shoulder, a tapered side) spanned both sides of the pad slab; |n . y|
credited the side whose normals point *away* from its pad, and the real contact was on the unseen back,
wider and sloped (contact normals 35-55 deg off the closing axis in the simulation: squeezed out).
"""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover import grasping
from llm_handover.core.transforms import invert_transform, transform_points
from llm_handover.grasping.antipodal import voxel_downsample
from llm_handover.grasping.gripper import PANDA

trimesh = pytest.importorskip("trimesh")


def _bottle_scene():
    """A standing bottle (body r 3.5 cm, a conical shoulder up to a 1.3 cm neck) seen from one side."""
    from llm_handover.grasping.analytic import _render

    body = trimesh.creation.cylinder(radius=0.035, height=0.12, sections=48)
    body.apply_translation([0, 0, 0.06])
    shoulder = trimesh.creation.cone(radius=0.035, height=0.045, sections=48)
    shoulder.apply_translation([0, 0, 0.12])
    neck = trimesh.creation.cylinder(radius=0.013, height=0.05, sections=32)
    neck.apply_translation([0, 0, 0.165])
    return _render([body, shoulder, neck], ("body", "shoulder", "neck"), (0.0, -0.42, 0.45), (0, 0, 0.10))


def _side_facing(points, normals, grasp, band=0.004):
    """(width of the contacts, facing of the -y side, facing of the +y side) as the generator sees them."""
    P, N = voxel_downsample(points, 0.004, normals)
    N = np.where((np.sum(N * -P, 1) < 0)[:, None], -N, N)  # oriented toward the camera
    L = transform_points(invert_transform(grasp.pose), P)
    n = N @ grasp.pose[:3, :3]
    m = (np.abs(L[:, 0]) <= PANDA.pad_half_x) & (np.abs(L[:, 2]) <= PANDA.pad_half_z) & (np.abs(L[:, 1]) <= 0.04)
    y, ny = L[m, 1], n[m, 1]
    lo, hi = y <= y.min() + band, y >= y.max() - band
    return y.max() - y.min(), float((-ny[lo]).mean()), float(ny[hi].mean())


@pytest.fixture(scope="module")
def bottle():
    return _bottle_scene()


def test_no_grasp_presses_a_face_that_looks_away(bottle):
    sc = bottle
    kw = dict(seed=0, n_samples=96)
    new = grasping.generate_grasps(sc.points_cam, sc.normals_cam, sc.table_cam, **kw)
    old = grasping.generate_grasps(sc.points_cam, sc.normals_cam, sc.table_cam, min_facing=-1.0,
                                  max_hidden_share=1.0, **kw)  # the hidden-back test also catches some

    def one_sided(gs):
        out = []
        for g in gs:
            w, f_lo, f_hi = _side_facing(sc.points_cam, sc.normals_cam, g)
            if w > 0.008 + 1e-3 and min(f_lo, f_hi) < -0.5 - 0.05:  # margin: the generator's grown slab
                out.append((round(w, 3), round(f_lo, 2), round(f_hi, 2)))
        return out

    assert len(one_sided(old)) >= 1, "the old measure should produce a one-sided grasp on this view"
    assert one_sided(new) == []
    assert new.stats["rejected"]["one_sided"] > 0
    assert len(new) >= 10  # the bottle stays graspable (across its neck and body, both sides seen)


def test_a_thin_wall_seen_from_one_side_is_still_pinched():
    """A 3 mm plate standing on the table: one view sees one face, so both pads' contacts are that face
    (one side "faces away"); walls thinner than two contact bands are exempt and keep |n . y|."""
    from llm_handover.grasping.analytic import _render

    plate = trimesh.creation.box(extents=(0.10, 0.003, 0.06))
    plate.apply_translation([0, 0, 0.03])
    sc = _render([plate], ("plate",), (0.05, -0.35, 0.15), (0, 0, 0.03))
    y_cam = invert_transform(sc.cam2world)[:3, :3] @ np.array([0.0, 1.0, 0.0])  # the plate's normal
    for mf in (-0.5, 1.0):  # even the strictest facing bound leaves the pinch
        gs = grasping.generate_grasps(sc.points_cam, sc.normals_cam, sc.table_cam, seed=0, min_facing=mf)
        top = gs.grasps[0]
        assert top.width < 0.006 and abs(top.closing @ y_cam) > 0.95 and top.score > 0.85


def test_a_complete_surface_keeps_the_old_measure(bottle):
    """Without a viewpoint (GT mode: complete surface, mesh normals) the facing test is off."""
    sc = bottle
    gs = grasping.generate_grasps(sc.points_cam, sc.normals_cam, sc.table_cam, seed=0, n_samples=48, viewpoint=None)
    assert "one_sided" not in gs.stats["rejected"] and len(gs) >= 5
