"""The lift on a cluttered table: which path the robot lifts the grasped object along, and whether the
closed hand and the held object clear the other objects' points on it.

The generator (grasping.antipodal) already keeps the hand's approach and the fingers' closing clear of
every scene point. After the fingers close, the robot lifts the object ``height_m`` (simulation:
``lift_height_m`` = 0.15 m) -- straight up the table normal, unless that drags a neighbour:

* **the held object** moves with the hand. An object resting against a neighbour that is lifted straight
  up slides along it and drags it up by friction or tips it. :func:`object_path_contacts` sweeps the
  object's points along a path (sampled every ``sample_m``) and counts the neighbour points that come
  within ``contact_m`` of it without receding (by ``separate_ratio`` x the motion). When the straight lift
  has more than ``max_object_points`` of them, :func:`candidate_paths` offers slides away from the
  touching points (:func:`away_direction`) -- ``slide_m`` sideways while rising ``slide_rise_m``, then
  straight up. This does not depend on the grasp.
* **the hand** (palm and fingers closed at the grasp's width): a side grasp's fingers rise through
  whatever overhangs them, a slide can push the palm into a neighbour. :func:`hand_path_hits` counts, per
  grasp, the obstacle points the hand's boxes (gripper frame, grown by ``margin_m``) pass through along a
  polyline path -- exactly, per box, point and segment, by intersecting the three axis slabs of the box
  with the segment the point traces in the moving gripper frame (no sampling); vectorised over grasps x
  points. :func:`hand_lift_hits` is the straight lift's case.
* **a neighbour lying on the object** (a toothbrush across a stapler) is carried up with it whatever the
  path. :func:`object_lift_hits` projects the object's points onto the table plane (``cell_m`` grid),
  closes the footprint by ``close_m`` (the strip a neighbour on top hides from the camera) and erodes it
  by ``edge_m`` (a neighbour touching the object's side projects onto its edge, and lifting does not carry
  it), and counts the obstacle points inside the footprint that lie more than ``above_m`` above the
  object's lowest point there.

:func:`check_lift` applies all three to a candidate list and gives each kept grasp its path (see there);
the covering result is reported for the caller to act on (the pipeline: ``on_object_covered``).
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
    # the lift's path (plan_lift_paths): the held object touches a neighbour point closer than contact_m;
    # a touching point must recede at least separate_ratio x the motion (else the object slides along it
    # and drags it); more than max_object_points such points make a path blocked
    contact_m: float = 0.005
    separate_ratio: float = 0.3
    max_object_points: int = 2
    sample_m: float = 0.004  # the object's sweep is sampled this often along the path
    # the paths tried after the straight lift: a slide of each of slide_m along n_directions horizontal
    # directions (the one away from the touching points first), rising slide_rise_m, then straight up
    slide_m: tuple[float, ...] = (0.02, 0.04)
    slide_rise_m: float = 0.012
    n_directions: int = 12
    max_free_paths: int = 3  # a grasp whose hand clears none of the first this many free paths is removed

    def __post_init__(self) -> None:
        for name in ("height_m", "cell_m", "contact_m", "sample_m"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise InputError(f"LiftCheckConfig.{name} must be > 0 metres, got {v!r}")


@dataclass(frozen=True)
class LiftCheck:
    """The lift check of a candidate list: ``kept`` (indices into the input, in order), per input grasp
    its hand hits (along its path), and the obstacle points lying on the object (``object_hits``;
    ``covered`` when at least ``min_object_hits``). The lift's path: ``paths`` the candidate paths
    (grasp-centre offsets from where the fingers closed, (P, 3), the check's frame; ``paths[0]`` straight
    up), ``object_contacts`` per path the neighbour points the held object touches without leaving them,
    ``path_index`` per input grasp the path it lifts along (the first whose object and hand clear the
    neighbours), ``blocked`` when no path takes the object clear of the neighbours."""

    kept: tuple[int, ...]
    hand_hits: tuple[int, ...]
    object_hits: int
    covered: bool
    all_hit: bool = False  # every grasp's hand would hit: none removed
    paths: tuple[np.ndarray, ...] = ()
    object_contacts: tuple[int, ...] = ()
    path_index: tuple[int, ...] = ()
    blocked: bool = False

    def path_of(self, i: int) -> np.ndarray | None:
        """The lift path of input grasp ``i`` ((P, 3) offsets); None when it lifts straight up (the first
        path: the robot's own vertical lift) or without paths."""
        if not self.paths or not self.path_index or self.path_index[i] == 0:
            return None
        return self.paths[self.path_index[i]]

    def to_dict(self) -> dict:
        used = sorted({int(k) for k in self.path_index})
        return {"kept": len(self.kept), "of": len(self.hand_hits), "rejected": len(self.hand_hits) - len(self.kept),
                "object_hits": self.object_hits, "covered": self.covered, "all_hit": self.all_hit,
                "object_contacts": list(self.object_contacts), "paths_used": used, "blocked": self.blocked}


def candidate_paths(up: np.ndarray, height_m: float, config: LiftCheckConfig = LiftCheckConfig(),
                    away: np.ndarray | None = None) -> list[np.ndarray]:
    """The lift paths tried, in order: straight up ``height_m`` along the unit ``up``; then for each of
    ``config.slide_m`` (shortest first) and ``config.n_directions`` horizontal directions (ordered by
    their angle from ``away``, the direction away from the touching neighbours) a slide rising
    ``slide_rise_m``, then straight up to ``height_m``. Each path: (P, 3) offsets, the first 0."""
    u = np.asarray(up, float)
    u = u / np.linalg.norm(u)
    a, b = plane_basis(u)
    out = [np.stack([np.zeros(3), height_m * u])]
    n = int(config.n_directions)
    if n <= 0 or not config.slide_m:
        return out
    ang0 = 0.0
    if away is not None and np.linalg.norm(away) > 1e-9:
        ang0 = float(np.arctan2(np.dot(away, b), np.dot(away, a)))
    steps = sorted(range(n), key=lambda k: (min(k, n - k), k))  # 0, 1, n-1, 2, n-2, ...: nearest to ``away`` first
    rise = min(config.slide_rise_m, height_m)
    for slide in sorted(config.slide_m):
        for k in steps:
            ang = ang0 + 2.0 * np.pi * k / n
            d = np.cos(ang) * a + np.sin(ang) * b
            out.append(np.stack([np.zeros(3), slide * d + rise * u, slide * d + height_m * u]))
    return out


def _samples(path: np.ndarray, step_m: float) -> np.ndarray:
    """Points along the polyline ``path`` at most ``step_m`` apart (its vertices included)."""
    out = [path[:1]]
    for p0, p1 in zip(path[:-1], path[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(p1 - p0) / step_m)))
        out.append(p0 + (p1 - p0) * (np.arange(1, n + 1) / n)[:, None])
    return np.vstack(out)


def _near_object(object_points: np.ndarray, obstacles: np.ndarray, reach_m: float,
                 path: np.ndarray | None = None) -> np.ndarray:
    """The obstacles within ``reach_m`` of the object's bounding box (swept along ``path``)."""
    lo, hi = object_points.min(axis=0) - reach_m, object_points.max(axis=0) + reach_m
    if path is not None:
        lo, hi = lo + np.minimum(path.min(axis=0), 0.0), hi + np.maximum(path.max(axis=0), 0.0)
    return obstacles[np.all((obstacles >= lo) & (obstacles <= hi), axis=1)]


def object_path_contacts(object_points: np.ndarray, obstacles: np.ndarray, path_m: np.ndarray, up: np.ndarray,
                         config: LiftCheckConfig = LiftCheckConfig()) -> int:
    """How many ``obstacles`` the held object (``object_points`` translated along ``path_m``) touches
    without leaving them: at some sample of the path the point is within ``contact_m`` of the object and
    did not recede by ``separate_ratio`` x the step since the last sample (a new contact, or the object
    sliding along a touching neighbour -- what drags or tips it). Sampled every ``sample_m``; the samples
    stop once the object's lowest point is above every nearby obstacle."""
    from scipy.spatial import cKDTree

    P = check_points(object_points, "object_points")
    path = np.asarray(path_m, float).reshape(-1, 3)
    if len(P) == 0 or len(path) < 2:
        return 0
    u = np.asarray(up, float)
    u = u / np.linalg.norm(u)
    Q = _near_object(P, check_points(obstacles, "obstacles"), config.contact_m + 2.0 * config.sample_m, path)
    if len(Q) == 0:
        return 0
    top = float(np.max(Q @ u)) + config.contact_m  # above this the object meets nothing
    floor = float(np.min(P @ u))
    tree = cKDTree(P)
    bound = config.contact_m + 2.0 * config.sample_m
    S = _samples(path, config.sample_m)
    d_prev = tree.query(Q - S[0], distance_upper_bound=bound)[0]
    bad = np.zeros(len(Q), bool)
    for o_prev, o in zip(S[:-1], S[1:]):
        if floor + float(o_prev @ u) > top:
            break
        d = tree.query(Q - o, distance_upper_bound=bound)[0]
        step = float(np.linalg.norm(o - o_prev))
        close = d < config.contact_m
        with np.errstate(invalid="ignore"):  # inf - inf: far at both samples (not close either)
            receding = np.isfinite(d_prev) & (d - d_prev >= config.separate_ratio * step)
        bad |= close & ~receding
        d_prev = d
    return int(bad.sum())


def away_direction(object_points: np.ndarray, obstacles: np.ndarray, up: np.ndarray,
                   contact_m: float = 0.005) -> np.ndarray | None:
    """The horizontal (normal to ``up``) unit direction from the obstacle points touching the object
    (within ``contact_m``) toward the object's points nearest them, summed; None when none touches."""
    from scipy.spatial import cKDTree

    P = check_points(object_points, "object_points")
    Q = _near_object(P, check_points(obstacles, "obstacles"), contact_m)
    if len(P) == 0 or len(Q) == 0:
        return None
    d, idx = cKDTree(P).query(Q, distance_upper_bound=contact_m)
    ok = np.isfinite(d)
    if not ok.any():
        return None
    u = np.asarray(up, float)
    u = u / np.linalg.norm(u)
    v = (P[idx[ok]] - Q[ok]).sum(axis=0)
    v -= (v @ u) * u
    n = float(np.linalg.norm(v))
    return None if n < 1e-9 else v / n


def hand_lift_hits(grasp2frame: np.ndarray, widths: np.ndarray, obstacles: np.ndarray, up: np.ndarray,
                   height_m: float, margin_m: float = 0.003, hand: PandaHand = PANDA) -> np.ndarray:
    """(M,) number of ``obstacles`` (K, 3) the closed hand of each grasp (``grasp2frame`` (M, 4, 4),
    ``widths`` (M,)) passes through while it rises ``height_m`` along the unit ``up`` (same frame)."""
    u = np.asarray(up, float)
    u = u / np.linalg.norm(u)
    return hand_path_hits(grasp2frame, widths, obstacles, np.stack([np.zeros(3), float(height_m) * u]), margin_m, hand)


#: grasp x obstacle pairs handled at once by :func:`hand_path_hits` (memory: ~100 bytes a pair)
_PAIR_CHUNK = 400_000


def hand_path_hits(grasp2frame: np.ndarray, widths: np.ndarray, obstacles: np.ndarray, path_m: np.ndarray,
                   margin_m: float = 0.003, hand: PandaHand = PANDA) -> np.ndarray:
    """(M,) number of ``obstacles`` (K, 3) the closed hand of each grasp (``grasp2frame`` (M, 4, 4),
    ``widths`` (M,)) passes through while it translates along the polyline ``path_m`` (P, 3): the
    offsets of the grasp centre from where it closed, ``path_m[0]`` = 0, same frame. Exact per straight
    segment (the slab method on the segment a point traces in the moving gripper frame); vectorised over
    grasps x points x segments, in chunks."""
    T = np.asarray(grasp2frame, float).reshape(-1, 4, 4)
    W = np.asarray(widths, float).reshape(-1)
    Q = check_points(obstacles, "obstacles")
    path = np.asarray(path_m, float).reshape(-1, 3)
    hit = np.zeros((len(T), len(Q)), bool)
    if len(Q) == 0 or len(T) == 0 or len(path) < 2:
        return hit.sum(axis=1)
    boxes = np.array([[np.r_[lo - margin_m, hi + margin_m] for lo, hi in hand.hand_boxes(w)] for w in W])  # (M, B, 6)
    reach = hand.palm_half_y + abs(hand.palm_z_lo) + margin_m
    R, c = T[:, :3, :3], T[:, :3, 3]
    step = max(1, _PAIR_CHUNK // max(1, len(Q)))
    for o0, o1 in zip(path[:-1], path[1:]):
        seg = o1 - o0
        length = float(np.linalg.norm(seg))
        if length < 1e-12:
            continue
        d = seg / length
        for m0 in range(0, len(T), step):
            ms = slice(m0, m0 + step)
            rel = Q[None, :, :] - (c[ms] + o0)[:, None, :]  # (m, K, 3)
            s = np.clip(rel @ d, 0.0, length)
            off = rel - s[..., None] * d
            mi, ki = np.nonzero(np.einsum("mki,mki->mk", off, off) <= reach**2)  # within reach of the segment
            if not len(mi):
                continue
            L = np.einsum("ni,nij->nj", rel[mi, ki], R[m0 + mi])  # gripper-frame coordinates at t = 0
            ul = np.einsum("i,nij->nj", d, R[m0 + mi])  # the motion's direction in each gripper frame
            inside = np.zeros(len(mi), bool)
            for b in range(boxes.shape[1]):
                box = boxes[m0 + mi, b]
                inside |= _segment_meets_box(L, ul, length, box[:, :3], box[:, 3:])
            hit[m0 + mi[inside], ki[inside]] = True
    return hit.sum(axis=1)


def _segment_meets_box(L: np.ndarray, u: np.ndarray, length: float, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Which points ``L - t u`` (t in [0, length]; per row ``u`` (N, 3) or one (3,)) enter the boxes
    [lo, hi] ((N, 3) or (3,)): the slab method."""
    L = np.asarray(L, float)
    u = np.broadcast_to(np.asarray(u, float), L.shape)
    lo, hi = np.broadcast_to(lo, L.shape), np.broadcast_to(hi, L.shape)
    t0 = np.zeros(len(L))
    t1 = np.full(len(L), float(length))
    with np.errstate(divide="ignore", invalid="ignore"):
        for i in range(3):
            flat = np.abs(u[:, i]) < 1e-12
            a = (L[:, i] - hi[:, i]) / np.where(flat, 1.0, u[:, i])
            b = (L[:, i] - lo[:, i]) / np.where(flat, 1.0, u[:, i])
            inside = (L[:, i] >= lo[:, i]) & (L[:, i] <= hi[:, i])
            t0 = np.where(flat, t0, np.maximum(t0, np.minimum(a, b)))
            t1 = np.where(flat, np.where(inside, t1, -1.0), np.minimum(t1, np.maximum(a, b)))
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
               hand_obstacles: np.ndarray | None = None, contacts_cache: dict[int, int] | None = None) -> LiftCheck:
    """The lift check of ``grasps`` (one frame with ``object_points``, ``obstacles`` and the
    :class:`~llm_handover.core.types.TablePlane` ``table``, whose normal is up) and each one's lift path.
    ``hand_obstacles``: the points the hand and the held object are swept against instead of
    ``obstacles`` (the neighbours with their unseen volume, grasping.clutter); the cover test always uses
    ``obstacles``.

    The paths (:func:`candidate_paths`) are tried in order: those along which the held object touches at
    most ``max_object_points`` neighbour points without leaving them (:func:`object_path_contacts`; the
    same for every grasp -- the object moves with the hand) are *free*. When the straight lift is free it
    is every grasp's lift; else each grasp takes the first free slide its closed hand also clears
    (:func:`hand_path_hits`). Grasps without one are removed. When none
    is left, every grasp is kept, fewest hand hits first (``all_hit``). When no path frees the object
    (``blocked``: touching neighbours on several sides), every grasp lifts straight up -- a slide would
    push the object into one of them. At most
    ``max_free_paths`` free paths are tried. ``contacts_cache``: path index -> object contacts of earlier
    calls with the same object and obstacles (filled in; the object's sweep does not depend on the grasps)."""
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
    P = check_points(object_points, "object_points")
    paths = candidate_paths(up, config.height_m, config, away_direction(P, H, up, config.contact_m))
    poses = np.stack([np.asarray(g.pose, float) for g in grasps])
    widths = np.array([g.width for g in grasps])
    index = np.full(len(grasps), -1)
    hits = np.zeros(len(grasps), np.int64)
    contacts: list[int] = []
    free: list[int] = []
    cache = {} if contacts_cache is None else contacts_cache
    for k, path in enumerate(paths):  # in order, until every grasp has a path its object and hand clear
        if k not in cache:
            cache[k] = object_path_contacts(P, H, path, up, config)
        contacts.append(cache[k])
        if contacts[-1] > config.max_object_points:
            continue
        free.append(k)
        todo = np.flatnonzero(index < 0)
        h = hand_path_hits(poses[todo], widths[todo], H, path, config.margin_m, hand)
        ok = h <= config.max_points
        index[todo[ok]] = k
        hits[todo] = np.where(ok | (k == free[0]), h, hits[todo])
        if k == 0 or np.all(index >= 0) or len(free) >= config.max_free_paths:
            break  # a straight lift the object clears is the lift (a hand it does not clear: another grasp)
    paths = paths[:len(contacts)]
    kept = tuple(int(i) for i in np.flatnonzero(index >= 0))
    blocked, all_hit = not free, not kept
    # a grasp none of whose paths clears lifts along the first free path -- or, when no path frees the
    # object (touching neighbours on several sides), straight up: a slide would push into a neighbour
    best = free[0] if free else 0
    if not free:
        hits = hand_path_hits(poses, widths, H, paths[0], config.margin_m, hand)
    index[index < 0] = best
    if all_hit:  # nothing clears: keep every grasp, fewest hits first
        kept = tuple(int(i) for i in np.argsort(hits, kind="stable"))
    n_obj = object_lift_hits(P, Q, up, config)
    return LiftCheck(kept, tuple(int(h) for h in hits), n_obj, n_obj >= config.min_object_hits, all_hit,
                     tuple(paths), tuple(int(c) for c in contacts), tuple(int(i) for i in index), blocked)


__all__ = ["LiftCheck", "LiftCheckConfig", "away_direction", "candidate_paths", "check_lift", "hand_lift_hits",
           "hand_path_hits", "object_lift_hits", "object_path_contacts"]
