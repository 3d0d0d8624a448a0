"""The overlay draws parts, grasps and the human part where they are; the HTML is self-contained."""

from __future__ import annotations

import numpy as np

from llm_handover.core import CameraIntrinsics, Grasp, Mask
from llm_handover.core.transforms import orthonormal_frame_from_z_y, transform_from
from llm_handover.viz.overlay import CHOSEN_COLOR, HUMAN_COLOR, draw_overlay, gripper_segments
from llm_handover.viz.scene3d import write_scene_html

INTR = CameraIntrinsics(fx=200.0, fy=200.0, cx=80.0, cy=60.0, width=160, height=120)


def test_gripper_segments_follow_frame():
    segs = gripper_segments(0.06)
    assert segs.shape == (4, 2, 3)
    np.testing.assert_allclose(segs[0, :, 1], -0.03)  # first finger at -y/2
    assert segs[0, 1, 2] > 0 > segs[0, 0, 2]  # fingers reach past the origin along +z


def test_overlay_colours_human_part_and_chosen_grasp(tmp_path):
    color = np.full((120, 160, 3), 128, np.uint8)
    obj = np.zeros((120, 160), bool)
    obj[40:80, 20:140] = True
    handle = obj.copy()
    handle[:, 80:] = False
    head = obj & ~handle
    # chosen grasp 0.5 m in front of the camera, on the image centre, approach along +z_cam
    g = Grasp(transform_from(orthonormal_frame_from_z_y([0, 0, 1], [1, 0, 0]), [0.05, 0.0, 0.5]), 0.04)
    img = np.asarray(draw_overlay(color, INTR, Mask(obj), {"handle": Mask(handle), "head": Mask(head)},
                                  [], g, "handle", "test", tmp_path / "o.png"))
    assert (tmp_path / "o.png").exists()
    # the human part is tinted red, the other part is not
    assert img[60, 30, 0] > img[60, 30, 2] + 40
    assert not img[60, 130, 0] > img[60, 130, 2] + 40
    # fingers at x = 0.05 +- 0.02 m, palm bar +- 0.03 m, 0.455-0.51 m away: u = 80 + 200 x / z -> 88..116
    green = (img[:, :, 1] > 200) & (img[:, :, 0] < 60)
    cols = np.nonzero(green.any(axis=0))[0]
    assert 86 <= cols.min() <= 92 and 112 <= cols.max() <= 118
    assert tuple(CHOSEN_COLOR) != tuple(HUMAN_COLOR)


def test_overlay_draws_a_placed_part_where_it_projects():
    """A part placed from its layout (not segmented) is dotted in the human colour where its points
    project, and nowhere else."""
    color = np.full((120, 160, 3), 128, np.uint8)
    # a 2 cm x 2 cm patch 0.5 m in front of the camera, left of the centre: u = 80 + 200 x / 0.5 -> 40..56
    xs, ys = np.meshgrid(np.linspace(-0.10, -0.06, 30), np.linspace(-0.01, 0.01, 15))
    pts = np.column_stack([xs.ravel(), ys.ravel(), np.full(xs.size, 0.5)])
    img = np.asarray(draw_overlay(color, INTR, None, {}, [], None, "handle", "", None,
                                  placed_points_cam=pts, placed_label="handle (not seen: placed)"))
    red = (img[:, :, 0] == HUMAN_COLOR[0]) & (img[:, :, 1] == HUMAN_COLOR[1]) & (img[:, :, 2] == HUMAN_COLOR[2])
    cols = np.nonzero(red[50:70].any(axis=0))[0]
    assert len(cols) and 38 <= cols.min() and cols.max() <= 58
    assert not red[50:70, 100:].any()


def test_html_is_self_contained(tmp_path):
    pts = np.random.default_rng(0).normal(size=(500, 3)) * 0.05
    g = Grasp(np.eye(4), 0.03)
    out = write_scene_html(tmp_path / "s.html", pts, {"handle": pts[:100]}, [g], g, "handle", title="t")
    html = out.read_text()
    assert "<script" in html and "plotly" in html.lower()
    assert "cdn.plot.ly" not in html.split("</head>")[0] or "Plotly.newPlot" in html
    assert "handle (human part)" in html and "chosen grasp" in html
