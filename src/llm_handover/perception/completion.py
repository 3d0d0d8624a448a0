"""The object's unseen back, by mirror symmetry checked against the depth image.

One camera sees the front of an object; a grasp across a bottle's body needs a contact on its back.
Many household objects are mirror-symmetric about a plane perpendicular to the table (bottles, mugs,
spray bottles standing or lying; tools seen edge-on), so the back is hypothesised as the front
mirrored about such a plane -- Bohg et al., "Mind the gap: robotic grasping under incomplete
observation" (ICRA 2011) -- and the hypothesis is kept only where the camera could not have seen it:

1. Candidate planes: perpendicular to the table, their normal the viewing direction (projected on the
   table) turned by ``angles_deg`` about the table normal; each is slid back from the observed centroid
   in ``offset_step_m`` steps.
2. A plane is consistent when at most ``max_violation`` of the mirrored points lie in space the depth
   image shows empty: projected into the image, the observed depth there is more than
   ``free_space_tol_m`` farther than the mirrored point (the camera saw past it: the table or the
   background behind), or as near as the point but not on the object's pixels (it would lie on the
   seen table), or the point is below the table. Pixels without depth say nothing.
3. Too near a plane puts the mirrored back in front of the seen surface, too far one past the
   silhouette (an oblique camera sees the table behind the object), so the violations of an angle's
   planes form a valley: the angle with the deepest one, and the middle of the offsets within
   ``band_tolerance`` of its floor. No plane within ``max_offset_m`` at or under ``max_violation``: no
   completion (a flat tool lying on the table -- the camera sees the table around it, so any mirrored
   copy of its top is in view).
4. The mirrored points more than ``new_point_m`` from every observed point are the completion, with
   their normals mirrored too (observed normals face the camera, i.e. out of the object, so the
   mirrored ones face out of its back). Too few of them (``min_new_share``): no completion.

The result is a hypothesis for the grasp generator (contacts and collisions on the back); the part
labels, the hold estimate and the handover keep the observed points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from llm_handover.core.geometry import observed_depth_at
from llm_handover.core.types import CameraIntrinsics, TablePlane
from llm_handover.errors import ConfigError, InputError


@dataclass(frozen=True)
class CompletionConfig:
    """Parameters of :func:`mirror_completion` (metres, degrees)."""

    angles_deg: tuple[float, ...] = (-60.0, -45.0, -30.0, -15.0, 0.0, 15.0, 30.0, 45.0, 60.0)
    offset_step_m: float = 0.0025
    min_offset_m: float = -0.01
    max_offset_m: float = 0.10
    free_space_tol_m: float = 0.008
    max_violation: float = 0.05
    new_point_m: float = 0.005
    min_new_share: float = 0.15
    max_search_points: int = 1500
    #: offsets whose violation is within this of the angle's least one form its band; the middle is kept
    band_tolerance: float = 0.01
    #: a camera looking this close to straight down sees no front/back: the hidden side is the underside
    min_view_tilt_deg: float = 15.0

    def __post_init__(self) -> None:
        if not self.angles_deg:
            raise ConfigError("completion angles_deg is empty; give at least one plane angle")
        if self.offset_step_m <= 0 or self.max_offset_m <= self.min_offset_m:
            raise ConfigError("completion offsets: need offset_step_m > 0 and max_offset_m > min_offset_m")
        if not 0.0 <= self.max_violation < 1.0:
            raise ConfigError(f"completion max_violation must be in [0, 1), got {self.max_violation}")


@dataclass(frozen=True)
class Completion:
    """The observed points plus the mirrored back (``points_cam``/``normals_cam``, observed first)."""

    applied: bool
    points_cam: np.ndarray
    normals_cam: np.ndarray
    n_observed: int
    n_added: int
    plane_normal_cam: np.ndarray | None = None
    plane_point_cam: np.ndarray | None = None
    violation: float | None = None
    reason: str = ""

    def to_dict(self) -> dict:
        return {"applied": self.applied, "n_observed": self.n_observed, "n_added": self.n_added,
                "plane_normal_cam": None if self.plane_normal_cam is None else [round(float(v), 4) for v in self.plane_normal_cam],
                "plane_point_cam": None if self.plane_point_cam is None else [round(float(v), 4) for v in self.plane_point_cam],
                "violation": None if self.violation is None else round(float(self.violation), 4), "reason": self.reason}


def _free_space(Q: np.ndarray, depth_m: np.ndarray, K: CameraIntrinsics, tol_m: float,
                object_mask: np.ndarray | None = None) -> np.ndarray:
    """(N,) whether each camera-frame point lies where the depth image saw past it -- or, given the
    object's pixel mask, on another surface it saw (the table) within ``tol_m``. A point behind (or at)
    the camera is never a surface the view allows."""
    z = Q[:, 2]
    d, row, col = observed_depth_at(Q, depth_m, K)
    bad = (d > 0) & (d > z - tol_m)
    if object_mask is None:
        bad &= d > z + tol_m
    else:  # at the seen depth: only the object's own pixels may be there
        bad &= (d > z + tol_m) | ~object_mask[row, col]
    return bad | (z <= 1e-3)


def _reflect(P: np.ndarray, n: np.ndarray, p0: np.ndarray) -> np.ndarray:
    return P - 2.0 * ((P - p0) @ n)[:, None] * n[None, :]


def mirror_completion(
    points_cam: np.ndarray,
    normals_cam: np.ndarray,
    table: TablePlane | None,
    depth_m: np.ndarray,
    intrinsics: CameraIntrinsics,
    config: CompletionConfig | None = None,
    object_mask: np.ndarray | None = None,
) -> Completion:
    """The object's back mirrored about the nearest symmetry plane the depth image allows (module doc).
    ``points_cam``/``normals_cam`` (N, 3): the observed object, normals facing the camera; ``table``: the
    supporting plane in the camera frame (None: no completion -- the planes are defined by it);
    ``object_mask``: the object's (H, W) pixels, so that a mirrored point on the seen table counts as
    seen-empty space too (without it, a thin plate's mirrored copy lying on the table passes)."""
    cfg = config or CompletionConfig()
    P = np.asarray(points_cam, float).reshape(-1, 3)
    N = np.asarray(normals_cam, float).reshape(-1, 3)
    if P.shape != N.shape:
        raise InputError(f"mirror_completion: normals {N.shape} do not match points {P.shape}")
    depth = np.asarray(depth_m, float)
    if depth.ndim != 2:
        raise InputError(f"mirror_completion: depth must be (H, W), got {depth.shape}")
    mask = None if object_mask is None else np.asarray(getattr(object_mask, "data", object_mask), bool)
    if mask is not None and mask.shape != depth.shape:
        raise InputError(f"mirror_completion: object mask {mask.shape} does not match depth {depth.shape}")

    def none(reason: str, violation: float | None = None) -> Completion:
        return Completion(False, P, N, len(P), 0, violation=violation, reason=reason)

    if table is None:
        return none("no table plane: the symmetry planes stand on it")
    if len(P) < 20:
        return none(f"only {len(P)} observed points")
    up = np.asarray(table.normal, float)
    c = P.mean(0)
    view = c / (np.linalg.norm(c) + 1e-12)  # camera at the origin of its frame
    vh = view - (view @ up) * up
    tilt = np.degrees(np.arcsin(min(1.0, float(np.linalg.norm(vh)))))
    if tilt < cfg.min_view_tilt_deg:
        return none(f"the camera looks {90 - tilt:.0f} deg down: the unseen side is the underside")
    vh /= np.linalg.norm(vh)
    rng = np.random.default_rng(0)
    S = P if len(P) <= cfg.max_search_points else P[rng.choice(len(P), cfg.max_search_points, replace=False)]
    offsets = np.arange(cfg.min_offset_m, cfg.max_offset_m + 1e-9, cfg.offset_step_m)
    normals = []
    V = np.ones((len(cfg.angles_deg), len(offsets)))
    for i, a in enumerate(np.radians(cfg.angles_deg)):
        # the plane normal: the horizontal view direction turned about the table normal
        n = np.cos(a) * vh + np.sin(a) * np.cross(up, vh)
        normals.append(n / np.linalg.norm(n))
        for j, t in enumerate(offsets):
            Q = _reflect(S, normals[-1], c + t * normals[-1])
            bad = _free_space(Q, depth, intrinsics, cfg.free_space_tol_m, mask)
            bad |= table.signed_distance(Q) < -cfg.free_space_tol_m
            V[i, j] = bad.mean()
    lowest = float(V.min())
    if lowest > cfg.max_violation:
        return none(f"no mirror plane within {cfg.max_offset_m * 100:.0f} cm agrees with the depth image "
                    f"(least {lowest:.0%} of the mirrored points in seen-empty space)", lowest)
    # too near a plane puts the mirrored back in front of the seen surface, too far one past the
    # silhouette (an oblique camera sees the table behind the object): the middle of the best band
    i = int(np.argmin(V.min(1)))
    band = np.flatnonzero(V[i] <= V[i].min() + cfg.band_tolerance)
    j = int(band[np.argmin(np.abs(band - 0.5 * (band.min() + band.max())))])
    n, t, v = normals[i], float(offsets[j]), float(V[i, j])
    p0 = c + t * n
    Q = _reflect(P, n, p0)
    NQ = N - 2.0 * (N @ n)[:, None] * n[None, :]
    keep = ~_free_space(Q, depth, intrinsics, cfg.free_space_tol_m, mask) & (table.signed_distance(Q) >= -cfg.free_space_tol_m)
    d, _ = cKDTree(P).query(Q)
    new = keep & (d > cfg.new_point_m)
    share = float(new.mean())
    if share < cfg.min_new_share:
        return none(f"the mirror plane adds little ({share:.0%} of the points are new)", v)
    return Completion(
        True, np.vstack([P, Q[new]]), np.vstack([N, NQ[new]]), len(P), int(new.sum()), plane_normal_cam=n,
        plane_point_cam=p0, violation=v,
        reason=f"mirrored about the plane {t * 100:.1f} cm behind the observed centroid ({v:.0%} of the "
               f"mirrored points in seen-empty space): {int(new.sum())} points added",
    )


__all__ = ["Completion", "CompletionConfig", "mirror_completion"]
