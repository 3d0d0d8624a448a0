"""2D overlay of a run: object and part masks with names, candidate grasps, the chosen grasp, the human part.

Only depends on core types; the pipeline calls :func:`draw_overlay` and writes the PNG into the run folder.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from llm_handover.core.transforms import transform_points
from llm_handover.core.types import CameraIntrinsics, Grasp, Mask

#: Distinct part colours (RGB), cycled.
PART_COLORS = [
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (148, 103, 189), (140, 86, 75),
    (227, 119, 194), (188, 189, 34), (23, 190, 207),
]
HUMAN_COLOR = (230, 30, 30)
CHOSEN_COLOR = (0, 230, 0)
CANDIDATE_COLOR = (235, 235, 235)

#: Gripper wireframe in the gripper frame (metres): (start, end) segments; fingers end at z = +0.01.
_FINGER_DEPTH_M = 0.045
_STEM_M = 0.05


def gripper_segments(width: float) -> np.ndarray:
    """(S, 2, 3) line segments of a schematic Panda hand in the gripper frame (+z approach, +y closing)."""
    h = width / 2.0
    z0, z1 = -_FINGER_DEPTH_M, 0.01
    return np.array(
        [
            [[0, -h, z0], [0, -h, z1]],  # finger 1
            [[0, h, z0], [0, h, z1]],  # finger 2
            [[0, -h - 0.01, z0], [0, h + 0.01, z0]],  # palm bar
            [[0, 0, z0], [0, 0, z0 - _STEM_M]],  # wrist stem
        ],
        dtype=np.float64,
    )


def _font(size: int) -> ImageFont.ImageFont:
    for name in ("DejaVuSans-Bold.ttf", "DejaVuSans.ttf"):
        try:
            return ImageFont.truetype(name, size)
        except OSError:
            continue
    return ImageFont.load_default()


def _project(intr: CameraIntrinsics, pts_cam: np.ndarray) -> np.ndarray | None:
    if np.any(pts_cam[:, 2] <= 1e-3):
        return None
    return intr.project(pts_cam)


def _draw_grasp(draw: ImageDraw.ImageDraw, intr: CameraIntrinsics, grasp2cam: np.ndarray, width: float,
                color: tuple[int, int, int], line: int) -> None:
    segs = gripper_segments(max(width, 0.01))
    pts = transform_points(grasp2cam, segs.reshape(-1, 3))
    uv = _project(intr, pts)
    if uv is None:
        return
    uv = uv.reshape(-1, 2, 2)
    for (u0, v0), (u1, v1) in uv:
        draw.line([(u0, v0), (u1, v1)], fill=color, width=line)


def _label(draw: ImageDraw.ImageDraw, u: float, v: float, text: str, color: Sequence[int], font: Any) -> None:
    """``text`` centred at pixel (u, v) on a black box, in a lighter shade of ``color``."""
    tw = draw.textlength(text, font=font)
    draw.rectangle([u - tw / 2 - 3, v - 9, u + tw / 2 + 3, v + 9], fill=(0, 0, 0))
    draw.text((u - tw / 2, v - 8), text, fill=tuple(min(255, x + 60) for x in color), font=font)


def draw_overlay(
    color: np.ndarray,
    intrinsics: CameraIntrinsics,
    object_mask: Mask | None,
    part_masks: Mapping[str, Mask],
    candidates_cam: Sequence[Grasp] = (),
    chosen_cam: Grasp | None = None,
    human_part: str | None = None,
    title: str = "",
    out_path: str | Path | None = None,
    placed_points_cam: np.ndarray | None = None,
    placed_label: str = "",
) -> Image.Image:
    """Render the overlay; save it to ``out_path`` when given. Grasps must be in the camera frame.
    ``placed_points_cam``: a part that was not seen but placed from its layout (drawn as red dots where
    it projects, labelled ``placed_label``)."""
    img = np.asarray(color, dtype=np.float32).copy()
    if object_mask is not None and not object_mask.empty:
        img[~object_mask.data] *= 0.55  # dim the background
    names = list(part_masks)
    for i, name in enumerate(names):
        m = part_masks[name].data
        c = np.array(HUMAN_COLOR if human_part and human_part in name.split("+") else PART_COLORS[i % len(PART_COLORS)])
        img[m] = 0.45 * img[m] + 0.55 * c
    pil = Image.fromarray(np.clip(img, 0, 255).astype(np.uint8))
    draw = ImageDraw.Draw(pil)
    font = _font(13)
    if object_mask is not None and not object_mask.empty:
        edge = object_mask.data & ~_erode(object_mask.data)
        rr, cc = np.nonzero(edge)
        for r, c_ in zip(rr[::2], cc[::2]):
            draw.point((int(c_), int(r)), fill=(255, 255, 255))
    placed_uv = np.zeros((0, 2))
    if placed_points_cam is not None and len(placed_points_cam):  # under the labels
        P = np.asarray(placed_points_cam, float).reshape(-1, 3)
        placed_uv = intrinsics.project(P[P[:, 2] > 1e-6])
        for u, v in placed_uv[::2]:
            draw.point((float(u), float(v)), fill=HUMAN_COLOR)
    for i, name in enumerate(names):
        m = part_masks[name]
        if m.empty:
            continue
        rr, cc = np.nonzero(m.data)
        u, v = float(np.median(cc)), float(np.median(rr))
        is_human = bool(human_part and human_part in name.split("+"))
        label = f"{name} (human)" if is_human else name
        _label(draw, u, v, label, HUMAN_COLOR if is_human else PART_COLORS[i % len(PART_COLORS)], font)
    if placed_label and len(placed_uv):  # above the placed part
        _label(draw, float(np.median(placed_uv[:, 0])), float(np.min(placed_uv[:, 1])) - 12.0, placed_label,
               HUMAN_COLOR, font)
    # grasps last, so labels never hide them
    for g in candidates_cam:
        _draw_grasp(draw, intrinsics, g.pose, g.width, CANDIDATE_COLOR, 1)
    if chosen_cam is not None:
        _draw_grasp(draw, intrinsics, chosen_cam.pose, chosen_cam.width, (0, 0, 0), 5)
        _draw_grasp(draw, intrinsics, chosen_cam.pose, chosen_cam.width, CHOSEN_COLOR, 3)
    if title:
        draw.rectangle([0, 0, pil.width, 22], fill=(0, 0, 0))
        draw.text((6, 3), title[:110], fill=(255, 255, 255), font=font)
    legend = "green: chosen grasp   white: candidates   red: human part"
    draw.rectangle([0, pil.height - 20, pil.width, pil.height], fill=(0, 0, 0))
    draw.text((6, pil.height - 18), legend, fill=(220, 220, 220), font=_font(12))
    if out_path is not None:
        Path(out_path).parent.mkdir(parents=True, exist_ok=True)
        pil.save(out_path)
    return pil


def _erode(m: np.ndarray) -> np.ndarray:
    out = m.copy()
    out[1:] &= m[:-1]
    out[:-1] &= m[1:]
    out[:, 1:] &= m[:, :-1]
    out[:, :-1] &= m[:, 1:]
    return out
