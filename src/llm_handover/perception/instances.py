"""Instance segmentation of the table top: every object above the table, with its mask and cloud.

Built on the depth segmenter's first step (:meth:`DepthSegmenter.clusters`: RANSAC table plane, pixels
above it at half resolution), then

1. **depth discontinuities**: the pixels above the table are connected 4-neighbour by 4-neighbour only
   where the depth steps by less than ``max_step_px`` pixel footprints (a surface steeper than ~74 deg
   to the view, i.e. the silhouette of one object in front of another, cuts the link); connected
   components of at least the depth segmenter's minimum cluster size are segments;
2. **fragments**: a segment linked to a larger one through missing-depth pixels (within ``bridge_px``)
   or directly across a depth step, and within ``merge_distance_m`` in 3D, joins it when it is small
   (< ``fragment_ratio`` of the larger) or of the same colour (its mean chromaticity within
   ``colour_merge`` of the other's) -- a shaft cut off by a specular hole, a mug's handle in front of
   its body -- while touching objects of different colours stay apart;
3. **full resolution**: each instance's pixels at full resolution and its depth-less pixels filled by
   colour (the depth segmenter's step 2), other instances' pixels excluded.

With ``merge="learned"`` step 1 also cuts colour edges and, when the merge's samples file says so, the
links the learned boundary net (:mod:`~llm_handover.perception.boundary_net`) puts in an object-object
boundary band, and step 2 is a region-merge classifier whose features include the net along each shared
border (docs/clutter.md). Without the net, objects whose surfaces touch at the same depth and colour are
not separated. With one instance the pipeline keeps the single-object segmenter's result.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from llm_handover.core.config import check_known_options
from llm_handover.core.geometry import backproject, points_at_pixels
from llm_handover.core.types import Mask, RGBDFrame, TablePlane
from llm_handover.errors import InputError
from llm_handover.perception.cloud import voxel_downsample

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class InstanceConfig:
    """Parameters of :func:`segment_instances` (metres / pixels at half resolution)."""

    max_step_px: float = 3.5  # depth step between neighbours, in pixel footprints (z / f per pixel)
    min_step_m: float = 0.006  # ... but never below this (depth noise)
    bridge_px: int = 8  # missing-depth links between segments, half-resolution pixels
    merge_distance_m: float = 0.02  # segments farther apart in 3D never merge
    fragment_ratio: float = 0.2  # a segment this much smaller than its neighbour is a fragment of it
    colour_merge: float = 0.06  # mean-chromaticity distance under which linked segments merge
    neighbour_voxel_m: float = 0.004  # other instances' points for collision checks
    # neighbours whose colours (chromaticity r, g and brightness, 5x5-smoothed) differ by more than this
    # are not linked either; 0 (default): depth steps only. Measured on a dev set: 0.06 splits a spoon
    # from the scissor it touches only partly, 0.03 over-segments single tools; grounding scores unions
    # of up to three touching instances, so a tool cut at its colour boundaries can be joined again
    colour_edge: float = 0.0
    # step 2's decision: "rules" (fragments and same-coloured segments join) or "learned" (an
    # over-segmentation with colour edges cut at ``learned_colour_edge``, then a region-merge classifier on
    # features of each pair of adjacent segments, trained on generated clutter: merge_pairs.json)
    merge: str = "rules"
    learned_colour_edge: float = 0.03
    # the learned merge joins two groups whose mean pair merge probability reaches this. 0.7 was right or
    # correctly ambiguous in 58 / 50 of 60 dev scenes (seeds 8181 / 5100; 0.5: 55 / 49, with the earlier
    # extra-trees model) but splits the real spat_1 whisk (an object outside the 12 classes, whose grounding
    # takes single instances), so 0.5
    merge_threshold: float = 0.5
    merge_model: str | None = None  # the learned merge's samples file; None: the packaged merge_pairs.json
    # the learned merge's step 1 also cuts the links the boundary net (perception/boundary_net.py) gives a
    # probability above this of joining two objects; 0: no cut; None: the merge samples file's
    # ``boundary_cut`` (its pairs were extracted from that over-segmentation), 0 when it names none
    boundary_cut: float | None = None
    boundary_net: str | None = None  # the boundary net's weights; None: the packaged boundary_net.npz

    def __post_init__(self) -> None:
        if self.merge not in ("rules", "learned"):
            raise InputError(f"instance merge {self.merge!r} is unknown; use 'rules' or 'learned'")

    @classmethod
    def from_kwargs(cls, **cfg: Any) -> InstanceConfig:
        check_known_options(cls, cfg, "instance-segmentation")
        return cls(**cfg)


@dataclass(frozen=True)
class Instance:
    """One object on the table (camera frame). ``mask``: full-resolution mask; ``points_cam`` /
    ``pixels``: one row per mask pixel with valid depth; ``half_mask``: the half-resolution mask the
    depth segmenter's step 2 starts from; ``merged_from``: how many segments it was built of."""

    id: int
    mask: Mask
    points_cam: np.ndarray
    pixels: np.ndarray
    half_mask: np.ndarray
    merged_from: int = 1

    @property
    def area(self) -> int:
        return int(self.mask.area)

    @property
    def centroid_px(self) -> tuple[float, float]:
        r, c = np.nonzero(self.mask.data)
        return float(r.mean()), float(c.mean())


@dataclass(frozen=True)
class InstanceSegmentation:
    """Every instance above ``table``; ``clusters``: the depth segmenter's step 1 it was built on."""

    instances: tuple[Instance, ...]
    table: TablePlane
    clusters: Any
    notes: tuple[str, ...] = field(default_factory=tuple)

    def __len__(self) -> int:
        return len(self.instances)

    def label_image(self, shape: tuple[int, int]) -> np.ndarray:
        """(H, W) int: 0 nothing, k the instance with ``id`` k."""
        out = np.zeros(shape, np.int32)
        for inst in self.instances:
            out[inst.mask.data & (out == 0)] = inst.id
        return out

    def at_pixel(self, row: int, col: int, max_px: float = 12.0) -> Instance | None:
        """The instance whose mask (its holes filled: a pan's floor, too low above the table to count)
        holds pixel (row, col), else the nearest within ``max_px``."""
        best, best_d = None, float(max_px)
        for inst in self.instances:
            m = inst.mask.data
            if 0 <= row < m.shape[0] and 0 <= col < m.shape[1] and ndimage.binary_fill_holes(m)[row, col]:
                return inst
            r, c = np.nonzero(m)
            d = float(np.min(np.hypot(r - row, c - col))) if len(r) else np.inf
            if d <= best_d:
                best, best_d = inst, d
        return best


def _segments(frame: RGBDFrame, cl: Any, cfg: InstanceConfig, boundary: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """Step 1: components of the above-table pixels linked across depth steps smaller than the threshold
    (and, with ``boundary`` -- :func:`~llm_handover.perception.boundary_net.boundary_map` -- and
    ``cfg.boundary_cut`` > 0, not across an edge the boundary net puts between two objects)."""
    st = cl.stride
    above = cl.above
    Hs, Ws = above.shape
    z = frame.depth_m[::st, ::st][:Hs, :Ws].astype(np.float64)
    fx = frame.intrinsics.fx
    thr = np.maximum(cfg.min_step_m, cfg.max_step_px * st * z / fx)
    idx = np.arange(Hs * Ws).reshape(Hs, Ws)
    feat = None
    if cfg.colour_edge > 0:
        rgb = ndimage.uniform_filter(np.asarray(frame.color, np.float32), size=(5, 5, 1))[::st, ::st][:Hs, :Ws] / 255.0
        ssum = rgb.sum(axis=2, keepdims=True) + 0.12
        feat = np.concatenate([rgb[..., :2] / ssum, rgb.max(axis=2, keepdims=True) * 0.5], axis=2).reshape(-1, 3)
    cuts = _boundary_cuts(boundary, cfg.boundary_cut) if boundary is not None and cfg.boundary_cut else None
    rows, cols = [], []
    for i, (a, b, za, zb, ta) in enumerate((
        (idx[:, :-1], idx[:, 1:], z[:, :-1], z[:, 1:], thr[:, :-1]),
        (idx[:-1, :], idx[1:, :], z[:-1, :], z[1:, :], thr[:-1, :]),
        (idx[:-1, :-1], idx[1:, 1:], z[:-1, :-1], z[1:, 1:], thr[:-1, :-1] * 1.42),
        (idx[:-1, 1:], idx[1:, :-1], z[:-1, 1:], z[1:, :-1], thr[:-1, 1:] * 1.42),
    )):
        ok = above.ravel()[a.ravel()] & above.ravel()[b.ravel()] & (np.abs(za - zb).ravel() <= ta.ravel())
        if cuts is not None:
            ok &= ~cuts[i].ravel()
        if feat is not None:
            fa, fb = feat[a.ravel()], feat[b.ravel()]
            ok &= np.sqrt(((fa - fb) ** 2).sum(axis=1)) <= cfg.colour_edge
        rows.append(a.ravel()[ok])
        cols.append(b.ravel()[ok])
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    g = coo_matrix((np.ones(len(r), bool), (r, c)), shape=(Hs * Ws, Hs * Ws))
    _, comp = connected_components(g, directed=False)
    comp = comp.reshape(Hs, Ws)
    comp = np.where(above, comp + 1, 0)
    # only the depth segmenter's surviving clusters count (the same speckle filter)
    comp = np.where(cl.labels > 0, comp, 0)
    ids, inv, counts = np.unique(comp.ravel(), return_inverse=True, return_counts=True)
    keep = (ids > 0) & (counts >= max(cl.min_px // 2, 3))
    remap = np.zeros(len(ids), np.int32)
    remap[keep] = np.arange(1, int(keep.sum()) + 1)
    seg = remap[inv].reshape(Hs, Ws)
    # small components (below the size kept) join the segment they touch in the same cluster
    small = (comp > 0) & (seg == 0)
    if small.any() and seg.max() > 0:
        _, (ir, ic) = ndimage.distance_transform_edt(seg == 0, return_indices=True)
        near = seg[ir, ic]
        same = cl.labels[ir, ic] == cl.labels
        seg = np.where(small & same, near, seg)
    return seg, int(seg.max())


def _boundary_cuts(boundary: np.ndarray, cut: float) -> list[np.ndarray]:
    """Which links of step 1 (right, down, diagonal, anti-diagonal) the boundary net cuts: those whose
    two pixels both lie in its boundary band (probability above ``cut``)."""
    b = boundary > cut
    return [b[:, :-1] & b[:, 1:], b[:-1, :] & b[1:, :], b[:-1, :-1] & b[1:, 1:], b[:-1, 1:] & b[1:, :-1]]


def _chroma_mean(frame: RGBDFrame, m: np.ndarray, st: int) -> np.ndarray:
    r, c = np.nonzero(m)
    rgb = frame.color[np.minimum(r * st, frame.shape[0] - 1), np.minimum(c * st, frame.shape[1] - 1)].astype(np.float64)
    s = rgb.sum(axis=1, keepdims=True) + 30.0
    return np.median(rgb / s, axis=0)


def _segment_pairs(frame: RGBDFrame, cl: Any, seg: np.ndarray, cfg: InstanceConfig) -> tuple[set, set]:
    """The pairs of segments that meet: directly (adjacent pixels, across a depth step) and all, i.e.
    also through a short band of missing depth (``bridge_px``)."""
    st = cl.stride
    Hs, Ws = seg.shape
    invalid = ~frame.valid_depth[::st, ::st][:Hs, :Ws]
    # which segments meet: directly (across a depth step) or through a short band of missing depth
    grown = ndimage.grey_dilation(seg, footprint=np.ones((3, 3)))
    pairs: set[tuple[int, int]] = set()
    touch = (seg > 0) & (grown > 0) & (grown != seg)
    for a, b in zip(seg[touch], grown[touch]):
        pairs.add((min(a, b), max(a, b)))
    direct = set(pairs)
    # bridges: each missing-depth pixel within bridge_px of two segments links them
    if invalid.any():
        dist = ndimage.distance_transform_edt(seg == 0)
        band = invalid & (dist <= cfg.bridge_px)
        lab_band, nb = ndimage.label(band | (seg > 0), structure=np.ones((3, 3)))
        for comp_id in range(1, nb + 1):
            inside = np.unique(seg[(lab_band == comp_id) & (seg > 0)])
            inside = inside[inside > 0]
            for i in range(len(inside)):
                for j in range(i + 1, len(inside)):
                    pairs.add((int(inside[i]), int(inside[j])))
    return direct, pairs


def _segment_clouds(frame: RGBDFrame, cl: Any, seg: np.ndarray):
    """A cached accessor: segment k's points (camera frame, 4 mm voxels)."""
    st = cl.stride
    Hs, Ws = seg.shape
    depth = frame.depth_m[::st, ::st][:Hs, :Ws]
    intr = frame.intrinsics
    clouds: dict[int, np.ndarray] = {}

    def cloud(k: int) -> np.ndarray:
        if k not in clouds:
            r, c = np.nonzero((seg == k) & (depth > 0))
            p = points_at_pixels(r * st, c * st, depth[r, c], intr)
            rep, _ = voxel_downsample(p, 0.004) if len(p) else (np.zeros(0, int), None)
            clouds[k] = p[rep]
        return clouds[k]

    return cloud


#: the learned merge's features of a pair of adjacent segments (the smaller one first; -1 / -3 for
#: convexity: no direct border). A samples file (merge_pairs.json) names the ones its model uses.
PAIR_FEATURES = ("log_area_small", "log_area_ratio", "gap_3d_m", "chroma_distance", "brightness_difference",
                 "border_length_rel", "border_depth_continuous", "border_step_rel", "border_colour_difference",
                 "top_height_ratio", "border_height_rel", "log_area_big",
                 # geometry across the border (bands of BAND_PX on each side of it)
                 "normal_angle_rad", "convexity", "band_height_rel_small", "band_height_rel_big", "border_dip_m",
                 # the boundary net along the shared border (perception/boundary_net.py): its mean probability
                 # of an object-object boundary, and the share of border edges above 0.5
                 "net_boundary_mean", "net_boundary_frac")

#: the border-geometry features (computed only for a model that uses them: the packaged one does not)
GEOMETRY_FEATURES = PAIR_FEATURES[12:17]
#: the boundary net's features (computed only for a model that uses them)
NET_FEATURES = PAIR_FEATURES[17:]
BAND_PX = 4  # half-resolution pixels on each side of a shared border whose normals / heights are compared


def _normal_map(P: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """(Hs, Ws, 3) unit normals (towards the camera) from central differences of the point map ``P``
    (NaN where depth is missing) taken within one segment only, NaN elsewhere."""
    n = np.full(P.shape, np.nan)
    dx = P[1:-1, 2:] - P[1:-1, :-2]
    dy = P[2:, 1:-1] - P[:-2, 1:-1]
    same = ((seg[1:-1, 2:] == seg[1:-1, :-2]) & (seg[2:, 1:-1] == seg[:-2, 1:-1]) & (seg[1:-1, 1:-1] > 0))
    c = np.cross(dx, dy)
    norm = np.linalg.norm(c, axis=2, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = c / norm
    c = np.where((np.sum(c * P[1:-1, 1:-1], axis=2, keepdims=True) > 0), -c, c)
    c[~same | ~np.isfinite(norm[..., 0])] = np.nan
    n[1:-1, 1:-1] = c
    return n


def _border_geometry(seg: np.ndarray, P: np.ndarray, height: np.ndarray, direct: set,
                     tops: dict[int, float]) -> dict[tuple[int, int], tuple[float, ...]]:
    """Per directly touching pair (a, b): the angle between the two sides' mean normals in the bands
    along their shared border, the convexity of the join (LCCP's criterion, (n_a - n_b) . (x_a - x_b) /
    |x_a - x_b| with the bands' mean points: > 0 a ridge or a smooth surface, < 0 a concave valley as
    where two objects touch) and each band's median height relative to its segment's top."""
    normals = _normal_map(P, seg)
    Hs, Ws = seg.shape
    band: dict[tuple[int, int], np.ndarray] = {}  # (a, b): a's pixels within BAND_PX of b
    nbrs: dict[int, set] = {}
    for a, b in direct:
        nbrs.setdefault(a, set()).add(b)
        nbrs.setdefault(b, set()).add(a)
    objs = ndimage.find_objects(seg)
    st = np.ones((3, 3), bool)
    for b, others in nbrs.items():
        sl = objs[b - 1]
        if sl is None:
            continue
        r0, r1 = max(sl[0].start - BAND_PX, 0), min(sl[0].stop + BAND_PX, Hs)
        c0, c1 = max(sl[1].start - BAND_PX, 0), min(sl[1].stop + BAND_PX, Ws)
        crop = seg[r0:r1, c0:c1]
        grown = ndimage.binary_dilation(crop == b, structure=st, iterations=BAND_PX)
        for a in others:
            rr, cc = np.nonzero(grown & (crop == a))
            band[(a, b)] = np.column_stack([rr + r0, cc + c0])
    out = {}
    for a, b in direct:
        ia, ib = band.get((a, b)), band.get((b, a))
        if ia is None or ib is None or not len(ia) or not len(ib):
            continue
        na, nb = normals[ia[:, 0], ia[:, 1]], normals[ib[:, 0], ib[:, 1]]
        xa, xb = P[ia[:, 0], ia[:, 1]], P[ib[:, 0], ib[:, 1]]
        ha, hb = height[ia[:, 0], ia[:, 1]], height[ib[:, 0], ib[:, 1]]
        if not (np.isfinite(na[:, 0]).any() and np.isfinite(nb[:, 0]).any()):
            continue
        ma, mb = np.nanmean(na, axis=0), np.nanmean(nb, axis=0)
        ma, mb = ma / max(np.linalg.norm(ma), 1e-9), mb / max(np.linalg.norm(mb), 1e-9)
        ca, cb = np.nanmean(xa, axis=0), np.nanmean(xb, axis=0)
        d = ca - cb
        conv = float(np.dot(ma - mb, d) / max(np.linalg.norm(d), 1e-6))
        angle = float(np.arccos(np.clip(np.dot(ma, mb), -1.0, 1.0)))
        rel = [float(np.nanmedian(h)) / max(tops[k], 0.002) if np.isfinite(h).any() else -1.0
               for h, k in ((ha, a), (hb, b))]
        out[(a, b)] = (angle, conv, rel[0], rel[1], float(np.nanmedian(ha)) if np.isfinite(ha).any() else np.nan,
                       float(np.nanmedian(hb)) if np.isfinite(hb).any() else np.nan)
    return out


def pair_features(frame: RGBDFrame, cl: Any, seg: np.ndarray, n: int, pairs: set, direct: set,
                  cloud: Any, geometry: bool = True, boundary: np.ndarray | None = None) -> dict[tuple[int, int], np.ndarray]:
    """:data:`PAIR_FEATURES` of every pair of segments of ``seg`` (half resolution) in ``pairs``:
    sizes, 3D gap, colour and brightness difference, and along their shared border (``direct`` pairs)
    how much of it is depth-continuous, the depth step, the colour step and the height of the join
    relative to the two sides (a valley between two objects, a ridge or a plane within one); with
    ``geometry``, :data:`GEOMETRY_FEATURES` across the border (:func:`_border_geometry`), else their
    no-border values; with ``boundary`` (:func:`~llm_handover.perception.boundary_net.boundary_map`),
    :data:`NET_FEATURES` along the border, else -1.

    (The grounding classifier's posteriors of the union and of the parts as four more features gave the
    same right-object counts on the dev sets at twice the time, so they are not used.)"""
    st = cl.stride
    Hs, Ws = seg.shape
    z = frame.depth_m[::st, ::st][:Hs, :Ws].astype(np.float64)
    thr = np.maximum(0.006, 3.5 * st * z / frame.intrinsics.fx)
    rgb = ndimage.uniform_filter(np.asarray(frame.color, np.float32), size=(5, 5, 1))[::st, ::st][:Hs, :Ws] / 255.0
    ssum = rgb.sum(axis=2, keepdims=True) + 0.12
    col = np.concatenate([rgb[..., :2] / ssum, rgb.max(axis=2, keepdims=True) * 0.5], axis=2)
    r, c = np.nonzero(z > 0)
    intr = frame.intrinsics
    P = points_at_pixels(r * st, c * st, z[r, c], intr)
    height = np.full((Hs, Ws), np.nan)
    height[r, c] = cl.table.signed_distance(P)
    Pmap = np.full((Hs, Ws, 3), np.nan)
    Pmap[r, c] = P
    border: dict[tuple[int, int], list] = {}
    net = boundary if boundary is not None else np.full((Hs, Ws), np.nan)
    for A, B, sl_a, sl_b in ((seg[:, :-1], seg[:, 1:], np.s_[:, :-1], np.s_[:, 1:]),
                             (seg[:-1, :], seg[1:, :], np.s_[:-1, :], np.s_[1:, :])):
        m = (A > 0) & (B > 0) & (A != B)
        if not m.any():
            continue
        a, b = A[m], B[m]
        za, zb = z[sl_a][m], z[sl_b][m]
        step = np.where((za > 0) & (zb > 0), np.abs(za - zb) / thr[sl_a][m], np.nan)
        cdiff = np.linalg.norm(col[sl_a][m] - col[sl_b][m], axis=1)
        hh = np.nanmean(np.column_stack([height[sl_a][m], height[sl_b][m]]), axis=1)
        pb = np.maximum(net[sl_a][m], net[sl_b][m])  # the boundary net on either side of the edge
        for k in range(len(a)):
            border.setdefault((int(min(a[k], b[k])), int(max(a[k], b[k]))), []).append((step[k], cdiff[k], hh[k], pb[k]))
    areas = np.bincount(seg.ravel(), minlength=n + 1).astype(float)
    stats = {}
    for k in range(1, n + 1):
        mk = seg == k
        hk = height[mk]
        hk = hk[np.isfinite(hk)]
        ck = col[mk]
        stats[k] = (np.median(ck[:, :2], axis=0), float(np.median(ck[:, 2])),
                    float(np.percentile(hk, 98)) if len(hk) else 0.0, float(np.median(hk)) if len(hk) else 0.0)
    geo = (_border_geometry(seg, Pmap, height, {p for p in direct if p in pairs}, {k: stats[k][2] for k in stats})
           if geometry else {})
    out = {}
    for a, b in sorted(pairs):
        sm, bg = (a, b) if areas[a] <= areas[b] else (b, a)
        pa, pb = cloud(a), cloud(b)
        gap = float(cKDTree(pa).query(pb, k=1)[0].min()) if len(pa) and len(pb) else 1.0
        f = [np.log(areas[sm]), np.log(areas[sm] / areas[bg]), gap,
             float(np.linalg.norm(stats[a][0] - stats[b][0])), abs(stats[a][1] - stats[b][1]),
             -1.0, -1.0, -1.0, -1.0, stats[sm][2] / max(stats[bg][2], 0.002), -1.0, np.log(areas[bg]),
             -1.0, -3.0, -1.0, -1.0, -1.0, -1.0, -1.0]
        rows = np.array(border.get((a, b), []), float)
        if (a, b) in direct and len(rows):
            steps = rows[:, 0][np.isfinite(rows[:, 0])]
            hb = rows[:, 2][np.isfinite(rows[:, 2])]
            f[5] = len(rows) / np.sqrt(areas[sm])
            f[6] = float((steps <= 1.0).mean()) if len(steps) else 0.0
            f[7] = float(min(np.median(steps), 20.0)) if len(steps) else 20.0
            f[8] = float(np.median(rows[:, 1]))
            f[10] = float(np.median(hb)) / max(min(stats[a][3], stats[b][3]), 0.002) if len(hb) else -1.0
            if boundary is not None:
                f[17], f[18] = float(rows[:, 3].mean()), float((rows[:, 3] > 0.5).mean())
            if (a, b) in geo:
                angle, conv, rel_a, rel_b, h_a, h_b = geo[(a, b)]
                f[12], f[13] = angle, conv
                f[14], f[15] = (rel_a, rel_b) if sm == a else (rel_b, rel_a)
                if len(hb) and np.isfinite(h_a) and np.isfinite(h_b):
                    f[16] = float(np.median(hb)) - min(h_a, h_b)  # < 0: the join lies below both sides
        out[(a, b)] = np.array(f, float)
    return out


#: the learners a samples file may name (``"learner"``); extra trees unless it says otherwise
MERGE_LEARNERS = ("extra-trees", "hist-gb")


class _MergeModel:
    """A fitted region-merge classifier (flat arrays, :mod:`llm_handover.core.flat_models`) and the
    columns of :data:`PAIR_FEATURES` it was fitted on."""

    def __init__(self, clf: Any, columns: list[int], boundary_cut: float = 0.0, boundary_net: str | None = None):
        self.clf, self.columns, self.classes_ = clf, columns, clf.classes_
        self.boundary_cut = float(boundary_cut)  # the samples file's step-1 cut by the boundary net
        # the boundary net whose map its pairs were extracted with (None: the packaged one)
        self.boundary_net = boundary_net
        self.uses_geometry = any(PAIR_FEATURES[c] in GEOMETRY_FEATURES for c in columns)
        self.uses_net = any(PAIR_FEATURES[c] in NET_FEATURES for c in columns)

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        return self.clf.predict_proba(np.atleast_2d(X)[:, self.columns])


def make_merge_learner(name: str) -> Any:
    """An unfitted classifier of :data:`MERGE_LEARNERS` (the one fit_merge_model.py cross-validates)."""
    if name == "extra-trees":
        from sklearn.ensemble import ExtraTreesClassifier

        return ExtraTreesClassifier(n_estimators=200, min_samples_leaf=2, random_state=0, n_jobs=1)
    if name == "hist-gb":
        from sklearn.ensemble import HistGradientBoostingClassifier

        return HistGradientBoostingClassifier(max_iter=300, learning_rate=0.06, max_leaf_nodes=31,
                                              l2_regularization=1.0, random_state=0)
    raise InputError(f"merge learner {name!r} is unknown; use one of {list(MERGE_LEARNERS)}")


#: the packaged merge model, flattened (scripts/flatten_models.py), beside merge_pairs.json
MERGE_MODEL_FILE = "merge_model.npz"


def _merge_samples_text(path: str | None) -> str:
    from importlib import resources

    return (Path(path).read_text() if path else
            resources.files("llm_handover.perception").joinpath("merge_pairs.json").read_text())


def fit_merge_classifier(text: str) -> tuple[Any, list[int], str]:
    """Fit the region-merge classifier on a samples file's text (``merge_pairs.json``'s format): the
    fitted scikit-learn estimator, the :data:`PAIR_FEATURES` columns it uses and its learner's name."""
    import json

    d = json.loads(text)
    unknown = [f for f in d["features"] if f not in PAIR_FEATURES]
    if unknown:
        raise InputError(f"merge samples have features {unknown} that pair_features does not compute "
                         f"({list(PAIR_FEATURES)}); rebuild them with benchmarks/fit_merge_model.py")
    columns = [PAIR_FEATURES.index(f) for f in d["features"]]
    learner = d.get("learner", "extra-trees")
    clf = make_merge_learner(learner)
    clf.fit(np.asarray(d["X"], float), np.asarray(d["y"], int))
    return clf, columns, learner


@lru_cache(maxsize=4)
def _merge_forest(path: str | None = None) -> _MergeModel:
    """The region-merge classifier of ``merge_pairs.json``'s samples (or those of ``path``;
    ``benchmarks/fit_merge_model.py``) on the features the file names, as flat arrays: for the packaged
    samples the packaged ``merge_model.npz`` fitted on exactly them, else fitted once per process."""
    import json

    from llm_handover.core.flat_models import flatten, load_matching

    text = _merge_samples_text(path)
    d = json.loads(text)
    cut = float(d.get("boundary_cut", 0.0))  # the over-segmentation its pairs came from
    net = d.get("boundary_net") or None  # and the boundary net they were extracted with
    if net is not None and path and not Path(net).is_absolute():
        net = str(Path(path).resolve().parent / net)
    hit = None if path else load_matching(MERGE_MODEL_FILE, text)
    if hit is not None:
        model, info = hit
        return _MergeModel(model, [PAIR_FEATURES.index(f) for f in info["features"]], cut, net)
    clf, columns, _ = fit_merge_classifier(text)
    return _MergeModel(flatten(clf), columns, cut, net)  # the same answers, without per-tree dispatch or threads


def merge_probabilities(X: np.ndarray, path: str | None = None) -> np.ndarray:
    """P(the two segments are one object) for rows of :data:`PAIR_FEATURES` (all of them; the model
    uses the columns its samples file names)."""
    clf = _merge_forest(path)
    return clf.predict_proba(np.atleast_2d(X))[:, list(clf.classes_).index(1)]


def _merge_segments(frame: RGBDFrame, cl: Any, seg: np.ndarray, n: int, cfg: InstanceConfig,
                    boundary: np.ndarray | None = None) -> tuple[np.ndarray, list[int]]:
    """Step 2: fragments and same-coloured linked segments join (union-find over segment pairs); with
    ``cfg.merge == "learned"`` the region-merge classifier decides instead (``boundary``: the boundary
    net's map, for a model that uses its features)."""
    st = cl.stride
    if n <= 1:
        return seg, [1] * n
    areas = np.bincount(seg.ravel(), minlength=n + 1).astype(float)
    direct, pairs = _segment_pairs(frame, cl, seg, cfg)
    if not pairs:
        return seg, [1] * n
    cloud = _segment_clouds(frame, cl, seg)
    parent = list(range(n + 1))

    def find(k: int) -> int:
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    if cfg.merge == "learned":
        return _learned_merge(frame, cl, seg, n, pairs, direct, cloud, cfg, boundary)
    chroma = {k: _chroma_mean(frame, seg == k, st) for k in range(1, n + 1)}
    # fragments first (smallest pair member first), then same-coloured pairs
    for a, b in sorted(pairs, key=lambda p: min(areas[p[0]], areas[p[1]])):
        pa, pb = cloud(a), cloud(b)
        if not len(pa) or not len(pb):
            continue
        gap = float(cKDTree(pa).query(pb, k=1)[0].min())
        if gap > cfg.merge_distance_m:
            continue
        ra, rb = find(a), find(b)
        if ra == rb:
            continue
        small, big = (a, b) if areas[a] <= areas[b] else (b, a)
        fragment = areas[small] < cfg.fragment_ratio * areas[big]
        same_colour = float(np.linalg.norm(chroma[a] - chroma[b])) < cfg.colour_merge
        if fragment or same_colour:
            parent[max(ra, rb)] = min(ra, rb)
    return _relabel(seg, n, find)


def _learned_merge(frame: RGBDFrame, cl: Any, seg: np.ndarray, n: int, pairs: set, direct: set, cloud: Any,
                   cfg: InstanceConfig, boundary: np.ndarray | None = None) -> tuple[np.ndarray, list[int]]:
    """Average-linkage agglomeration on the region-merge classifier's probabilities: the two groups of
    segments whose pairs (those that meet, within ``merge_distance_m``) have the highest mean merge
    probability join, while that mean reaches ``merge_threshold`` -- two pieces of one tool join, and a
    chain of likely joins cannot pull in a neighbour that is unlike the group."""
    model = _merge_forest(cfg.merge_model)
    feats = pair_features(frame, cl, seg, n, pairs, direct, cloud, geometry=model.uses_geometry,
                          boundary=boundary if model.uses_net else None)
    keys = [k for k in sorted(feats) if feats[k][2] <= cfg.merge_distance_m]
    prob = dict(zip(keys, merge_probabilities(np.array([feats[k] for k in keys]), cfg.merge_model))) if keys else {}
    group = {k: {k} for k in range(1, n + 1)}  # root -> its segments
    root = list(range(n + 1))
    while True:
        link: dict[tuple[int, int], list[float]] = {}
        for (a, b), pr in prob.items():
            ra, rb = root[a], root[b]
            if ra != rb:
                link.setdefault((min(ra, rb), max(ra, rb)), []).append(pr)
        if not link:
            break
        (ra, rb), ps = max(link.items(), key=lambda kv: float(np.mean(kv[1])))
        if float(np.mean(ps)) < cfg.merge_threshold:
            break
        group[ra] |= group.pop(rb)
        for k in group[ra]:
            root[k] = ra
    return _relabel(seg, n, lambda k: root[k])


def _relabel(seg: np.ndarray, n: int, find: Any) -> tuple[np.ndarray, list[int]]:
    roots = np.array([find(k) for k in range(n + 1)])
    uniq = sorted(set(roots[1:].tolist()))
    remap = np.zeros(n + 1, np.int32)
    for new, r in enumerate(uniq, start=1):
        remap[roots == r] = new
    remap[0] = 0
    merged_from = [int((roots[1:] == r).sum()) for r in uniq]
    return remap[seg], merged_from


def segment_instances(frame: RGBDFrame, segmenter: Any = None, full_resolution: bool = True,
                      clusters: Any = None, **cfg: Any) -> InstanceSegmentation:
    """Every object above the table of ``frame`` (see the module docstring). ``segmenter``: a
    :class:`~llm_handover.perception.object_segmentation.DepthSegmenter` whose table and cluster steps
    are used (default: the embedded one). ``full_resolution=False`` skips step 3 (masks are the
    half-resolution segments upsampled: ~0.3 s less per instance; what grounding needs). Raises
    :class:`ObjectNotFoundError` when nothing stands above the table. Instances are ordered by image
    area, largest first, ids 1..n. ``clusters``: the segmenter's step 1 on this frame when already
    computed (a second segmentation of the same frame with other options reuses it)."""
    from llm_handover.perception.object_segmentation import DepthSegmenter

    if not isinstance(frame, RGBDFrame):
        raise InputError(f"frame must be an RGBDFrame, got {type(frame).__name__}")
    c = InstanceConfig.from_kwargs(**cfg)
    seg_impl = segmenter if segmenter is not None else DepthSegmenter()
    cl = clusters if clusters is not None else seg_impl.clusters(frame)
    boundary = None
    if c.merge == "learned":
        model = _merge_forest(c.merge_model)
        c = replace(c, boundary_cut=model.boundary_cut if c.boundary_cut is None else c.boundary_cut,
                    boundary_net=model.boundary_net if c.boundary_net is None else c.boundary_net)
    if c.merge == "learned" and (c.boundary_cut or model.uses_net):
        from llm_handover.perception.boundary_net import boundary_map, load_boundary_net

        boundary = boundary_map(frame, cl, load_boundary_net(c.boundary_net))
    if c.merge == "learned" and c.colour_edge == 0:  # over-segment, the classifier joins
        seg, n = _segments(frame, cl, replace(c, colour_edge=c.learned_colour_edge), boundary)
    else:
        seg, n = _segments(frame, cl, c, boundary)
    seg, merged_from = _merge_segments(frame, cl, seg, n, c, boundary)
    n = int(seg.max())
    H, W = frame.shape
    st = cl.stride
    core = np.zeros((H, W), np.int32)  # each instance's own half-resolution pixels, upsampled
    up = np.kron(seg, np.ones((st, st), np.int32))[:H, :W]
    core[: up.shape[0], : up.shape[1]] = up
    order = sorted(range(1, n + 1), key=lambda k: -int((seg == k).sum()))
    claimed = np.zeros(frame.shape, np.int32)
    instances = []
    for rank, k in enumerate(order, start=1):
        if full_resolution:  # each instance's pixels leave the others'
            m = seg_impl.full_resolution(frame, cl, seg == k) & ((core == 0) | (core == k)) & (claimed == 0)
        else:
            m = core == k
        if m.sum() < 4:
            continue
        claimed[m] = rank
        pts, px = backproject(frame.depth_m, frame.intrinsics, Mask(m, "instance"))
        if len(pts) < 10:
            continue
        instances.append(Instance(id=len(instances) + 1, mask=Mask(m, name=f"instance {len(instances) + 1}"),
                                  points_cam=pts, pixels=px, half_mask=seg == k, merged_from=merged_from[k - 1]))
    notes = (f"{cl.n} cluster(s) above the table -> {n} instance(s) after the depth-step split and merging",)
    log.info("instances: %s", notes[0])
    return InstanceSegmentation(instances=tuple(instances), table=cl.table, clusters=cl, notes=notes)


def neighbour_points(seg: InstanceSegmentation, exclude_id: int, voxel_m: float = 0.004) -> np.ndarray:
    """The points of every instance but ``exclude_id``, voxel-downsampled (camera frame), for collision checks."""
    pts = [inst.points_cam for inst in seg.instances if inst.id != exclude_id and len(inst.points_cam)]
    if not pts:
        return np.zeros((0, 3))
    P = np.vstack(pts)
    rep, _ = voxel_downsample(P, voxel_m)
    return P[rep]


__all__ = ["Instance", "InstanceConfig", "InstanceSegmentation", "neighbour_points", "segment_instances"]
