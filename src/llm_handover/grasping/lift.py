"""The lift's collision check on a cluttered table: the closed hand and the grasped object swept up the
lift path against the other objects' points.

The generator (grasping.antipodal) already keeps the hand's approach and the fingers' closing clear of
every scene point. After the fingers close, the robot lifts the object ``height_m`` straight up (the
table normal; simulation: ``lift_height_m`` = 0.15 m). Two things can meet a neighbour on the way:

* **the hand** (palm and fingers closed at the grasp's width): a side grasp's fingers rise through
  whatever overhangs them. :func:`hand_lift_hits` counts, per grasp, the obstacle points the hand's boxes
  (gripper frame, grown by ``margin_m``) pass through for some lift ``t`` in ``[0, height_m]`` -- exactly,
  per box and point, by intersecting the three axis slabs of the box with the segment the point traces in
  the moving gripper frame (no sampling of ``t``); vectorised over grasps x points.
* **the object** itself, whatever the grasp: a neighbour lying *on* the object (a toothbrush across a
  stapler) is carried up with it and falls off during the carry. :func:`object_lift_hits` projects the
  object's points onto the table plane (``cell_m`` grid), closes the footprint by ``close_m`` (the strip a
  neighbour on top hides from the camera) and erodes it by ``edge_m`` (a neighbour touching the object's
  side projects onto its edge, and lifting does not carry it), and counts the obstacle points inside the
  footprint that lie more than ``above_m`` above the object's lowest point there. This one does not depend
  on the grasp: no grasp avoids it.

:func:`check_lift` applies both to a candidate list: grasps whose hand hits more than ``max_points`` are
removed (all kept, ranked by hits, when every one of them would hit), and the object's result is
reported for the caller to act on (the pipeline: ``on_object_covered``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from llm_handover.core.geometry import plane_basis
from llm_handover.core.transforms import check_points
from llm_handover.core.types import Grasp
from llm_handover.errors import InputError
from llm_handover.grasping.gripper import PANDA, PandaHand

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LiftCheckConfig:
    """Parameters of the lift check (metres). ``enabled``: applied on tables with several objects."""

    enabled: bool = True
    height_m: float = 0.15  # the simulation's lift_height_m
    margin_m: float = 0.003  # hand boxes grown by this (voxel means stand for the points around them)
    max_points: int = 0  # hand: obstacle points allowed in the swept hand
    table_band_m: float = 0.008  # obstacle points this close to the table are the table
    cell_m: float = 0.004  # object footprint grid
    close_m: float = 0.016  # footprint closing radius (a neighbour on top hides a strip of the object)
    edge_m: float = 0.008  # footprint erosion: a neighbour at the object's edge touches its side
    above_m: float = 0.01  # a covering point lies this much above the object's lowest point beneath it
    min_object_hits: int = 8  # this many covering points (4 mm voxels) make a neighbour lying on the object

    def __post_init__(self) -> None:
        for name in ("height_m", "cell_m"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise InputError(f"LiftCheckConfig.{name} must be > 0 metres, got {v!r}")


@dataclass(frozen=True)
class LiftCheck:
    """The lift check of a candidate list: ``kept`` (indices into the input, in order), per input grasp
    its hand hits, and the obstacle points lying on the object (``object_hits``; ``covered`` when at
    least ``min_object_hits``)."""

    kept: tuple[int, ...]
    hand_hits: tuple[int, ...]
    object_hits: int
    covered: bool
    all_hit: bool = False  # every grasp's hand would hit: none removed

    def to_dict(self) -> dict:
        return {"kept": len(self.kept), "of": len(self.hand_hits), "rejected": len(self.hand_hits) - len(self.kept),
                "object_hits": self.object_hits, "covered": self.covered, "all_hit": self.all_hit}


def hand_lift_hits(grasp2frame: np.ndarray, widths: np.ndarray, obstacles: np.ndarray, up: np.ndarray,
                   height_m: float, margin_m: float = 0.003, hand: PandaHand = PANDA) -> np.ndarray:
    """(M,) number of ``obstacles`` (K, 3) the closed hand of each grasp (``grasp2frame`` (M, 4, 4),
    ``widths`` (M,)) passes through while it rises ``height_m`` along the unit ``up`` (same frame)."""
    T = np.asarray(grasp2frame, float).reshape(-1, 4, 4)
    W = np.asarray(widths, float).reshape(-1)
    Q = check_points(obstacles, "obstacles")
    out = np.zeros(len(T), np.int64)
    if len(Q) == 0 or len(T) == 0:
        return out
    u = np.asarray(up, float)
    u = u / np.linalg.norm(u)
    reach = hand.palm_half_y + abs(hand.palm_z_lo) + margin_m
    for m in range(len(T)):
        R, c = T[m, :3, :3], T[m, :3, 3]
        rel = Q - c
        # only points within the hand's reach of the lift segment can be hit
        s = np.clip(rel @ u, 0.0, height_m)
        near = np.einsum("ij,ij->i", rel - s[:, None] * u, rel - s[:, None] * u) <= reach**2
        if not near.any():
            continue
        L = rel[near] @ R  # gripper-frame coordinates at t = 0
        ul = R.T @ u  # the lift direction in the gripper frame
        hit = np.zeros(len(L), bool)
        for lo, hi in hand.hand_boxes(W[m]):
            hit |= _segment_meets_box(L, ul, height_m, lo - margin_m, hi + margin_m)
        out[m] = int(hit.sum())
    return out


def _segment_meets_box(L: np.ndarray, u: np.ndarray, height_m: float, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Which points ``L - t u`` (t in [0, height_m]) enter the box [lo, hi]: the slab method."""
    t0 = np.zeros(len(L))
    t1 = np.full(len(L), float(height_m))
    for i in range(3):
        if abs(u[i]) < 1e-12:
            inside = (L[:, i] >= lo[i]) & (L[:, i] <= hi[i])
            t1 = np.where(inside, t1, -1.0)
            continue
        a = (L[:, i] - hi[i]) / u[i]
        b = (L[:, i] - lo[i]) / u[i]
        t0 = np.maximum(t0, np.minimum(a, b))
        t1 = np.minimum(t1, np.maximum(a, b))
    return t0 <= t1


def object_lift_hits(object_points: np.ndarray, obstacles: np.ndarray, up: np.ndarray,
                     config: LiftCheckConfig = LiftCheckConfig()) -> int:
    """Number of ``obstacles`` lying on the object (see the module doc): inside its closed-then-eroded
    footprint on the plane normal to ``up`` and more than ``above_m`` above its lowest point there."""
    from scipy import ndimage

    P = check_points(object_points, "object_points")
    Q = check_points(obstacles, "obstacles")
    if len(P) == 0 or len(Q) == 0:
        return 0
    u = np.asarray(up, float)
    u = u / np.linalg.norm(u)
    a, b = plane_basis(u)
    cell = config.cell_m
    pad = int(np.ceil(config.close_m / cell)) + 2
    pa, pb, ph = P @ a, P @ b, P @ u
    oa, ob = pa.min() - pad * cell, pb.min() - pad * cell
    shape = (int((pa.max() - oa) / cell) + pad + 1, int((pb.max() - ob) / cell) + pad + 1)
    ia, ib = ((pa - oa) / cell).astype(int), ((pb - ob) / cell).astype(int)
    low = np.full(shape, np.inf)
    np.minimum.at(low, (ia, ib), ph)
    foot = np.isfinite(low)
    r_close = max(1, int(round(config.close_m / cell)))
    disk = _disk(r_close)
    closed = ndimage.binary_closing(foot, structure=disk)
    inner = ndimage.binary_erosion(closed, structure=_disk(max(1, int(round(config.edge_m / cell)))))
    # the lowest object point near each cell (a hidden strip takes its neighbours' floor)
    floor = -ndimage.maximum_filter(np.where(foot, -low, -np.inf), footprint=disk)
    qa, qb = ((Q @ a - oa) / cell).astype(int), ((Q @ b - ob) / cell).astype(int)
    ok = (qa >= 0) & (qa < shape[0]) & (qb >= 0) & (qb < shape[1])
    qa, qb, qh = qa[ok], qb[ok], (Q @ u)[ok]
    on = inner[qa, qb] & (qh > floor[qa, qb] + config.above_m)
    return int(on.sum())


def _disk(r: int) -> np.ndarray:
    y, x = np.mgrid[-r : r + 1, -r : r + 1]
    return x * x + y * y <= r * r


def check_lift(grasps: Sequence[Grasp], object_points: np.ndarray, obstacles: np.ndarray, table,
               config: LiftCheckConfig = LiftCheckConfig(), hand: PandaHand = PANDA,
               hand_obstacles: np.ndarray | None = None) -> LiftCheck:
    """The lift check of ``grasps`` (one frame with ``object_points``, ``obstacles`` and the
    :class:`~llm_handover.core.types.TablePlane` ``table``, whose normal is the lift direction).
    ``hand_obstacles``: the points the hand's lift is checked against instead of ``obstacles`` (the
    neighbours with their unseen volume, grasping.clutter); the cover test always uses ``obstacles``."""
    if table is None:
        raise InputError("the lift check needs the table plane (its normal is the lift direction)")
    Q = check_points(obstacles, "obstacles")
    Q = Q[table.signed_distance(Q) > config.table_band_m]
    H = Q if hand_obstacles is None else check_points(hand_obstacles, "hand_obstacles")
    if hand_obstacles is not None:
        H = H[table.signed_distance(H) > config.table_band_m]
    up = np.asarray(table.normal, float)
    if not grasps:
        return LiftCheck((), (), 0, False)
    poses = np.stack([np.asarray(g.pose, float) for g in grasps])
    hits = hand_lift_hits(poses, np.array([g.width for g in grasps]), H, up, config.height_m, config.margin_m, hand)
    kept = tuple(int(i) for i in np.flatnonzero(hits <= config.max_points))
    all_hit = not kept
    if all_hit:  # nothing clears: keep every grasp, fewest hits first (the selector still chooses)
        kept = tuple(int(i) for i in np.argsort(hits, kind="stable"))
    n_obj = object_lift_hits(object_points, Q, up, config)
    return LiftCheck(kept, tuple(int(h) for h in hits), n_obj, n_obj >= config.min_object_hits, all_hit)


__all__ = ["LiftCheck", "LiftCheckConfig", "check_lift", "hand_lift_hits", "object_lift_hits"]
