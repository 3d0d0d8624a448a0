"""Stage 4 -- grasp generation: candidate Franka Panda grasps from the object's point cloud.

Backends by name (:data:`BACKENDS`): ``antipodal`` (embedded default, :mod:`.antipodal`) and
``edgegrasp`` (optional, local checkpoint, :mod:`.edgegrasp`). Every grasp uses the project's gripper
frame (origin between the fingertip pads, +z approach, +y closing; docs/conventions.md).
"""

from __future__ import annotations

import logging
import time
from typing import Any, Callable

import numpy as np

from llm_handover.core.transforms import check_points
from llm_handover.core.types import TablePlane
from llm_handover.core.registry import Registry
from llm_handover.errors import InputError
from llm_handover.grasping.antipodal import AntipodalConfig, check_cloud, sample_antipodal
from llm_handover.grasping.gripper import GRASP_IN_HAND_Z, PANDA, PandaHand, hand_collides, hand_min_height
from llm_handover.grasping.types import GraspSet

log = logging.getLogger(__name__)


#: backend name -> generator(points, normals, table, scene_points, seed, frame, **cfg) -> (grasps, stats)
BACKENDS: Registry[Callable[..., Any]] = Registry("grasp backend")


@BACKENDS.register("antipodal")
def _antipodal(points, normals, table, scene_points, seed, frame, **cfg):
    return sample_antipodal(points, normals, table, scene_points, seed=seed, frame=frame,
                            config=AntipodalConfig.from_kwargs(**cfg))


@BACKENDS.register("edgegrasp")
def _edgegrasp(points, normals, table, scene_points, seed, frame, **cfg):
    from llm_handover.grasping.edgegrasp import sample_edgegrasp

    return sample_edgegrasp(points, normals, table, scene_points, seed=seed, frame=frame, **cfg)


def generate_grasps(
    points_cam: np.ndarray,
    normals_cam: np.ndarray,
    table: TablePlane | None,
    scene_points_cam: np.ndarray | None = None,
    backend: str = "antipodal",
    n_samples: int = 64,
    seed: int = 0,
    frame: str = "cam",
    **cfg: Any,
) -> GraspSet:
    """Grasp candidates for the object cloud ``points_cam`` (N, 3) with unit normals (N, 3).

    ``table``: the supporting plane in the same frame (hand corners must stay above it), or None.
    ``scene_points_cam``: other points the hand must not hit (clutter); the object's own points are
    always checked. ``backend``: a name in :data:`BACKENDS`. ``n_samples``: seed points sampled on the
    object. Extra ``cfg`` goes to the backend (antipodal: :class:`AntipodalConfig` fields).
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
    grasps, stats = generate(P, Nn, table, S, seed, frame, n_samples=n_samples, **cfg)
    stats = dict(stats, backend=backend, seed=seed, total_ms=round((time.perf_counter() - t0) * 1e3, 2))
    log.info("grasping[%s]: %d grasps in %.1f ms", backend, len(grasps), stats["total_ms"])
    return GraspSet(grasps=tuple(grasps), stats=stats, backend=backend)


def estimate_normals(points: np.ndarray, k: int = 16, viewpoint=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Unit normals of (N, 3) points: the least-variance direction of each point's ``k`` nearest
    neighbours (scipy KD-tree + batched 3x3 eigen-decompositions; single-threaded, ~10 ms for 10k
    points), oriented toward ``viewpoint`` (the camera origin for camera-frame points)."""
    from scipy.spatial import cKDTree

    P = check_points(points, "points")
    if len(P) < 3:
        raise InputError(f"normal estimation needs at least 3 points, got {len(P)}")
    k = int(min(max(k, 3), len(P)))
    _, nb = cKDTree(P).query(P, k=k)
    Q = P[nb]
    Q = Q - Q.mean(axis=1, keepdims=True)
    cov = np.matmul(np.swapaxes(Q, 1, 2), Q)
    _, evecs = np.linalg.eigh(cov)
    n = evecs[:, :, 0]
    if viewpoint is not None:
        flip = np.sum(n * (np.asarray(viewpoint, float) - P), axis=1) < 0
        n[flip] *= -1
    return n / np.linalg.norm(n, axis=1, keepdims=True)


__all__ = [
    "AntipodalConfig",
    "BACKENDS",
    "GRASP_IN_HAND_Z",
    "GraspSet",
    "PANDA",
    "PandaHand",
    "estimate_normals",
    "generate_grasps",
    "hand_collides",
    "hand_min_height",
]
