"""Slide a grasp within its contact patch so the hand keeps clear of a part the person will hold.

A grasp generator places the pads where the contacts are best; a handover also needs the fingers away
from the human's part. Many grasps near a part boundary can move without losing their contacts: along
the pad width (x) the pads may hang over the end of a short part (holding a toothbrush head by its
tip), and back along the approach (-z) the pads take less of the object's depth. :func:`slide_clear`
searches those shifts on a grid and returns the grasp whose hand (pads, finger roots, palm: the box
model of :mod:`.gripper`) is farthest from the avoided points, up to a target clearance, then the one
with the most contact points, then the smallest shift. A shift is valid with at least
``min_contacts`` object points at each pad, a contact patch of ``min_overlap_m`` along x and
``min_depth_m`` along z, the jaw opening within the Panda's, no object or scene point inside the hand
swept along the approach at the pre-grasp opening, and the hand above the table.

This is geometry only (no physics): a shifted grasp holds a smaller patch, which the simulation or a
real gripper may still lose; its score is scaled by the share of the original contact points it keeps.
Callers decide the target (the success rule's 2 cm plus their uncertainty).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from llm_handover.core.geometry import box_distance, voxel_mean
from llm_handover.core.types import Grasp, TablePlane
from llm_handover.grasping.gripper import PANDA, PandaHand, to_grasp_frame


@dataclass(frozen=True)
class RefineConfig:
    """Search grid and validity limits of :func:`slide_clear` (metres)."""

    target_clear_m: float = 0.025
    max_shift_x_m: float = 0.024  # along the pad width (the pads may overhang a part's end)
    max_retreat_m: float = 0.008  # back along the approach (shallower)
    max_advance_m: float = 0.004  # forward along the approach (deeper)
    step_m: float = 0.002
    voxel_m: float = 0.0025  # object and avoided points are voxel-averaged first
    min_contacts: int = 3  # object points in the pads' footprint on each side
    min_overlap_m: float = 0.004  # contact patch extent along x
    min_depth_m: float = 0.004  # contact patch extent along z (the pads take at least this much depth)
    contact_band_m: float = 0.003  # points this close to the outermost ones are contacts
    width_margin_m: float = 0.004  # the contact width must stay <= max_width - margin
    pregrasp_margin_m: float = 0.01  # jaw clearance on each side while approaching
    approach_distance_m: float = 0.10
    collision_margin_m: float = 0.001
    table_clearance_m: float = 0.003


@dataclass(frozen=True)
class Refinement:
    """The result of :func:`slide_clear`: the (possibly unchanged) grasp and what changed."""

    grasp: Grasp
    clearance_before_m: float
    clearance_m: float
    shift_m: tuple[float, float]  # (along x, along z) in the original gripper frame
    n_contacts: int

    @property
    def moved(self) -> bool:
        return bool(self.shift_m[0] or self.shift_m[1])


def hand_clearance_local(points_grasp: np.ndarray, width: float, hand: PandaHand = PANDA) -> np.ndarray:
    """Per point (..., 3 in the gripper frame): distance to the hand (pads, finger roots, palm) with the
    jaws at ``width``; 0 for points inside."""
    boxes = hand.hand_boxes(width)
    return np.min(np.stack([box_distance(points_grasp, lo, hi) for lo, hi in boxes]), axis=0)


def _hand_boxes_many(widths: np.ndarray, hand: PandaHand) -> tuple[np.ndarray, np.ndarray]:
    """(V, 5, 3) lower and upper corners of :meth:`PandaHand.hand_boxes` for each jaw opening."""
    h = 0.5 * np.asarray(widths, float).reshape(-1)  # the arithmetic of PandaHand.hand_boxes, for all at once
    V = len(h)
    lo, hi = np.empty((V, 5, 3)), np.empty((V, 5, 3))
    for b, s in ((0, -1.0), (2, 1.0)):  # pad then finger root of each finger, as finger_boxes orders them
        pa, pb = s * h, s * (h + hand.pad_thickness)
        lo[:, b] = np.column_stack([np.full(V, -hand.pad_half_x), np.minimum(pa, pb), np.full(V, -hand.pad_half_z)])
        hi[:, b] = np.column_stack([np.full(V, hand.pad_half_x), np.maximum(pa, pb), np.full(V, hand.pad_half_z)])
        ra, rb = s * (h + hand.finger_y_lo), s * (h + hand.finger_y_hi)
        lo[:, b + 1] = np.column_stack([np.full(V, -hand.finger_half_x), np.minimum(ra, rb), np.full(V, hand.finger_z_lo)])
        hi[:, b + 1] = np.column_stack([np.full(V, hand.finger_half_x), np.maximum(ra, rb), np.full(V, -hand.pad_half_z)])
    palm_lo, palm_hi = hand.palm_box()
    lo[:, 4], hi[:, 4] = palm_lo, palm_hi
    return lo, hi


def _clearance_many(points_grasp: np.ndarray, shifts: np.ndarray, widths: np.ndarray, hand: PandaHand,
                    chunk: int = 24) -> np.ndarray:
    """(V,) smallest distance of the points (N, 3; gripper frame) to the hand translated by each shift
    (V, 3) with the jaws at each width (V,)."""
    lo, hi = _hand_boxes_many(widths, hand)
    out = np.full(len(shifts), np.inf)
    if not len(points_grasp):
        return out
    # boxes moved by the shifts instead of the points moved (the same distances), in float32
    lo = (lo + shifts[:, None, :]).astype(np.float32)
    hi = (hi + shifts[:, None, :]).astype(np.float32)
    q = np.asarray(points_grasp, np.float32).T.copy()  # (3, N): one contiguous row per axis
    for s in range(0, len(shifts), chunk):
        # per axis on (c, 5, N) arrays: the squared distance summed x, y, z in that order, as before
        # with one (c, 5, N, 3) array and einsum (the same float32 values), at half the time
        d2 = None
        for k in range(3):
            dk = np.maximum(np.maximum(lo[s:s + chunk, :, k, None] - q[k], 0.0), q[k] - hi[s:s + chunk, :, k, None])
            d2 = dk * dk if d2 is None else d2 + dk * dk
        out[s:s + chunk] = np.sqrt(d2.min(axis=(1, 2)))
    return out


def hand_clearance(grasp2frame: np.ndarray, width: float, points_frame: np.ndarray,
                   hand: PandaHand = PANDA) -> float:
    """Smallest distance (m) of ``points_frame`` from the hand at ``grasp2frame`` with the jaws at
    ``width`` (inf for no points)."""
    P = np.asarray(points_frame, float).reshape(-1, 3)
    if not len(P):
        return float("inf")
    return float(hand_clearance_local(to_grasp_frame(np.asarray(grasp2frame, float), P), width, hand).min())


def _swept_hits(local: np.ndarray, half_open: np.ndarray, cfg: RefineConfig, hand: PandaHand,
                contact_half: np.ndarray) -> np.ndarray:
    """(V,) number of points (V, N, 3; variant-local) inside the fingers at the pre-grasp opening swept
    back along the approach, the fingers' closing sweep in to the contacts, or the palm."""
    x, y, z = local[..., 0], local[..., 1], local[..., 2]
    ax, ay = np.abs(x), np.abs(y)
    m, ad = cfg.collision_margin_m, cfg.approach_distance_m
    h = half_open[:, None]
    hc = contact_half[:, None] + cfg.contact_band_m
    pad_x = ax <= hand.pad_half_x + m
    pad = pad_x & (ay >= hc) & (ay <= h + hand.pad_thickness + m) & (z <= hand.pad_half_z + m) & (
        z >= -hand.pad_half_z - ad)
    root = (ax <= hand.finger_half_x + m) & (ay >= hc + hand.finger_y_lo) & (ay <= h + hand.finger_y_hi + m) & (
        z <= -hand.pad_half_z) & (z >= hand.finger_z_lo - ad)
    palm = (ax <= hand.palm_half_x + m) & (ay <= hand.palm_half_y + m) & (z <= hand.palm_z_hi + m) & (
        z >= hand.palm_z_lo - ad)
    return (pad | root | palm).sum(-1)


def _above_table(T: np.ndarray, shifts: np.ndarray, half_open: np.ndarray, table: TablePlane, cfg: RefineConfig,
                 hand: PandaHand) -> np.ndarray:
    """(V,) whether every hand corner (jaws at the pre-grasp opening) of each shifted grasp and its
    pre-grasp stays ``table_clearance_m`` above the table."""
    from llm_handover.grasping.antipodal import hand_corners

    R = T[:3, :3]
    corners = (hand_corners(hand, 2 * half_open) + shifts[:, None, :]) @ R.T + T[:3, 3]
    n_t = np.asarray(table.normal, float)
    h = corners @ n_t + table.offset
    low = np.minimum(h.min(1), h.min(1) - cfg.approach_distance_m * float(R[:, 2] @ n_t))
    return low >= cfg.table_clearance_m


def _voxelise(object_points: np.ndarray, avoid_points: np.ndarray, voxel_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The object's and the avoided points as :func:`slide_clear` searches them: voxel means at ``voxel_m``
    (the avoided ones only with the object's, and each only when it has more than one point)."""
    Pin = np.asarray(object_points, float).reshape(-1, 3)
    A = np.asarray(avoid_points, float).reshape(-1, 3)
    if voxel_m > 0 and len(Pin) > 1:
        Pin, _ = voxel_mean(Pin, voxel_m)
        if len(A) > 1:
            A, _ = voxel_mean(A, voxel_m)
    return Pin, A


def slide_clear(
    grasp: Grasp,
    object_points: np.ndarray,
    avoid_points: np.ndarray,
    config: RefineConfig | None = None,
    table: TablePlane | None = None,
    scene_points: np.ndarray | None = None,
    hand: PandaHand = PANDA,
    voxelised: tuple[np.ndarray, np.ndarray] | None = None,
) -> Refinement:
    """Shift ``grasp`` along its x (pad width) and z (approach) axes so the hand is at least
    ``config.target_clear_m`` from ``avoid_points`` (or as far as the contacts allow), with the smallest
    shift. All points in the grasp's frame. Returns the grasp unchanged when it already keeps the target
    clearance, when no shift improves it, or when ``avoid_points`` is empty. ``voxelised``: what
    :func:`_voxelise` returns for these points, when the caller has it already (one cloud, many grasps)."""
    cfg = config or RefineConfig()
    A = np.asarray(avoid_points, float).reshape(-1, 3)
    T = np.asarray(grasp.pose, float)
    before = hand_clearance(T, grasp.width, A, hand) if len(A) else float("inf")
    same = Refinement(grasp, before, before, (0.0, 0.0), -1)
    if not len(A) or before >= cfg.target_clear_m:
        return same
    Pin, A = voxelised if voxelised is not None else _voxelise(object_points, A, cfg.voxel_m)
    P = to_grasp_frame(T, Pin)
    # only points that can come near the hand matter
    near = (np.abs(P[:, 0]) <= hand.palm_half_x + cfg.max_shift_x_m + 0.01) & (
        np.abs(P[:, 1]) <= hand.palm_half_y + 0.01) & (P[:, 2] <= hand.pad_half_z + cfg.max_advance_m + 0.01)
    P = P[near]
    S = np.zeros((0, 3))
    if scene_points is not None and len(scene_points):
        S = to_grasp_frame(T, np.asarray(scene_points, float).reshape(-1, 3))
        if table is not None:  # the table itself is checked as a plane below
            S = S[table.signed_distance(np.asarray(scene_points, float).reshape(-1, 3)) > 0.008]
    Al = to_grasp_frame(T, A)
    # the clearance is capped at the target: only avoided points within it of the hand at some shift count
    grow = cfg.target_clear_m + 1e-3
    box_lo = np.array([-hand.palm_half_x - cfg.max_shift_x_m, -hand.palm_half_y - 0.5 * hand.max_width,
                       hand.palm_z_lo - cfg.max_retreat_m]) - grow
    box_hi = np.array([hand.palm_half_x + cfg.max_shift_x_m, hand.palm_half_y + 0.5 * hand.max_width,
                       hand.pad_half_z + cfg.max_advance_m]) + grow
    Al = Al[np.all((Al >= box_lo) & (Al <= box_hi), axis=1)]
    st = cfg.step_m
    dxs = np.arange(-cfg.max_shift_x_m, cfg.max_shift_x_m + 1e-9, st)
    dzs = np.arange(-cfg.max_retreat_m, cfg.max_advance_m + 1e-9, st)
    DX, DZ = np.meshgrid(dxs, dzs, indexing="ij")
    shifts = np.column_stack([DX.ravel(), np.zeros(DX.size), DZ.ravel()])  # (V, 3)
    # contacts: only points that can be in some shift's pad footprint
    Pf = P[(np.abs(P[:, 0]) <= hand.pad_half_x + cfg.max_shift_x_m + 1e-6)
           & (P[:, 2] >= -hand.pad_half_z - cfg.max_advance_m - 1e-6)
           & (P[:, 2] <= hand.pad_half_z + cfg.max_retreat_m + 1e-6)
           & (np.abs(P[:, 1]) <= 0.5 * hand.max_width)].astype(np.float32)
    if not len(Pf):  # no point of this cloud can touch the pads at any shift (the grasp was made on another)
        return same
    local = Pf[None, :, :] - shifts[:, None, :].astype(np.float32)  # (V, N, 3)
    x, y, z = local[..., 0], local[..., 1], local[..., 2]
    foot = (np.abs(x) <= hand.pad_half_x) & (np.abs(z) <= hand.pad_half_z) & (np.abs(y) <= 0.5 * hand.max_width)
    big = 1e3
    ymin = np.where(foot, y, big).min(-1)
    ymax = np.where(foot, y, -big).max(-1)
    xmin = np.where(foot, x, big).min(-1)
    xmax = np.where(foot, x, -big).max(-1)
    zmin = np.where(foot, z, big).min(-1)
    zmax = np.where(foot, z, -big).max(-1)
    width = ymax - ymin
    n_left = (foot & (y <= ymin[:, None] + cfg.contact_band_m)).sum(-1)
    n_right = (foot & (y >= ymax[:, None] - cfg.contact_band_m)).sum(-1)
    ok = (n_left >= cfg.min_contacts) & (n_right >= cfg.min_contacts) & (xmax - xmin >= cfg.min_overlap_m)
    ok &= zmax - zmin >= cfg.min_depth_m
    ok &= (width <= hand.max_width - cfg.width_margin_m) & (width >= 0.002)
    if not ok.any():
        return same
    yc = np.where(ok, 0.5 * (ymin + ymax), 0.0)
    shifts[:, 1] = yc  # centre the jaws on the contacts
    half_open = np.minimum(0.5 * width + cfg.pregrasp_margin_m, 0.5 * hand.max_width)
    cand = np.flatnonzero(ok)
    local_c = P[None, :, :].astype(np.float32) - shifts[cand][:, None, :].astype(np.float32)
    hits = _swept_hits(local_c, half_open[cand], cfg, hand, 0.5 * width[cand])
    if len(S):
        Sl = S[None, :, :] - shifts[cand][:, None, :]
        hits = hits + _swept_hits(Sl, half_open[cand], cfg, hand, np.zeros(len(cand)) - 1.0)
    keep = hits == 0
    cand = cand[keep]
    if not len(cand):
        return same
    if table is not None:
        cand = cand[_above_table(T, shifts[cand], half_open[cand], table, cfg, hand)]
        if not len(cand):
            return same
    # clearance of every surviving variant from the avoided points (jaws closed on the contacts); a
    # point farther than target + the largest move (shift and finger travel) from the hand as it is
    # cannot come within the target
    move = np.linalg.norm(shifts[cand], axis=1) + 0.5 * np.abs(width[cand] - grasp.width)
    d0 = hand_clearance_local(Al, grasp.width, hand) if len(Al) else np.zeros(0)
    Al = Al[d0 <= cfg.target_clear_m + float(move.max()) + 1e-6]
    clear = _clearance_many(Al, shifts[cand], width[cand], hand)
    reach = np.minimum(clear, cfg.target_clear_m)
    if np.round(reach, 3).max() <= round(min(before, cfg.target_clear_m), 3):  # no mm gained: stay
        return same
    # the target clearance first (to the mm), then the most contact points (a larger patch holds more
    # torque), then the smallest shift
    mag = np.linalg.norm(shifts[cand][:, [0, 2]], axis=1)
    n_cont = (n_left + n_right)[cand]
    j_best = int(np.lexsort((mag, -n_cont, -np.round(reach, 3)))[0])
    j = int(cand[j_best])
    Tn = T.copy()
    Tn[:3, 3] = T[:3, 3] + T[:3, :3] @ shifts[j]
    # the score scales with the share of the original contact points the moved pads still hold
    j0 = int(np.argmin(np.linalg.norm(shifts[:, [0, 2]], axis=1)))
    n0 = int(n_left[j0] + n_right[j0])
    share = min(1.0, float(n_left[j] + n_right[j]) / n0) if n0 > 0 else 1.0
    g = Grasp(pose=Tn, width=float(width[j]), score=float(grasp.score) * share, frame=grasp.frame)
    return Refinement(g, before, float(clear[j_best]), (float(shifts[j, 0]), float(shifts[j, 2])),
                      int(min(n_left[j], n_right[j])))


__all__ = ["RefineConfig", "Refinement", "clear_side_points", "hand_clearance", "hand_clearance_local", "slide_clear"]


def clear_side_points(other_points: np.ndarray, avoid_points: np.ndarray, min_distance_m: float) -> np.ndarray:
    """The rows of ``other_points`` (the parts the robot may hold) at least ``min_distance_m`` from
    ``avoid_points`` (the person's part, e.g. extruded by its hidden side), or their farthest quarter when
    fewer lie that far (a short part: a toothbrush head): where a re-sampling run seeds
    grasps when none of the candidates keeps the hand clear of the person's part. (0, 3) when none."""
    O = np.asarray(other_points, float).reshape(-1, 3)
    A = np.asarray(avoid_points, float).reshape(-1, 3)
    if not len(O) or not len(A):
        return O[:0] if not len(A) else O
    from scipy.spatial import cKDTree

    d, _ = cKDTree(A).query(O)
    return O[d >= min(min_distance_m, float(np.percentile(d, 75)))]


# ------------------------------------------------------------------------------------------------ per run
@dataclass(frozen=True)
class ClearanceMove:
    """One candidate :func:`refine_for_clearance` moved (``index`` into the candidates), in metres."""

    # the JSON schema of a run forbids other keys here, whichever pydantic writes it (2.14 inherits the
    # parent model's extra="forbid" into stdlib dataclasses, 2.13 does not); a plain dict: no import
    __pydantic_config__ = {"extra": "forbid"}

    index: int
    shift_x_m: float
    shift_z_m: float
    clearance_before_m: float
    clearance_m: float
    contacts: int
    relaxed_overlap_m: float | None = None  # set when only the shorter contact patch kept the person clear

    def to_dict(self) -> dict[str, float | int]:
        out: dict[str, float | int] = {
            "index": self.index, "shift_x_m": self.shift_x_m, "shift_z_m": self.shift_z_m,
            "clearance_before_m": self.clearance_before_m, "clearance_m": self.clearance_m,
            "contacts": self.contacts}
        if self.relaxed_overlap_m is not None:
            out["relaxed_overlap_m"] = self.relaxed_overlap_m
        return out


@dataclass(frozen=True)
class ClearanceRefinement:
    """The candidates after :func:`refine_for_clearance` (same order), the moves, and every candidate's hand
    clearance from the avoided points (None without them)."""

    candidates: tuple[Grasp, ...]
    moves: tuple[ClearanceMove, ...]
    clearances_m: tuple[float, ...] | None


def refine_for_clearance(
    candidates: list[Grasp] | tuple[Grasp, ...],
    object_points: np.ndarray,
    avoid_points: np.ndarray | None,
    config: RefineConfig,
    relaxed_overlap_m: float = 0.0,
    success_clearance_m: float = 0.02,
    table: TablePlane | None = None,
    scene_points: np.ndarray | None = None,
) -> ClearanceRefinement:
    """Slide every candidate whose hand comes within ``config.target_clear_m`` of ``avoid_points`` (the
    perceived human part) along its pad width / approach, keeping its contacts (:func:`slide_clear`; a
    target of 0 keeps every candidate). When no candidate then keeps ``success_clearance_m``, the slide is
    tried again with contact patches down to ``relaxed_overlap_m`` (0: not). ``object_points``: the cloud
    the grasps were made on."""
    cands = tuple(candidates)
    if avoid_points is None or not len(avoid_points):
        return ClearanceRefinement(cands, (), None)
    if config.target_clear_m <= 0:
        return ClearanceRefinement(cands, (), tuple(hand_clearance(g.pose, g.width, avoid_points) for g in cands))

    voxelised: dict[float, tuple[np.ndarray, np.ndarray]] = {}  # one cloud for every candidate

    def slide(g: Grasp, rc: RefineConfig) -> tuple[Refinement, float]:
        if rc.voxel_m not in voxelised:
            voxelised[rc.voxel_m] = _voxelise(object_points, avoid_points, rc.voxel_m)
        r = slide_clear(g, object_points, avoid_points, rc, table=table, scene_points=scene_points,
                        voxelised=voxelised[rc.voxel_m])
        # the refinement measured the unmoved grasp exactly; a moved one is measured again on all points
        return r, (hand_clearance(r.grasp.pose, r.grasp.width, avoid_points) if r.moved else r.clearance_before_m)

    def move(i: int, r: Refinement, clearance_m: float, relaxed: float | None = None) -> ClearanceMove:
        return ClearanceMove(i, round(r.shift_m[0], 4), round(r.shift_m[1], 4), round(r.clearance_before_m, 4),
                             round(clearance_m, 4), r.n_contacts, relaxed)

    out, clear, moved = [], [], {}
    for i, g in enumerate(cands):
        r, c = slide(g, config)
        out.append(r.grasp)
        clear.append(c)
        if r.moved:
            moved[i] = move(i, r, r.clearance_m)
    if relaxed_overlap_m and max(clear) < success_clearance_m:
        # no candidate keeps the person's part clear by the success rule's 2 cm (a toothbrush head barely
        # longer than a pad): a shorter contact patch is a risk to the hold, too little clearance a failed
        # handover
        rr = replace(config, min_overlap_m=relaxed_overlap_m)
        for i, g in enumerate(cands):
            r, c = slide(g, rr)
            if r.moved and c > clear[i] + 1e-4:
                out[i], clear[i] = r.grasp, c
                moved[i] = move(i, r, c, relaxed_overlap_m)
    return ClearanceRefinement(tuple(out), tuple(moved[i] for i in sorted(moved)), tuple(clear))
