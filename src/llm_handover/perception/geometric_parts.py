"""``geometric`` part proposals from the object's own 3D shape and colour (embedded stage-3(a) default).

No learned model and nothing keyed to object classes: parts come from general cues.

1. The object is expressed in the table frame (height ``h`` above the plane, in-plane coordinates
   ``u``, ``v`` along the footprint's principal axes). It is *upright* when its height is at least
   ``upright_ratio`` of its footprint length (bottles, mugs), else *lying* (tools on the table).
2. Lying: a profile along the dominant in-plane axis ``u`` — per slice the width (``v`` spread), the top
   height and the mean colour. Upright: a profile along ``h`` of the radius about a fitted vertical axis,
   after points far outside that radius are split off as *protrusions* (a mug handle, a trigger).
3. The profile is cut into contiguous segments by exact dynamic programming (least squares,
   piecewise-constant); adjacent segments whose features differ by less than ``min_jump`` are merged.
4. An open vessel (points well inside the radius below the top, i.e. a visible cavity) gets a top band.
5. Tentative names from general cues, never from the class: see :func:`name_segments`. ``""`` where no
   cue applies. Part reasoning (stage 3(b)) relabels and repairs these.

Labels are computed on a voxel subsample, copied to every object point, and to the object's depth-less
pixels from the nearest labelled pixel, so the masks tile the object mask.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage

from llm_handover.core.config import check_known_options
from llm_handover.core.geometry import pca, robust_circle
from llm_handover.core.types import Mask, PartMask, RGBDFrame
from llm_handover.perception.cloud import bbox_of, voxel_downsample

SOURCE = "geometric"

GRIP_WORDS = ("handle", "handles", "grip")
MIDDLE_WORDS = ("neck", "shaft", "pivot", "stem")
SMALL_END_WORDS = ("cap", "lid", "tip", "nozzle", "cork")
TOP_BAND_WORDS = ("rim", "lip", "edge")
PROTRUSION_WORDS = ("handle", "trigger", "spout", "nozzle", "ear")
TOP_PROTRUSION_WORDS = ("spout", "nozzle")  # stick out at the top of a container; handles, triggers lower
BOTTOM_WORDS = ("body", "base", "bottom")
TOP_WORDS = ("upper", "top", "lid", "cover")
GRIP_MIN_ELONGATION = 1.5  # a singular grip segment is at least this many times longer than it is wide


@dataclass(frozen=True)
class GeometricConfig:
    voxel_m: float = 0.003
    upright_ratio: float = 0.7  # height / footprint length above which the object counts as upright
    slice_m: float = 0.005  # profile slice thickness
    max_slices: int = 64
    min_jump: float = 0.18  # relative feature change that keeps a cut
    min_segment_share: float = 0.06  # segments shorter than this share of the length merge into a neighbour
    colour_weight: float = 0.25  # a colour edge alone keeps a cut only when strong (labels, decals)
    protrusion_factor: float = 1.1  # protrusion: radial distance > factor * slice radius + margin
    protrusion_margin_m: float = 0.003
    min_protrusion_share: float = 0.03  # of the object's points
    rim_band_share: float = 0.08  # top band height as a share of the object height (open vessels)
    layer_gap_m: float = 0.012  # stacked parts: the two height levels' means differ by at least this
    layer_min_separation: float = 0.85  # share of the height variance the two levels explain
    layer_min_span: float = 0.7  # both levels run along at least this share of the object's length
    layer_min_share: float = 0.15  # each level holds at least this share of the points
    min_inner_wall_share: float = 0.025  # share of the body's points on an inward-facing wall: an open vessel
    max_segments: int = 4
    fork_weight: float = 0.5  # profile feature: the slice crosses two or more separate prongs / a loop
    lying_axial: bool = True  # round objects on their side get the axial analysis too
    # --- robust statistics of the points (percentiles 0-100, quantiles 0-1)
    height_percentile: float = 98.0  # the object's height above the table
    extent_percentiles: tuple[float, float] = (2.0, 98.0)  # a footprint's length; a footprint's box
    length_percentiles: tuple[float, float] = (1.0, 99.0)  # a segment's (a body's) extent along the axis
    cross_percentiles: tuple[float, float] = (5.0, 95.0)  # a lying segment's extent across the axis
    cross_quantiles: tuple[float, float] = (0.05, 0.95)  # a lying object's per-slice width and thickness
    profile_percentiles: tuple[float, float] = (0.5, 99.5)  # the profile's range along its axis
    min_slices: int = 4
    spike_factor: float = 1.5  # a one-slice spike this many times both neighbours is lowered to them
    # --- which analysis: upright, lying round, stacked layers, lying
    squat_height_ratio: float = 1.5  # an upright object lower than this times its length may lie round
    lying_roundness_margin: float = 0.1  # ... when a lying axis is this much rounder than the vertical
    layer_min_points: int = 50
    # --- circle fits across an axis
    circle_inlier_factor: float = 2.5  # inliers: residual <= this times the median residual ...
    circle_inlier_floor_m: float = 0.004  # ... or this
    roundness_band: float = 0.12  # a point lies on the circle within this share of the radius ...
    roundness_band_floor_m: float = 0.003  # ... or this
    round_min_points: int = 20
    round_radius_range_m: tuple[float, float] = (0.01, 0.3)
    lying_round_min_points: int = 50
    lying_round_radius_range_m: tuple[float, float] = (0.015, 0.2)  # a bottle or mug on its side
    lying_round_min_share: float = 0.6  # of the cross-section's points on the circle
    lying_round_height_factor: float = 1.2  # its height (a percentile, next) at least this times the radius
    lying_round_height_percentile: float = 95.0
    # --- the axial analysis (objects round about an axis)
    slice_min_points: int = 5  # a slice's radius needs this many points
    fit_radius_percentile: float = 80.0  # a slice's radius among the circle fit's inliers
    outer_radius_share: float = 0.6  # the profile radius: median of the points beyond this share ...
    outer_radius_percentile: float = 90.0  # ... of this percentile of the slice's radii
    protrusion_angle_scale_m: float = 0.05  # the angle around the axis as a length, to cluster protrusions
    protrusion_cluster_m: float = 0.012  # single-linkage distance between protrusion clusters
    protrusion_cluster_max_points: int = 800  # clustered on at most this many points (the rest: nearest)
    cavity_radius_share: float = 0.6  # points inside this share of the radius are in a cavity ...
    cavity_min_share: float = 0.05  # ... when at least this share of the body's points are
    inner_wall_max_radial: float = -0.5  # an inner wall's normal . radial direction is at most this
    inner_wall_radius_factor: float = 1.05  # ... within this times the fitted radius
    open_end_band_share: float = 0.15  # of the length: the two ends whose depths are compared
    open_end_min_depth_diff_m: float = 0.005  # the nearer end is the open one when they differ by this
    deep_cavity_share: float = 0.2  # cavity points this far (share of the length) from the open end
    rim_radius_share: float = 0.75  # the rim band's points lie beyond this share of the fitted radius
    rim_min_share: float = 0.02  # of the object's points
    body_cross_percentile: float = 90.0  # a body slice's diameter: twice this percentile of its radii
    end_slice_max_ratio: float = 0.35  # a rounded end slice: shorter than this times its diameter
    # --- naming cues
    top_axis_pos: float = 0.75  # a protrusion this high along an upright axis is at the top
    loop_min_holes: float = 0.05  # enclosed share of an end with finger loops
    min_grip_size_m: float = 0.0065  # an end this thick (or wide) is a grip a hand can close on

    @classmethod
    def from_kwargs(cls, **cfg: Any) -> GeometricConfig:
        check_known_options(cls, cfg, "geometric part")
        return cls(**cfg)


@dataclass
class Segment:
    """One proposal: point indices (into the subsample) and its shape descriptors."""

    idx: np.ndarray
    kind: str  # "chain" | "protrusion" | "band"
    order: int = 0  # position along the chain (0 = first end)
    n_chain: int = 1
    length: float = 0.0
    cross: float = 0.0  # max cross-section dimension
    top: float = 0.0  # mean height
    name: str = ""
    fill: float = 1.0  # occupied share of the segment's footprint box (low: prongs, loops, gaps)
    width: float = 0.0  # cross-section extent across the axis, in the table plane (lying) / diameter
    thick: float = 0.0  # cross-section extent along the table normal (lying) / diameter
    holes: float = 0.0  # enclosed empty share of the footprint (finger loops), open gaps (a V) excluded
    axis_pos: float = 0.5  # protrusions: mean position along the object's axis (0 = bottom / first end, 1 = top)



# ------------------------------------------------------------------------------------------------ profile
def _segment_profile(feat: np.ndarray, weight: np.ndarray, k_max: int, min_jump: float, min_len: int) -> list[int]:
    """Cut a (B, F) profile into <= k_max contiguous pieces (exact DP on weighted SSE); return the cut
    positions (bin indices where a new piece starts) after merging pieces that differ < ``min_jump``."""
    B = len(feat)
    if B < 2 * max(min_len, 1):
        return []
    w = weight[:, None]
    cw = np.concatenate([[0.0], np.cumsum(weight)])
    cs = np.vstack([np.zeros(feat.shape[1]), np.cumsum(feat * w, axis=0)])
    cq = np.vstack([np.zeros(feat.shape[1]), np.cumsum(feat**2 * w, axis=0)])

    # SSE[i, j] of bins i..j-1 for every pair, vectorised
    ww = cw[None, :] - cw[:, None]
    ss = cs[None, :, :] - cs[:, None, :]
    qq = cq[None, :, :] - cq[:, None, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        SSE = (qq - np.where(ww[..., None] > 0, ss * ss / ww[..., None], 0.0)).sum(-1)
    ii, jj = np.meshgrid(np.arange(B + 1), np.arange(B + 1), indexing="ij")
    SSE = np.where(jj - ii >= min_len, SSE, np.inf)
    INF = np.inf
    cost = np.full((k_max + 1, B + 1), INF)
    back = np.zeros((k_max + 1, B + 1), int)
    cost[0, 0] = 0.0
    for k in range(1, k_max + 1):
        tot = cost[k - 1][:, None] + SSE
        back[k] = np.argmin(tot, axis=0)
        cost[k] = tot[back[k], np.arange(B + 1)]
    ks = [k for k in range(1, k_max + 1) if cost[k, B] < INF]

    def backtrack(k: int) -> list[int]:
        cuts, j = [], B
        for kk in range(k, 0, -1):
            i = back[kk, j]
            if i > 0:
                cuts.append(i)
            j = i
        return sorted(cuts)

    def local_jump(c: int, lo: int, hi: int) -> float:
        """Feature change across cut ``c``, between the ``win`` bins on either side (within lo..hi), so a
        gradual taper does not count as a part boundary but a step does."""
        a0, b1 = max(lo, c - win), min(hi, c + win)
        left = (cs[c] - cs[a0]) / max(cw[c] - cw[a0], 1e-12)
        right = (cs[b1] - cs[c]) / max(cw[b1] - cw[c], 1e-12)
        return float(np.abs(left - right).max())

    win = max(2, min_len)

    def prune(cuts: list[int]) -> list[int]:
        while cuts:  # drop the weakest cut while any cut's local jump is below min_jump
            bounds = [0] + cuts + [B]
            jumps = [local_jump(cuts[t], bounds[t], bounds[t + 2]) for t in range(len(cuts))]
            t = int(np.argmin(jumps))
            if jumps[t] >= min_jump:
                break
            cuts.pop(t)
        return cuts

    # the k-piece optimum for the largest k can spend all its cuts on weak edges (a label's colour bands)
    # that the local-step test then drops, while a smaller k places a cut on the real step (a cap's
    # shoulder): when every cut of the largest k is dropped, the next smaller k is tried
    for k in sorted(ks, reverse=True):
        cuts = prune(backtrack(k))
        if cuts:
            return cuts
    return []


def _robust_extent(x: np.ndarray, lo: float = 3, hi: float = 97) -> float:
    if len(x) < 2:
        return 0.0
    a, b = np.percentile(x, [lo, hi])
    return float(b - a)


def _bin_profile(s: np.ndarray, cfg: GeometricConfig):
    lo, hi = np.percentile(s, list(cfg.profile_percentiles))
    nb = int(np.clip(np.ceil((hi - lo) / cfg.slice_m), cfg.min_slices, cfg.max_slices))
    edges = np.linspace(lo, hi, nb + 1)
    b = np.clip(np.searchsorted(edges, s, side="right") - 1, 0, nb - 1)
    return b, nb, edges


def _fill_empty(feat: np.ndarray, counts: np.ndarray) -> np.ndarray:
    ok = counts > 0
    if ok.all() or not ok.any():
        return feat
    x = np.arange(len(feat))
    return np.column_stack([np.interp(x, x[ok], feat[ok, j]) for j in range(feat.shape[1])])


# ------------------------------------------------------------------------------------------------ main
def propose_parts(
    points_cam: np.ndarray,
    colors: np.ndarray,
    table_normal: np.ndarray,
    table_offset: float,
    cfg: GeometricConfig,
    normals_cam: np.ndarray | None = None,
) -> tuple[np.ndarray, list[Segment], dict[str, Any]]:
    """Per-point segment labels (-1 = none) on ``points_cam`` and the segments' descriptors.
    ``normals_cam`` (optional, unit): surface normals, used to see a vessel's inner wall (normals pointing
    toward its axis) when deciding whether it has an open cavity."""
    rep, inverse = voxel_downsample(points_cam, cfg.voxel_m)
    P = points_cam[rep]
    C = colors[rep]
    n = np.asarray(table_normal, float)
    N = None if normals_cam is None or len(normals_cam) != len(points_cam) else np.asarray(normals_cam, float)[rep]
    h = P @ n + table_offset
    flat = P - np.outer(h, n)
    c0, evals, evecs = pca(flat)
    q = flat - c0
    e1 = evecs[:, np.argmax(evals)]
    e1 = e1 - n * (e1 @ n)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    u, v = q @ e1, q @ e2
    nh, nu, nv = (N @ n, N @ e1, N @ e2) if N is not None else (None, None, None)
    H = float(np.percentile(h, cfg.height_percentile))
    Lu = _robust_extent(u, *cfg.extent_percentiles)
    upright = H >= cfg.upright_ratio * max(Lu, 1e-6)
    info: dict[str, Any] = {"upright": bool(upright), "height": H, "length": Lu}
    labels = -np.ones(len(P), int)
    segs: list[Segment] = []
    # squat and round about a lying axis, not the vertical: a mug on its side. When the mug is about as
    # long as it is wide its footprint is nearly square, so its axis may be either in-plane axis
    squat = upright and cfg.lying_axial and H < cfg.squat_height_ratio * Lu
    round_u = _roundness(v, h, cfg) if squat else 0.0  # axis along u
    round_v = _roundness(u, h, cfg) if squat else 0.0  # axis along v
    if max(round_u, round_v) > 0.0 and max(round_u, round_v) > _roundness(u, v, cfg) + cfg.lying_roundness_margin:
        upright = False
        info["upright"] = False
        if round_v > round_u:
            info["lying_axis"] = "minor"
            segs = _axial(C, v, u, h, cfg, info, upright=False, nrm=(nu, nh), depth=P[:, 2])
        else:
            segs = _axial(C, u, v, h, cfg, info, upright=False, nrm=(nv, nh), depth=P[:, 2])
    elif upright:
        segs = _axial(C, h, u, v, cfg, info, upright=True, nrm=(nu, nv))
    elif (layers := _layers(h, u, cfg)) is not None:
        segs = layers
        info["profile_axis"] = "height layers (stacked parts)"
    elif cfg.lying_axial and _is_round_about(v, h, cfg):
        segs = _axial(C, u, v, h, cfg, info, upright=False, nrm=(nv, nh), depth=P[:, 2])
    else:
        segs = _lying(C, h, u, v, cfg, info)
    for i, sg in enumerate(segs):
        labels[sg.idx] = i
    return labels[inverse], segs, info


def _layers(h: np.ndarray, u: np.ndarray, cfg: GeometricConfig) -> list[Segment] | None:
    """Stacked parts (a stapler's arm over its base): the heights fall into two levels at least
    ``layer_gap_m`` apart (Otsu split explaining ``layer_min_separation`` of the variance), and both levels
    run along most of the object (``layer_min_span`` of its length), so neither is an end piece."""
    if len(h) < cfg.layer_min_points:
        return None
    hs = np.sort(h)
    n = len(hs)
    c = np.cumsum(hs)
    k = np.arange(1, n)
    m0, m1 = c[:-1] / k, (c[-1] - c[:-1]) / (n - k)
    between = k * (n - k) * (m1 - m0) ** 2 / n**2
    lo = max(1, int(cfg.layer_min_share * n))
    if n - 2 * lo < 2:
        return None
    j = lo + int(np.argmax(between[lo - 1 : n - lo - 1]))
    thr = hs[j - 1]
    var = float(hs.var())
    if var <= 0 or between[j - 1] / var < cfg.layer_min_separation or m1[j - 1] - m0[j - 1] < cfg.layer_gap_m:
        return None
    low = h <= thr
    ext = cfg.extent_percentiles
    L = max(_robust_extent(u, *ext), 1e-6)
    if min(_robust_extent(u[low], *ext), _robust_extent(u[~low], *ext)) < cfg.layer_min_span * L:
        return None
    segs = []
    for order, sel in enumerate((low, ~low)):
        idx = np.flatnonzero(sel)
        segs.append(Segment(idx=idx, kind="layer", order=order, n_chain=2, length=_robust_extent(u[sel], *cfg.length_percentiles),
                            cross=_robust_extent(h[sel]), top=float(h[sel].mean())))
    return segs


def _chain_segments(
    s, bins, nb, feat, counts, cfg, idx_all, extent_fn, hmean, wt_fn=None, forked: np.ndarray | None = None
) -> list[Segment]:
    min_len = max(1, round(cfg.min_segment_share * nb))
    cuts = _segment_profile(feat, np.sqrt(counts.astype(float) + 1.0), cfg.max_segments, cfg.min_jump, min_len)
    if forked is not None and cuts:  # a forked stretch (two prongs, loops) stays one piece
        bounds = [0] + cuts + [nb]
        fk = [forked[bounds[t] : bounds[t + 1]].mean() >= 0.5 for t in range(len(bounds) - 1)]
        cuts = [c for t, c in enumerate(cuts) if not (fk[t] and fk[t + 1])]
    bounds = [0] + cuts + [nb]
    segs = []
    for t in range(len(bounds) - 1):
        sel = (bins >= bounds[t]) & (bins < bounds[t + 1])
        idx = idx_all[sel]
        if len(idx) == 0:
            continue
        segs.append(
            Segment(
                idx=idx,
                kind="chain",
                order=len(segs),
                length=_robust_extent(s[sel], *cfg.length_percentiles),
                cross=extent_fn(sel),
                top=float(hmean[sel].mean()),
            )
        )
        if wt_fn is not None:
            segs[-1].width, segs[-1].thick = wt_fn(sel)
        else:
            segs[-1].width = segs[-1].thick = segs[-1].cross
    for sg in segs:
        sg.n_chain = len(segs)
    return segs


def _lying(C, h, u, v, cfg, info) -> list[Segment]:
    bins, nb, _ = _bin_profile(u, cfg)
    counts = np.bincount(bins, minlength=nb)
    width = np.zeros(nb)
    thick = np.zeros(nb)
    top = np.zeros(nb)
    col = np.zeros((nb, 3))
    forked = np.zeros(nb)
    qv = _binned_quantiles(bins, v, nb, cfg.cross_quantiles)
    qh = _binned_quantiles(bins, h, nb, cfg.cross_quantiles)
    width, thick, top = qv[:, 1] - qv[:, 0], qh[:, 1] - qh[:, 0], qh[:, 1]
    # a few stray silhouette points (mixed depth at the object's edge) widen a single slice: an isolated
    # one-slice spike is not a part (a part spans >= min_segment_share of the length), so it is lowered to
    # its neighbours; steps and tapers stay where they are
    width_p, top_p = (_spike_free(x, counts, cfg.spike_factor) for x in (width, top))
    for j in range(3):
        col[:, j] = np.bincount(bins, C[:, j], minlength=nb) / np.maximum(counts, 1)
    order = np.argsort(bins, kind="stable")
    starts = np.concatenate([[0], np.cumsum(counts)])
    for b in range(nb):
        ii = order[starts[b] : starts[b + 1]]
        if len(ii):
            forked[b] = _runs(v[ii], 2 * cfg.voxel_m) >= 2
    scale = max(width_p.max(), top_p.max(), 1e-6)
    feat = np.column_stack([width_p / scale, top_p / scale, cfg.colour_weight * col, cfg.fork_weight * forked])
    feat = _fill_empty(feat, counts)
    idx_all = np.arange(len(u))

    def cross(sel):
        return max(_robust_extent(v[sel], *cfg.cross_percentiles), float(np.percentile(h[sel], cfg.cross_percentiles[1])))

    def wt(sel):  # cross-section: median per-slice width across the axis and vertical extent (thickness)
        bs = np.unique(bins[sel])
        bs = bs[counts[bs] > 0]
        return float(np.median(width[bs])), float(np.median(thick[bs]))

    segs = _chain_segments(u, bins, nb, feat, counts, cfg, idx_all, cross, h, wt, forked=forked > 0)
    for sg in segs:
        sg.fill = _fill_ratio(u[sg.idx], v[sg.idx], 2 * cfg.voxel_m, cfg.extent_percentiles)
        sg.holes = _enclosed_share(u[sg.idx], v[sg.idx], 2 * cfg.voxel_m)
    info["profile_axis"] = "in-plane major axis"
    return segs


def _spike_free(x: np.ndarray, counts: np.ndarray, factor: float = 1.5) -> np.ndarray:
    """``x`` per slice with empty slices interpolated and isolated one-slice spikes (more than ``factor``
    times both neighbours; at an end, both next slices) lowered to the larger neighbour. A taper or a short
    real feature spans two or more slices and is kept as it is."""
    ok = counts > 0
    if not ok.any() or len(x) < 3:
        return x
    k = np.arange(len(x))
    y = np.interp(k, k[ok], x[ok])
    out = y.copy()
    for i in range(len(y)):
        nb = [y[i - 1], y[i + 1]] if 0 < i < len(y) - 1 else ([y[1], y[2]] if i == 0 else [y[-2], y[-3]])
        if y[i] > factor * max(nb):
            out[i] = max(nb)
    return out


def _binned_quantiles(bins: np.ndarray, x: np.ndarray, nb: int, qs: tuple[float, ...]) -> np.ndarray:
    """(nb, len(qs)) nearest-rank quantiles of ``x`` within each bin (0 for empty bins), by one sort."""
    order = np.lexsort((x, bins))
    xs, bs = x[order], bins[order]
    counts = np.bincount(bs, minlength=nb)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    out = np.zeros((nb, len(qs)))
    ok = counts > 0
    for k, q in enumerate(qs):
        idx = starts[ok] + np.round(q * (counts[ok] - 1)).astype(int)
        out[ok, k] = xs[idx]
    return out


def _runs(x: np.ndarray, cell: float) -> int:
    """Number of separate occupied runs of ``x`` on a ``cell`` grid (2+: prongs or a loop in this slice)."""
    if len(x) < 3:
        return 1
    occ = np.zeros(int((x.max() - x.min()) / cell) + 1, bool)
    occ[((x - x.min()) / cell).astype(int)] = True
    # gaps of at least two empty cells separate runs (one empty cell can be sampling)
    gap = ~occ[:-1] & ~occ[1:]
    starts = occ[2:] & gap[:-1]
    return int(np.count_nonzero(starts) + 1)


def _enclosed_share(a: np.ndarray, b: np.ndarray, cell: float) -> float:
    """Share of the footprint's occupied-plus-enclosed area that is enclosed empty space (holes such as
    finger loops) on a ``cell`` grid; gaps open to the outside (between spread arms) do not count."""
    if len(a) < 10:
        return 0.0
    ia = ((a - a.min()) / cell).astype(int)
    ib = ((b - b.min()) / cell).astype(int)
    occ = np.zeros((ia.max() + 3, ib.max() + 3), bool)
    occ[ia + 1, ib + 1] = True
    occ = ndimage.binary_closing(occ, iterations=1)  # sampling gaps of one cell are not holes
    filled = ndimage.binary_fill_holes(occ)
    return float((filled & ~occ).sum() / max(filled.sum(), 1))


def _fill_ratio(a: np.ndarray, b: np.ndarray, cell: float, percentiles: tuple[float, float] = (2.0, 98.0)) -> float:
    """Occupied share of the footprint's bounding box (between ``percentiles``) on a ``cell`` grid (1 =
    solid, low = prongs/loops)."""
    if len(a) < 4:
        return 1.0
    lo_a, hi_a = np.percentile(a, list(percentiles))
    lo_b, hi_b = np.percentile(b, list(percentiles))
    na, nb_ = max(int((hi_a - lo_a) / cell), 1), max(int((hi_b - lo_b) / cell), 1)
    ia = np.clip(((a - lo_a) / cell).astype(int), 0, na - 1)
    ib = np.clip(((b - lo_b) / cell).astype(int), 0, nb_ - 1)
    return float(len(np.unique(ia * nb_ + ib)) / (na * nb_))


def _robust_circle(a: np.ndarray, b: np.ndarray, cfg: GeometricConfig, iters: int = 3):
    """Circle fit in the (a, b) plane, re-fitted without outliers (farther off than
    ``circle_inlier_factor`` x the kept points' median, at least ``circle_inlier_floor_m``); returns
    centre, radius, inlier mask."""
    c, r, keep = robust_circle(
        np.column_stack([a, b]), iterations=iters, until_settled=False,
        cutoff=lambda median_dev: max(cfg.circle_inlier_factor * median_dev, cfg.circle_inlier_floor_m))
    return float(c[0]), float(c[1]), r, keep


def _on_circle(res: np.ndarray, r: float, cfg: GeometricConfig) -> np.ndarray:
    return res <= max(cfg.roundness_band * r, cfg.roundness_band_floor_m)


def _roundness(a: np.ndarray, b: np.ndarray, cfg: GeometricConfig) -> float:
    """Share of points within ``roundness_band`` of the radius of a robust circle fit in the (a, b) plane."""
    if len(a) < cfg.round_min_points:
        return 0.0
    ca, cb, r, _ = _robust_circle(a, b, cfg)
    if not (cfg.round_radius_range_m[0] <= r <= cfg.round_radius_range_m[1]):
        return 0.0
    return float(np.mean(_on_circle(np.abs(np.hypot(a - ca, b - cb) - r), r, cfg)))


def _is_round_about(a: np.ndarray, b: np.ndarray, cfg: GeometricConfig) -> bool:
    """Whether a lying object's cross-section (a = across, b = height) is mostly a circle of a real
    radius (a bottle or mug on its side) rather than flat or irregular (a knife, pliers, a hammer)."""
    if len(a) < cfg.lying_round_min_points:
        return False
    ca, cb, r, _ = _robust_circle(a, b, cfg)
    if not (cfg.lying_round_radius_range_m[0] <= r <= cfg.lying_round_radius_range_m[1]):
        return False
    res = np.abs(np.hypot(a - ca, b - cb) - r)
    return bool(np.mean(_on_circle(res, r, cfg)) >= cfg.lying_round_min_share
                and np.percentile(b, cfg.lying_round_height_percentile) >= cfg.lying_round_height_factor * r)


def _axial(C, s_ax, a, b, cfg, info, upright: bool, nrm=(None, None), depth=None) -> list[Segment]:
    """Objects round about an axis (``s_ax`` along it, ``a``/``b`` across it): protrusions off the
    fitted radius, an open end's band when a cavity is visible, and the radius profile along the axis.
    ``depth``: the points' distance from the camera (which end of a lying vessel is open)."""
    h, u, v = s_ax, a, b  # names below: h = along the axis, (u, v) = the cross-section plane
    bins, nb, _ = _bin_profile(h, cfg)
    # axis: robust circle fit over all points, re-fitted without outliers (handles, triggers)
    cx, cy, r, keep = _robust_circle(u, v, cfg)
    rad = np.hypot(u - cx, v - cy)

    def smooth(x):
        ok = np.isfinite(x)
        x = np.interp(np.arange(nb), np.flatnonzero(ok), x[ok]) if ok.any() else np.full(nb, r)
        return ndimage.median_filter(x, size=3, mode="nearest")

    # two slice radii: R_fit from the circle fit's inliers (what a protrusion sticks out of), and R from
    # all of the slice's outer points (inner ones, a visible cavity, dropped) for the profile, so a neck or
    # cap that is not coaxial with the body's fit still gets its own radius
    R_fit = np.full(nb, np.nan)
    R = np.full(nb, np.nan)
    for k in range(nb):
        rr = rad[(bins == k) & keep]
        if len(rr) >= cfg.slice_min_points:
            R_fit[k] = np.percentile(rr, cfg.fit_radius_percentile)
        rr = rad[bins == k]
        if len(rr) >= cfg.slice_min_points:
            R[k] = np.median(rr[rr >= cfg.outer_radius_share * np.percentile(rr, cfg.outer_radius_percentile)])
    R_fit, R = smooth(R_fit), smooth(R)
    out = rad > cfg.protrusion_factor * R_fit[bins] + cfg.protrusion_margin_m
    segs: list[Segment] = []
    body = ~out
    if out.sum() >= cfg.min_protrusion_share * len(u):
        # protrusion clusters by angle around the axis and height
        ang = np.arctan2(v - cy, u - cx)
        scale = cfg.protrusion_angle_scale_m
        pts = np.column_stack([np.cos(ang) * scale, np.sin(ang) * scale, h])[out]
        from scipy.cluster.hierarchy import fcluster, linkage

        sub = np.flatnonzero(out)
        if len(sub) > 1:
            most = cfg.protrusion_cluster_max_points
            take = sub if len(sub) <= most else sub[np.linspace(0, len(sub) - 1, most).astype(int)]
            Z = linkage(pts[np.searchsorted(sub, take)], "single")
            lab_t = fcluster(Z, t=cfg.protrusion_cluster_m, criterion="distance")
            from scipy.spatial import cKDTree

            tree = cKDTree(pts[np.searchsorted(sub, take)])
            _, nn = tree.query(pts, k=1)
            lab = lab_t[nn]
        else:
            lab = np.ones(len(sub), int)
        for L in np.unique(lab):
            idx = sub[lab == L]
            if len(idx) >= cfg.min_protrusion_share * len(u):
                span = max(float(h.max() - h.min()), 1e-6)
                segs.append(
                    Segment(idx=idx, kind="protrusion", length=_robust_extent(h[idx]), cross=_robust_extent(rad[idx]),
                            top=float(h[idx].mean()), axis_pos=float((h[idx].mean() - h.min()) / span))
                )
            else:
                body[idx] = True
    # open vessel: a visible cavity (points well inside the radius, away from the open end)
    lo_s, hi_s = (float(np.percentile(h[body], q)) for q in cfg.length_percentiles)
    Ls = max(hi_s - lo_s, 1e-6)
    inner = body & (rad < cfg.cavity_radius_share * np.minimum(R_fit, R)[bins])  # a narrower end (a cap) is not a cavity
    cavity = inner.sum() >= cfg.cavity_min_share * body.sum()
    by_wall = False
    if nrm[0] is not None:
        # an open vessel shows its inner wall: surface whose normal points toward the axis
        radial = (nrm[0] * (u - cx) + nrm[1] * (v - cy)) / np.maximum(rad, 1e-6)
        inward = body & (radial < cfg.inner_wall_max_radial) & (rad < cfg.inner_wall_radius_factor * R_fit[bins])
        if inward.sum() >= cfg.min_inner_wall_share * body.sum():
            inner, cavity, by_wall = inner | inward, True, True
    band = np.zeros(len(u), bool)
    if cavity:
        # the open end: the top when upright, else the axis end farther from the cavity's points (one
        # sees the inside bottom, at the closed end, through the opening)
        s_in = float(np.median(h[inner]))
        top_end = True if upright else (hi_s - s_in) > (s_in - lo_s)
        if not upright and by_wall and depth is not None:
            # an inner wall is seen through the opening, so the open end faces the camera: of the two axis
            # ends, the one whose points are nearer the camera (its inner wall and far bottom are deeper)
            near_hi = float(np.median(depth[body & (h >= hi_s - cfg.open_end_band_share * Ls)]))
            near_lo = float(np.median(depth[body & (h <= lo_s + cfg.open_end_band_share * Ls)]))
            if abs(near_hi - near_lo) > cfg.open_end_min_depth_diff_m:
                top_end = near_hi < near_lo
        d_end = (hi_s - h) if top_end else (h - lo_s)
        deep = inner & (d_end > cfg.deep_cavity_share * Ls)
        cavity = by_wall or (upright and deep.sum() >= cfg.cavity_min_share * body.sum()) or (not upright)
        if cavity:
            band = body & (d_end <= cfg.rim_band_share * Ls) & (rad >= cfg.rim_radius_share * R_fit[bins])
        if band.sum() >= cfg.rim_min_share * len(u):
            segs.append(Segment(idx=np.flatnonzero(band), kind="band", length=cfg.rim_band_share * Ls, cross=2 * float(np.median(R)), top=hi_s))
        else:
            band[:] = False
    info["cavity"] = bool(cavity)
    if cavity:
        info["cavity_seen_by"] = "inner wall normals" if by_wall else "points inside the radius"
    rest = body & ~band
    idx_all = np.flatnonzero(rest)
    if len(idx_all):
        feat_r = R / max(R.max(), 1e-6)
        col = np.zeros((nb, 3))
        cb = np.bincount(bins[rest], minlength=nb)
        for j in range(3):
            col[:, j] = np.bincount(bins[rest], C[rest, j], minlength=nb) / np.maximum(cb, 1)
        feat = _fill_empty(np.column_stack([feat_r, cfg.colour_weight * col]), cb)
        br = bins[rest]

        def cross(sel):
            return 2 * float(np.percentile(rad[rest][sel], cfg.body_cross_percentile))

        chain = _chain_segments(h[rest], br, nb, feat, cb, cfg, idx_all, cross, h[rest])
        if not upright:  # seen side-on, a round body's rounded end shows as a thin slice of smaller radius
            chain = _merge_end_slices(chain, cfg.end_slice_max_ratio)
        segs = chain + segs
    info["profile_axis"] = "table normal" if upright else "lying axis of a round object"
    info["axis_radius"] = float(np.median(R))
    return segs


def _merge_end_slices(chain: list[Segment], max_ratio: float = 0.35) -> list[Segment]:
    """A body of revolution's rounded or chamfered end (a mug's bottom edge) shows as a thin end slice of
    a slightly smaller radius. A part at the end of a round object (a cap, a knob) is a piece at least about
    as long as a third of its diameter; a slice much shorter than that (``max_ratio``) and narrower than its
    neighbour is that neighbour's end, so it joins it."""
    while len(chain) >= 2:
        for end, nbr in ((0, 1), (len(chain) - 1, len(chain) - 2)):
            sg, nx = chain[end], chain[nbr]
            if sg.length < max_ratio * sg.cross and sg.cross < nx.cross:
                nx.idx = np.concatenate([nx.idx, sg.idx])
                nx.length += sg.length
                chain.pop(end)
                break
        else:
            break
    for k, sg in enumerate(chain):
        sg.order, sg.n_chain = k, len(chain)
    return chain


# ------------------------------------------------------------------------------------------------ naming
def _role(name: str) -> str:
    words = name.lower().split()
    last = words[-1] if words else ""
    if any(w in GRIP_WORDS for w in words):
        return "grip"
    if last in MIDDLE_WORDS:
        return "middle"
    if last in SMALL_END_WORDS:
        return "small_end"
    if last in TOP_BAND_WORDS:
        return "band"
    if last in BOTTOM_WORDS:
        return "bottom"
    return "other"


def _section(seg: Segment) -> float:
    """Typical cross-section of a chain segment: its median per-slice width or thickness (lying; robust to
    a bent or slanted segment, whose overall extent across the axis is larger), else its extent."""
    return max(seg.width, seg.thick) if max(seg.width, seg.thick) > 0 else seg.cross


def _score(seg: Segment, name: str, segs: list[Segment], upright: bool, cfg: GeometricConfig) -> float:
    role = _role(name)
    words = name.lower().split()
    last = words[-1] if words else ""
    chain = [s for s in segs if s.kind == "chain"]
    is_end = seg.kind == "chain" and (seg.order == 0 or seg.order == seg.n_chain - 1)
    if seg.kind == "band":
        return 3.0 if role == "band" else -2.0
    if seg.kind == "layer":  # stacked parts: a base / bottom is the lower level, a top / upper part the higher
        upper = any(w in TOP_WORDS for w in words)
        if role == "bottom":
            return 3.0 if seg.order == 0 else -1.0
        if upper:
            return 3.0 if seg.order == 1 else -1.0
        return 1.0 if seg.order == 1 else -0.5
    if seg.kind == "protrusion":
        if role in ("grip",) or last in PROTRUSION_WORDS:
            score = 2.5 + (0.5 if role == "grip" and seg.cross == max(s.cross for s in segs if s.kind == "protrusion") else 0.0)
            if upright:  # a spout or nozzle sticks out at the top; a handle or trigger lower down
                at_top = seg.axis_pos >= cfg.top_axis_pos
                score += (1.5 if at_top else -0.5) if last in TOP_PROTRUSION_WORDS else (-2.0 if at_top else 0.5)
            return score
        return -1.0
    score = 0.0
    if role == "band":
        return -2.0
    if upright and last in PROTRUSION_WORDS and last not in TOP_PROTRUSION_WORDS:
        # a trigger or an ear sticks out of an upright object's side: never a slice of its axis profile
        # (the top slice of a spray bottle's head is not its trigger)
        return -1.0
    if role == "middle":
        return 2.0 if (seg.kind == "chain" and not is_end and seg.n_chain > 2) else (0.3 if seg.n_chain == 2 else -1.0)
    ends = [s for s in chain if s.order in (0, s.n_chain - 1)]
    slender = lambda s: s.length / max(s.cross, 1e-6)
    size = lambda s: s.length * s.cross
    if role == "grip":
        if upright:
            return -0.5
        score += 1.0 if is_end else -0.5
        if name.lower().endswith("s") and len(ends) > 1:
            # a plural grip ("handles") is a pair of prongs or loops: the end with the most gaps
            # finger loops enclose holes; when no end does, the end with the most gaps (spread arms)
            looped = [s for s in ends if s.holes >= cfg.loop_min_holes]
            pick = max(looped, key=lambda s: s.holes) if looped else min(ends, key=lambda s: s.fill)
            if is_end and seg is pick:
                score += 1.5
            return score
        # a grip is a slender end a hand can close on: too thin (a shaft, < 6.5 mm across) does not count,
        # nor a squat piece (shorter than 1.5 x its width: a slice off the end of a round body, or a lying
        # mug's whole body when its handle is out of view)
        if seg.length < GRIP_MIN_ELONGATION * max(seg.width, seg.thick):
            return -0.5
        graspable = [s for s in ends if max(s.width, s.thick) >= cfg.min_grip_size_m] or ends
        if is_end and seg is max(graspable, key=slender):
            score += 1.0
        if _section(seg) == min(_section(s) for s in chain):
            score += 0.5
    elif role == "small_end":
        if seg.n_chain == 1:
            return -1.0
        score += 1.0 if is_end else -0.5
        if is_end and seg is min(ends, key=size):
            score += 1.0
        if upright and seg.order == seg.n_chain - 1:
            score += 1.0
    elif role == "bottom":
        if upright:
            score += 1.5 if seg.order == 0 else -0.5
        else:  # a body or base lying on the table is its main mass
            score += 1.0 if len(seg.idx) == max(len(s.idx) for s in chain) else 0.0
    else:  # functional end: head, blade, bowl, jaws ...
        score += 0.8 if is_end else 0.0
        if _section(seg) == max(_section(s) for s in chain):
            score += 0.5
    return score


def name_segments(segs: list[Segment], part_names: list[str], upright: bool, cfg: GeometricConfig | None = None) -> None:
    """Give each segment at most one name, each name at most once, maximising the summed cue score
    (exhaustive over assignments; only positive-scoring pairs are kept)."""
    if not segs or not part_names:
        return
    m = len(segs)
    cfg = cfg or GeometricConfig()
    S = np.array([[_score(s, nm, segs, upright, cfg) for nm in part_names] for s in segs])
    best, best_assign = -np.inf, None
    names = list(range(len(part_names))) + [-1] * m
    for perm in set(itertools.permutations(names, m)):
        tot = sum(S[i, j] if j >= 0 else 0.0 for i, j in enumerate(perm))
        if tot > best + 1e-9 or (abs(tot - best) <= 1e-9 and best_assign is not None and perm < best_assign):
            best, best_assign = tot, perm
    for i, j in enumerate(best_assign or ()):
        if j >= 0 and S[i, j] > 0:
            segs[i].name = part_names[j]


# ------------------------------------------------------------------------------------------------ backend
class GeometricPartSegmenter:
    name = "geometric"

    def __init__(self, **cfg: Any):
        self.cfg = GeometricConfig.from_kwargs(**cfg)

    def segment(self, frame: RGBDFrame, objseg, object_name: str, part_names: list[str], scene=None, seed: int = 0):
        labels, segs, info = propose_parts(
            objseg.points_cam, objseg.colors, objseg.table.normal, objseg.table.offset, self.cfg,
            normals_cam=getattr(objseg, "normals_cam", None),
        )
        name_segments(segs, list(part_names), info["upright"], self.cfg)
        lab_img = _label_image(frame.shape, objseg.pixels, labels, objseg.mask.data)
        out: list[PartMask] = []
        for i, sg in enumerate(segs):
            m = lab_img == i
            if not m.any():
                continue
            out.append(PartMask(name=sg.name, mask=Mask(m, name=sg.name), score=0.5, source=f"{SOURCE}:{sg.kind}"))
        return out


def _label_image(shape, pixels, labels, obj_mask) -> np.ndarray:
    """Per-pixel segment index over the whole object mask (-1 outside); depth-less object pixels take the
    label of the nearest labelled pixel."""
    img = -np.ones(shape, int)
    img[pixels[:, 0], pixels[:, 1]] = labels
    need = obj_mask & (img < 0)
    if need.any() and (img >= 0).any():
        r0, c0, r1, c1 = bbox_of(obj_mask)
        ys, xs = slice(r0, r1 + 1), slice(c0, c1 + 1)
        crop = img[ys, xs]
        _, (ri, ci) = ndimage.distance_transform_edt(crop < 0, return_indices=True)
        filled = crop[ri, ci]
        nm = need[ys, xs]
        crop[nm] = filled[nm]
        img[ys, xs] = crop
    img[~obj_mask] = -1
    return img
