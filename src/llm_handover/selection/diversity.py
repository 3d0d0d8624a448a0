"""Furthest point sampling of grasp candidates and the paper's spread check with bounded regeneration.

FPS here is the project's own numpy loop on grasp centres (O(N k)): candidate sets hold at most a few
hundred grasps, where it takes ~0.1 ms; the ``fpsample`` package pays off only for large clouds.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np

from llm_handover.core.geometry import farthest_point_sampling
from llm_handover.core.types import Grasp
from llm_handover.errors import InputError, NoFeasibleGraspError

log = logging.getLogger(__name__)

#: the paper's rule: at least two of the k candidates lie >= this fraction of the dominant side apart
SPREAD_FRACTION = 1.0 / 3.0


@dataclass(frozen=True)
class DiverseSubset:
    """``grasps``: the k (or fewer) FPS-diverse candidates, the first being the best-scored grasp (of the
    preferred ones, when ``diverse_subset`` was given a preference).

    ``max_pair_distance_m``: largest distance between two of their centres; ``required_m``: the spread
    the check asked for; ``satisfied``: whether it was met; ``regenerations``: how many times the
    candidate pool was regenerated (bounded by ``max_regenerations``); ``pool_size``: grasps the FPS
    chose from.
    """

    grasps: tuple[Grasp, ...]
    indices: tuple[int, ...]
    max_pair_distance_m: float
    required_m: float
    satisfied: bool
    regenerations: int
    pool_size: int


def fps_indices(centers: np.ndarray, k: int, start: int = 0, chosen: Sequence[int] = ()) -> np.ndarray:
    """Greedy furthest point sampling of ``k`` of (N, 3) ``centers`` starting from index ``start``, or
    continuing from the indices already ``chosen``
    (:func:`~llm_handover.core.geometry.farthest_point_sampling`)."""
    return farthest_point_sampling(centers, k, start=start, chosen=chosen)


def max_pair_distance(centers: np.ndarray) -> float:
    c = np.asarray(centers, float)
    if len(c) < 2:
        return 0.0
    d = np.linalg.norm(c[:, None] - c[None], axis=-1)
    return float(d.max())


def spread_required(dominant_side_m: float) -> float:
    """The spread the paper asks of the diverse set: 1/3 of the object's dominant side."""
    return SPREAD_FRACTION * float(dominant_side_m)


def diverse_subset(
    grasps: Sequence[Grasp],
    k: int = 10,
    min_separation_m: float | None = None,
    dominant_side_m: float | None = None,
    regenerate: Callable[[int], Iterable[Grasp]] | None = None,
    max_regenerations: int = 3,
    preferred: Callable[[Sequence[Grasp]], np.ndarray] | None = None,
    preferred_share: float = 0.5,
) -> DiverseSubset:
    """The ``k`` most spatially diverse grasps (FPS on centres, starting at the best score).

    The spread check: at least two of them must lie ``min_separation_m`` apart (default: 1/3 of
    ``dominant_side_m``, the paper's rule). When they do not, ``regenerate(attempt)`` (attempt = 1, 2,
    ...) is called for new candidates, which join the pool, at most ``max_regenerations`` times. If the
    check still fails the subset is returned with ``satisfied=False`` (reported, not an error): a small
    object may not offer such a spread.

    ``preferred``: a mask over the pool (e.g. the grasps off the person's part); up to
    ``preferred_share`` of the k candidates are sampled among those first (FPS from their best score),
    the rest by FPS over the whole pool continuing from them -- so a small part the robot should hold
    (a toothbrush head, a bottle's neck) is not left with one or two candidates of ten.
    """
    if k < 1:
        raise InputError(f"k must be >= 1, got {k}")
    if min_separation_m is None:
        min_separation_m = spread_required(dominant_side_m) if dominant_side_m is not None else 0.0
    if min_separation_m < 0 or not np.isfinite(min_separation_m):
        raise InputError(f"min_separation_m must be a finite non-negative distance, got {min_separation_m}")
    pool = list(grasps)
    regenerations = 0
    while True:
        if pool:
            scores = np.array([g.score for g in pool])
            centers = np.array([g.center for g in pool])
            chosen: list[int] = []
            if preferred is not None:
                pref = np.flatnonzero(np.asarray(preferred(pool), bool))
                n_pref = min(len(pref), int(np.ceil(preferred_share * k)))
                if n_pref:
                    sub = fps_indices(centers[pref], n_pref, start=int(np.argmax(scores[pref])))
                    chosen = [int(pref[i]) for i in sub]
            idx = fps_indices(centers, k, start=int(np.argmax(scores)), chosen=chosen)
            spread = max_pair_distance(centers[idx])
        else:
            idx, spread = np.empty(0, np.int64), 0.0
        ok = bool(pool) and (spread >= min_separation_m - 1e-12)
        if ok or regenerate is None or regenerations >= max_regenerations:
            break
        regenerations += 1
        try:
            new = list(regenerate(regenerations))
        except NoFeasibleGraspError as e:  # a regeneration that finds nothing adds nothing
            log.info("regeneration %d found no grasp: %s", regenerations, e)
            new = []
        log.info("diversity check: spread %.3f m < %.3f m; regeneration %d added %d grasps",
                 spread, min_separation_m, regenerations, len(new))
        pool.extend(new)
    if not pool:
        raise NoFeasibleGraspError("no grasp candidates to choose from (after regeneration)", reason="no_candidates")
    if not ok:
        log.warning("diversity check not met after %d regenerations: spread %.3f m < %.3f m",
                    regenerations, spread, min_separation_m)
    return DiverseSubset(
        grasps=tuple(pool[i] for i in idx),
        indices=tuple(int(i) for i in idx),
        max_pair_distance_m=spread,
        required_m=float(min_separation_m),
        satisfied=ok,
        regenerations=regenerations,
        pool_size=len(pool),
    )


def off_part_mask(part_points: Mapping[str, np.ndarray], human_part: str
                  ) -> Callable[[Sequence[Grasp]], np.ndarray] | None:
    """A ``preferred`` mask for :func:`diverse_subset`: True where a grasp's nearest point among
    ``part_points`` (same frame as the grasps) belongs to a part other than ``human_part`` (``a+b``: any of
    them). None when the human part has no points (nothing to prefer against)."""
    from scipy.spatial import cKDTree

    names = [n for n, p in part_points.items() if len(p)]
    human = set(human_part.split("+")) if human_part else set()
    if not names or not (human & set(names)):
        return None
    tree = cKDTree(np.vstack([np.asarray(part_points[n], float) for n in names]))
    label = np.concatenate([np.full(len(part_points[n]), i) for i, n in enumerate(names)])
    off = np.array([n not in human for n in names])

    def mask(grasps: Sequence[Grasp]) -> np.ndarray:
        if not len(grasps):
            return np.zeros(0, bool)
        _, i = tree.query(np.array([g.center for g in grasps]))
        return off[label[i]]

    return mask
