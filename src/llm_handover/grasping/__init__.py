"""Stage 4 -- grasp generation: candidate Franka Panda grasps from the object's point cloud.

Backends by name (:data:`BACKENDS`): ``antipodal`` (embedded default, :mod:`.antipodal`) and
``vn-edgegrasp`` (alias ``edgegrasp``; optional: torch and the published VN-EdgeGrasp parameters in a
local folder, :mod:`.vn_edgegrasp`). Every grasp uses the project's gripper
frame (origin between the fingertip pads, +z approach, +y closing; docs/conventions.md).
"""

from __future__ import annotations

import logging
import time
from typing import Any, Callable

import numpy as np

from llm_handover.core.geometry import estimate_normals as _estimate_normals
from llm_handover.core.transforms import check_points
from llm_handover.core.types import TablePlane
from llm_handover.core.registry import Registry
from llm_handover.errors import InputError
from llm_handover.grasping.antipodal import AntipodalConfig, check_cloud, sample_antipodal
from llm_handover.grasping.gripper import GRASP_IN_HAND_Z, PANDA, PandaHand, hand_collides, hand_min_height
from llm_handover.grasping.config import GraspingConfig
from llm_handover.grasping.hold import hold_estimates
from llm_handover.grasping.refine import ClearanceMove, ClearanceRefinement, RefineConfig, refine_for_clearance
from llm_handover.grasping.types import GraspSet

log = logging.getLogger(__name__)


#: backend name -> generator(points, normals, table, scene_points, seed, frame, **cfg) -> (grasps, stats)
BACKENDS: Registry[Callable[..., Any]] = Registry("grasp backend")


@BACKENDS.register("antipodal")
def _antipodal(points, normals, table, scene_points, seed, frame, **cfg):
    return sample_antipodal(points, normals, table, scene_points, seed=seed, frame=frame,
                            config=AntipodalConfig.from_kwargs(**cfg))


def _vn_edgegrasp(points, normals, table, scene_points, seed, frame, **cfg):
    from llm_handover.grasping.vn_edgegrasp import sample_vn_edgegrasp

    return sample_vn_edgegrasp(points, normals, table, scene_points, seed=seed, frame=frame, **cfg)


BACKENDS.register("vn-edgegrasp", _vn_edgegrasp)


def check_vn_edgegrasp_available(checkpoint: str | None = None) -> None:
    """Raise :class:`BackendUnavailableError` now if torch or a VN-EdgeGrasp parameter file is missing."""
    from llm_handover.grasping.vn_edgegrasp import check_available

    check_available(checkpoint)

# ``edgegrasp`` runs the same network and procedure: the plain EdgeGrasp release's global embedding is
# not retrievable, so the name now runs the published VN-EdgeGrasp parameters
BACKENDS.register("edgegrasp", _vn_edgegrasp)


def generate_grasps(
    points_cam: np.ndarray,
    normals_cam: np.ndarray,
    table: TablePlane | None,
    scene_points_cam: np.ndarray | None = None,
    backend: str = "antipodal",
    n_samples: int | None = None,
    seed: int = 0,
    frame: str = "cam",
    **cfg: Any,
) -> GraspSet:
    """Grasp candidates for the object cloud ``points_cam`` (N, 3) with unit normals (N, 3).

    ``table``: the supporting plane in the same frame (hand corners must stay above it), or None.
    ``scene_points_cam``: other points the hand must not hit (clutter); the object's own points are
    always checked. ``backend``: a name in :data:`BACKENDS`. ``n_samples``: seed points sampled on the
    object (None: the backend's default, antipodal 64, vn-edgegrasp 32 as upstream). Extra ``cfg`` goes to the backend (antipodal: :class:`AntipodalConfig` fields).
    Returns a :class:`GraspSet` sorted by score; raises :class:`NoFeasibleGraspError` (with ``reason``)
    when no grasp survives, :class:`BackendUnavailableError` when an optional backend cannot run.
    """
    generate = BACKENDS.get(backend)
    if table is not None and not isinstance(table, TablePlane):
        raise InputError(f"table must be a TablePlane or None, got {type(table).__name__}")
    if table is not None and table.frame != frame:
        raise InputError(f"table is in frame {table.frame!r} but the points are in {frame!r}")
    P, Nn = check_cloud(points_cam, normals_cam)
    S = None if scene_points_cam is None else check_points(scene_points_cam, "scene_points_cam")
    t0 = time.perf_counter()
    if n_samples is not None:
        cfg["n_samples"] = int(n_samples)
    grasps, stats = generate(P, Nn, table, S, seed, frame, **cfg)
    stats = dict(stats, backend=backend, seed=seed, total_ms=round((time.perf_counter() - t0) * 1e3, 2))
    log.info("grasping[%s]: %d grasps in %.1f ms", backend, len(grasps), stats["total_ms"])
    return GraspSet(grasps=tuple(grasps), stats=stats, backend=backend)


def estimate_normals(points: np.ndarray, k: int = 16, viewpoint=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Unit normals of (N, 3) points from their ``k`` nearest neighbours, oriented toward ``viewpoint``
    (the camera origin for camera-frame points): :func:`llm_handover.core.geometry.estimate_normals`
    (open3d) on every point."""
    P = check_points(points, "points")
    if len(P) < 3:
        raise InputError(f"normal estimation needs at least 3 points, got {len(P)}")
    return _estimate_normals(P, knn=int(min(max(k, 3), len(P))), voxel_m=0.0, viewpoint=viewpoint)


__all__ = [
    "AntipodalConfig",
    "check_vn_edgegrasp_available",
    "BACKENDS",
    "ClearanceMove",
    "ClearanceRefinement",
    "GRASP_IN_HAND_Z",
    "GraspSet",
    "GraspingConfig",
    "RefineConfig",
    "hold_estimates",
    "refine_for_clearance",
    "PANDA",
    "PandaHand",
    "estimate_normals",
    "generate_grasps",
    "hand_collides",
    "hand_min_height",
]
