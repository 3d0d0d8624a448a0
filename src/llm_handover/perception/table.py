"""The supporting table plane, found by RANSAC on a subsampled depth cloud and refined by least squares."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from llm_handover.core.types import TablePlane
from llm_handover.errors import NoTableError


@dataclass(frozen=True)
class TableFit:
    """A fitted table: the plane (camera frame, normal toward the camera), its inlier share among the
    points it was fitted to and the robust noise of the inlier residuals (metres)."""

    plane: TablePlane
    inlier_share: float
    noise_m: float
    n_points: int


def fit_table_plane(
    points_cam: np.ndarray,
    distance_m: float = 0.006,
    iterations: int = 300,
    min_inlier_share: float = 0.15,
    min_points: int = 200,
    seed: int = 0,
) -> TableFit:
    """RANSAC plane fit (open3d ``segment_plane``) then an SVD refit on the inliers.

    The normal is oriented toward the camera (the camera origin has positive height). Raises
    :class:`NoTableError` when there are too few points or the best plane holds fewer than
    ``min_inlier_share`` of them.
    """
    import open3d as o3d

    pts = np.asarray(points_cam, np.float64)
    if len(pts) < min_points:
        raise NoTableError(
            f"only {len(pts)} valid depth points to look for a table plane (need {min_points}); "
            "check that the depth image is registered and in range"
        )
    o3d.utility.random.seed(int(seed))
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    model, inliers = pc.segment_plane(float(distance_m), 3, int(iterations))
    share = len(inliers) / len(pts)
    if share < min_inlier_share:
        raise NoTableError(
            f"the largest plane in the depth holds only {share:.0%} of the points (need {min_inlier_share:.0%}); "
            "no supporting table is visible — point the camera so the table fills part of the view"
        )
    # least-squares refit on the inliers, then re-select the inliers of the refitted plane and refit
    # again until they stop changing: open3d's RANSAC runs its iterations in parallel threads and is not
    # reproducible even when seeded, the fixed point of the refit is (the same scene gives the same plane)
    mask = np.zeros(len(pts), bool)
    mask[np.asarray(inliers)] = True
    n_ref = np.asarray(model[:3], float)
    for _ in range(6):
        inl = pts[mask]
        c = inl.mean(axis=0)
        q = inl - c
        _, evecs = np.linalg.eigh(q.T @ q)
        n = evecs[:, 0]
        if np.dot(n, n_ref) < 0:
            n = -n
        d = -float(n @ c)
        new_mask = np.abs(pts @ n + d) <= distance_m
        if new_mask.sum() < 3 or np.array_equal(new_mask, mask):
            break
        mask = new_mask
    if d < 0:  # orient toward the camera: the origin must lie above the table
        n, d = -n, -d
    res = inl @ n + d
    noise = float(1.4826 * np.median(np.abs(res - np.median(res))))
    return TableFit(TablePlane(normal=n / np.linalg.norm(n), offset=d, frame="cam"), share, noise, len(pts))
