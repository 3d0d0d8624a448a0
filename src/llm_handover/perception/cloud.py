"""Point clouds from depth, with the pixel <-> point correspondence kept.

Every cloud here carries ``pixels`` ((N, 2) int32, (row, col)) so a per-point label maps back to an
image mask with :func:`mask_from_pixels`. Heavy per-point work (normals, region growing) runs on a voxel
subsample; :func:`voxel_downsample` returns the representative index of each voxel and, for every input
point, the voxel it fell in, so results propagate back to all points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from llm_handover.core.geometry import backproject, voxel_index
from llm_handover.core.geometry import estimate_normals as _estimate_normals
from llm_handover.core.transforms import transform_points
from llm_handover.core.types import Mask, RGBDFrame
from llm_handover.errors import EmptyMaskError, InputError


@dataclass(frozen=True)
class FrameCloud:
    """Points of a frame's valid-depth pixels (optionally only inside a mask, optionally strided)."""

    points_cam: np.ndarray  # (N, 3) float64
    pixels: np.ndarray  # (N, 2) int32 (row, col)
    colors: np.ndarray  # (N, 3) float32 in [0, 1]

    def __len__(self) -> int:
        return len(self.points_cam)

    def points_world(self, cam2world: np.ndarray | None) -> np.ndarray:
        """Points in the world frame; raises :class:`InputError` when the camera pose is unknown."""
        if cam2world is None:
            raise InputError("cam2world is unknown for this frame; points exist only in the camera frame")
        return transform_points(cam2world, self.points_cam)


def frame_cloud(frame: RGBDFrame, mask: Mask | np.ndarray | None = None, stride: int = 1) -> FrameCloud:
    """Camera-frame cloud of every valid-depth pixel (inside ``mask``; every ``stride``-th row/column)."""
    if stride < 1 or int(stride) != stride:
        raise InputError(f"stride must be a positive integer, got {stride!r}")
    depth = frame.depth_m
    if stride > 1:
        sub = np.zeros(depth.shape, bool)
        sub[::stride, ::stride] = True
        m = sub if mask is None else sub & (mask.data if isinstance(mask, Mask) else np.asarray(mask, bool))
    else:
        m = mask
    pts, px = backproject(depth, frame.intrinsics, m)
    colors = frame.color[px[:, 0], px[:, 1]].astype(np.float32) / 255.0
    return FrameCloud(points_cam=pts, pixels=px, colors=colors)


def mask_from_pixels(pixels: np.ndarray, shape: tuple[int, int], name: str = "") -> Mask:
    """Image mask (H, W) set at the given (row, col) pixels."""
    m = np.zeros(shape, bool)
    px = np.asarray(pixels)
    if len(px):
        m[px[:, 0], px[:, 1]] = True
    return Mask(m, name=name)


def voxel_downsample(points: np.ndarray, voxel: float) -> tuple[np.ndarray, np.ndarray]:
    """Voxel subsample by index: ``(rep, inverse)`` with ``points[rep]`` one point per occupied voxel
    (the first seen) and ``inverse[i]`` the index into ``rep`` of point ``i``'s voxel
    (:func:`~llm_handover.core.geometry.voxel_index`, grid at the points' minimum corner)."""
    rep, inverse, _ = voxel_index(points, voxel, anchor="min")
    return rep, inverse


def estimate_normals(points_cam: np.ndarray, voxel: float = 0.003, knn: int = 16) -> np.ndarray:
    """Unit normals of every point, oriented toward the camera (origin), estimated on a ``voxel``
    subsample: :func:`~llm_handover.core.geometry.estimate_normals` (open3d)."""
    return _estimate_normals(points_cam, knn=knn, voxel_m=voxel)


def bbox_of(mask: np.ndarray) -> tuple[int, int, int, int]:
    """(row_min, col_min, row_max, col_max) of a non-empty boolean array (does not freeze it, unlike Mask)."""
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    if not len(rows):
        raise EmptyMaskError("mask is empty; it has no bounding box")
    return int(rows[0]), int(cols[0]), int(rows[-1]), int(cols[-1])
