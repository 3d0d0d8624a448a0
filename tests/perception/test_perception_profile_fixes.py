"""Regression tests for the `geometric` proposals' profile cuts, lying round objects and naming (issue 7:
part-segmentation failures of a lying bottle, a toothbrush, lying mugs). Hand-made profiles, point clouds
and ray-cast scenes with a known answer; nothing is read from disk."""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover.core.types import CameraIntrinsics, Mask, RGBDFrame
from llm_handover.perception import geometric_parts as gp
from llm_handover.perception.object_segmentation import segment_object
from llm_handover.perception.parts import segment_parts

# a lying bottle's profile along its axis (5 mm slices, from a generated scene): a yellow cap (slices 0-5),
# a narrow green neck (6-9), a green body (10-31) with a yellow label band (20-27)
COUNTS = [114, 39, 32, 30, 33, 33, 20, 29, 21, 24, 53, 53, 48, 51, 57, 54, 51, 67, 57, 51, 64, 59, 57, 50, 52,
          50, 53, 48, 52, 53, 49, 48]
WIDTH_MM = [23.0, 22.8, 22.5, 22.8, 21.8, 19.7, 16.7, 17.7, 15.8, 24.2, 27.2, 31.9, 39.3, 39.1, 38.8, 40.3, 44.5,
            44.5, 45.4, 44.9, 43.1, 42.3, 42.4, 43.5, 43.0, 41.6, 42.2, 43.9, 42.1, 42.0, 38.5, 27.4]
TOP_MM = [48.4, 49.1, 49.1, 49.7, 49.7, 49.0, 48.4, 46.4, 46.4, 46.0, 50.6, 54.8, 57.1, 59.2, 60.8, 62.3, 63.6,
          63.9, 64.9, 65.0, 65.7, 65.6, 65.7, 65.6, 65.0, 65.1, 65.3, 65.2, 64.7, 64.6, 65.4, 64.6]
RGB = [[0.78, 0.66, 0.05], [0.93, 0.78, 0.08], [0.93, 0.79, 0.08], [0.93, 0.79, 0.08], [0.95, 0.8, 0.09],
       [0.72, 0.76, 0.2], [0.11, 0.72, 0.6], [0.1, 0.71, 0.59], [0.09, 0.71, 0.59], [0.09, 0.67, 0.56],
       [0.09, 0.66, 0.56], [0.13, 0.69, 0.58], [0.16, 0.71, 0.6], [0.16, 0.72, 0.61], [0.15, 0.71, 0.6],
       [0.11, 0.7, 0.59], [0.11, 0.7, 0.59], [0.1, 0.7, 0.59], [0.09, 0.69, 0.58], [0.14, 0.69, 0.55],
       [0.54, 0.7, 0.28], [0.91, 0.77, 0.1], [0.91, 0.77, 0.09], [0.9, 0.76, 0.08], [0.8, 0.68, 0.09],
       [0.85, 0.72, 0.1], [0.84, 0.71, 0.09], [0.63, 0.65, 0.18], [0.13, 0.7, 0.56], [0.09, 0.68, 0.57],
       [0.09, 0.69, 0.58], [0.09, 0.69, 0.58]]


def test_profile_cut_survives_when_the_largest_k_spends_its_cuts_on_weak_edges():
    """With 4 pieces the optimum cuts the label band's colour edges (too weak to keep) and the gradual
    shoulder; every cut is dropped and the bottle came out as one part. A smaller k cuts the cap off."""
    cfg = gp.GeometricConfig()
    w, t = np.array(WIDTH_MM) / 1e3, np.array(TOP_MM) / 1e3
    scale = max(w.max(), t.max())
    feat = np.column_stack([w / scale, t / scale, cfg.colour_weight * np.array(RGB), np.zeros(len(w))])
    counts = np.array(COUNTS)
    min_len = max(1, round(cfg.min_segment_share * len(w)))
    cuts = gp._segment_profile(feat, np.sqrt(counts + 1.0), cfg.max_segments, cfg.min_jump, min_len)
    assert cuts, "the cap/neck step must survive"
    assert any(5 <= c <= 7 for c in cuts), cuts


def test_spike_free_lowers_isolated_spikes_only():
    x = np.array([12, 12, 12, 7, 7, 16, 7, 7, 13, 7, 7, 7, 17], float)
    y = gp._spike_free(x, np.ones(len(x), int))
    assert y[5] == 7 and y[8] == 7 and y[12] == 7  # one-slice spikes (an end one too)
    assert list(y[:3]) == [12, 12, 12] and y[3] == 7  # a real two-slice-plus step stays
    taper = np.array([5, 8, 12, 18, 27, 27, 27], float)
    assert np.array_equal(gp._spike_free(taper, np.ones(7, int)), taper)


def _toothbrush_points(stray: bool, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A toothbrush lying on the table (table frame = z up): a 12 mm wide, 25 mm long head at x < 0 and a
    7 mm wide, 140 mm long handle; with ``stray``, a few silhouette points beside two handle slices."""
    rng = np.random.default_rng(seed)
    pts, cols = [], []
    for x0, x1, half, top, col in ((-0.025, 0.0, 0.006, 0.012, (0.9, 0.9, 0.9)), (0.0, 0.14, 0.0035, 0.011, (0.2, 0.3, 0.5))):
        xs, ys = np.meshgrid(np.arange(x0, x1, 0.001), np.arange(-half, half + 1e-9, 0.001), indexing="ij")
        z = top * np.sqrt(np.clip(1 - (ys / (half + 1e-3)) ** 2, 0.2, 1))
        p = np.column_stack([xs.ravel(), ys.ravel(), z.ravel()])
        pts.append(p)
        cols.append(np.tile(col, (len(p), 1)))
    if stray:  # mixed-depth edge points: they widen one 5 mm slice each
        for xc in (0.021, 0.031):
            p = np.column_stack([xc + rng.uniform(0, 0.003, 6), np.r_[np.full(3, 0.0085), np.full(3, -0.0085)],
                                 np.full(6, 0.008)])
            pts.append(p)
            cols.append(np.tile((0.2, 0.3, 0.5), (len(p), 1)))
    return np.vstack(pts), np.vstack(cols)


@pytest.mark.parametrize("stray", [False, True])
def test_lying_profile_cuts_the_head_where_it_ends_despite_stray_points(stray):
    P, C = _toothbrush_points(stray)
    labels, segs, info = gp.propose_parts(P, C, np.array([0.0, 0.0, 1.0]), 0.0, gp.GeometricConfig())
    assert not info["upright"]
    assert len(segs) == 2, [(s.kind, len(s.idx)) for s in segs]
    head = P[:, 0] < 0
    k = max(range(len(segs)), key=lambda i: (head & (labels == i)).sum() / max((labels == i).sum(), 1))
    best = segs[k]
    got = labels == k
    iou = (got & head).sum() / (got | head).sum()
    assert iou > 0.8, iou
    gp.name_segments(segs, ["handle", "brush head"], info["upright"])
    assert best.name == "brush head" and segs[1 - k].name == "handle"


def test_end_slice_of_a_round_body_joins_it_but_a_cap_does_not():
    def seg(length, cross, n=10):
        return gp.Segment(idx=np.arange(n), kind="chain", length=length, cross=cross, width=cross, thick=cross)

    merged = gp._merge_end_slices([seg(0.011, 0.076), seg(0.07, 0.085, 100)])
    assert len(merged) == 1 and len(merged[0].idx) == 110
    kept = gp._merge_end_slices([seg(0.025, 0.023), seg(0.12, 0.042, 100)])  # a cap: long for its width
    assert len(kept) == 2
    wider = gp._merge_end_slices([seg(0.01, 0.09), seg(0.07, 0.085, 100)])  # a flange wider than the body
    assert len(wider) == 2


def test_a_short_wide_end_slice_is_not_named_a_handle():
    slice_ = gp.Segment(idx=np.arange(20), kind="chain", order=0, n_chain=2, length=0.011, cross=0.076,
                        width=0.076, thick=0.076)
    body = gp.Segment(idx=np.arange(200), kind="chain", order=1, n_chain=2, length=0.07, cross=0.085,
                      width=0.085, thick=0.085)
    gp.name_segments([slice_, body], ["body", "handle", "rim"], upright=False)
    assert slice_.name != "handle"


# ------------------------------------------------------------------------------------------------ lying mug
INTR = CameraIntrinsics(fx=600.0, fy=600.0, cx=320.0, cy=240.0, width=640, height=480)


def _lying_mug_scene():
    """An open mug without a handle lying on its side: 8.5 cm across, 7.5 cm long (shorter than wide, so
    its footprint's long side runs across its axis), its axis along world y, the opening toward the camera
    (which looks into it from the front and above). Returns the frame and GT masks (body, rim = the 8 %
    of the length at the opening)."""
    import open3d as o3d
    import trimesh

    r, L, t = 0.0425, 0.075, 0.004
    wall = trimesh.creation.annulus(r_min=r - t, r_max=r, height=L, sections=64)
    wall.apply_translation((0, 0, L / 2))
    bottom = trimesh.creation.cylinder(radius=r - t / 2, height=t, sections=64)
    bottom.apply_translation((0, 0, t / 2))
    mug = trimesh.util.concatenate([wall, bottom])
    # lying: mug axis (its z) -> world -y (opening toward the camera at -y), resting on the table
    R = trimesh.transformations.rotation_matrix(np.pi / 2, (1, 0, 0))
    mug.apply_transform(R)
    mug.apply_translation((0, L / 2, r))
    rs = o3d.t.geometry.RaycastingScene()
    tb = o3d.geometry.TriangleMesh.create_box(2.0, 2.0, 0.02)
    tb.translate((-1.0, -1.0, -0.02))
    rs.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(tb))
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mug.vertices), o3d.utility.Vector3iVector(mug.faces))
    mid = rs.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(m))
    from perception_scenes import look_at

    cam2world = look_at((0.05, -0.33, 0.30), (0.0, 0.0, 0.04))
    H, W = INTR.height, INTR.width
    v, u = np.mgrid[0:H, 0:W]
    d_cam = np.stack([(u - INTR.cx) / INTR.fx, (v - INTR.cy) / INTR.fy, np.ones_like(u, float)], -1).reshape(-1, 3)
    d_w = d_cam @ cam2world[:3, :3].T
    rays = o3d.core.Tensor(np.hstack([np.broadcast_to(cam2world[:3, 3], d_w.shape), d_w]).astype(np.float32))
    ans = rs.cast_rays(rays)
    tt = ans["t_hit"].numpy().reshape(H, W)
    gid = ans["geometry_ids"].numpy().reshape(H, W)
    hit = np.isfinite(tt)
    depth = np.where(hit, tt, 0.0).astype(np.float32)
    obj = hit & (gid == mid)
    # world y of each hit: the opening is at y = -L/2; the rim is the 8 % of the length next to it
    pts_w = (d_w * tt.reshape(-1, 1)).reshape(H, W, 3) + cam2world[:3, 3]
    rim = obj & (pts_w[..., 1] <= -L / 2 + 0.08 * L)
    color = np.where(obj[..., None], np.array([200, 60, 40], np.uint8), np.array([150, 120, 90], np.uint8))
    frame = RGBDFrame(color=color.astype(np.uint8), depth_m=depth, intrinsics=INTR, cam2world=cam2world)
    return frame, Mask(obj & ~rim, "body"), Mask(rim, "rim")


@pytest.fixture(scope="module")
def lying_mug():
    return _lying_mug_scene()


def test_a_squat_mug_lying_with_its_axis_across_its_footprint_is_seen_lying(lying_mug):
    frame, _body, _rim = lying_mug
    seg = segment_object(frame, "mug")
    _, _, info = gp.propose_parts(seg.points_cam, seg.colors, seg.table.normal, seg.table.offset, gp.GeometricConfig(),
                                  normals_cam=seg.normals_cam)
    assert info["upright"] is False
    assert info.get("lying_axis") == "minor"
    assert info["cavity"] is True and info["cavity_seen_by"] == "inner wall normals"


def test_a_lying_open_mug_gets_its_rim_at_the_end_facing_the_camera_and_no_handle(lying_mug):
    frame, _body, rim = lying_mug
    seg = segment_object(frame, "mug")
    parts = segment_parts(frame, seg, "mug", backend="geometric")
    band = [p for p in parts if p.source == "geometric:band"]
    assert len(band) == 1 and band[0].name == "rim"
    assert band[0].mask.iou(rim) > 0.3, band[0].mask.iou(rim)
    assert (band[0].mask.data & rim.data).sum() > 0.6 * band[0].mask.area  # at the open end, not the bottom
    assert not any(p.name == "handle" for p in parts)  # no handle is visible: none is proposed


def test_a_squat_lone_segment_is_named_body_rather_than_handle():
    """One squat segment (a mug lying with its handle out of view) is not a grip: a grip is slender."""
    whole = gp.Segment(idx=np.arange(300), kind="chain", order=0, n_chain=1, length=0.11, cross=0.09, width=0.09,
                       thick=0.09)
    gp.name_segments([whole], ["body", "handle", "rim"], upright=False)
    assert whole.name == "body"
    rod = gp.Segment(idx=np.arange(300), kind="chain", order=0, n_chain=1, length=0.2, cross=0.02, width=0.02,
                     thick=0.02)
    gp.name_segments([rod], ["handle", "shaft", "tip"], upright=False)
    assert rod.name == "handle"  # a slender lone piece may still be tentatively called a handle


def test_naming_compares_typical_cross_sections_not_overall_extents():
    """A lying toothbrush: the handle's overall extent across the axis (slant, bend) exceeds the head's,
    but per slice the head is the wider: the head is the working end, the handle the grip."""
    head = gp.Segment(idx=np.arange(100), kind="chain", order=0, n_chain=2, length=0.025, cross=0.013, width=0.012,
                      thick=0.010)
    handle = gp.Segment(idx=np.arange(350), kind="chain", order=1, n_chain=2, length=0.148, cross=0.014, width=0.007,
                        thick=0.009)
    gp.name_segments([head, handle], ["handle", "brush head"], upright=False)
    assert (head.name, handle.name) == ("brush head", "handle")
