"""Stage 2 — Object Segmentation: the target object's mask and cloud from one RGB-D frame.

Backends, chosen by name (:func:`make_object_segmenter`):

- ``depth`` (embedded default): table plane by RANSAC, pixels above it grouped into connected clusters;
  the target is chosen deterministically (see :func:`choose_target`); depth-less pixels next to the
  object are assigned by colour (object vs surrounding table); returns mask and cloud.
- ``gt``: the scene's ground-truth ``object_mask.png`` (ablations); needs ``scene``.
- ``langsam``: LangSAM (GroundingDINO + SAM) text-prompted with the object name, from local
  checkpoints (:mod:`llm_handover.perception.langsam`); optional extra.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from scipy import ndimage

from llm_handover.core.config import check_known_options
from llm_handover.core.geometry import backproject, points_at_pixels
from llm_handover.core.registry import Registry
from llm_handover.core.types import Mask, RGBDFrame, TablePlane
from llm_handover.errors import EmptyMaskError, InputError, NoTableError, ObjectNotFoundError
from llm_handover.perception.cloud import bbox_of, estimate_normals, voxel_downsample
from llm_handover.perception.table import fit_table_plane

log = logging.getLogger(__name__)


# ------------------------------------------------------------------------------------------------ result
@dataclass(frozen=True)
class ObjectSegmentation:
    """The target object in one frame (camera frame throughout).

    ``mask``: (H, W) object mask, including depth-less object pixels. ``points_cam``/``pixels``/
    ``normals_cam``/``colors``: one row per mask pixel *with valid depth* (pixels as (row, col), colours
    in [0, 1], normals unit and facing the camera). ``table``: supporting plane. ``visible_share``:
    estimate of how much of the object is inside the image (1.0 = not cut by the border).
    ``chosen_by``: how the target was picked among candidates. ``scene_points_cam``: downsampled
    non-object scene points near the object (other clusters and table samples) for collision checks.
    """

    mask: Mask
    points_cam: np.ndarray
    pixels: np.ndarray
    normals_cam: np.ndarray
    colors: np.ndarray
    table: TablePlane
    visible_share: float = 1.0
    chosen_by: str = ""
    scene_points_cam: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    backend: str = ""
    n_candidates: int = 1
    warnings: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.points_cam)
        for name, width in (("points_cam", 3), ("pixels", 2), ("normals_cam", 3), ("colors", 3)):
            arr = np.asarray(getattr(self, name))
            if arr.shape != (n, width):
                raise InputError(f"ObjectSegmentation.{name} must be ({n}, {width}), got {arr.shape}")
            arr = np.ascontiguousarray(arr)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        sp = np.ascontiguousarray(np.asarray(self.scene_points_cam, np.float64).reshape(-1, 3))
        sp.setflags(write=False)
        object.__setattr__(self, "scene_points_cam", sp)
        object.__setattr__(self, "warnings", tuple(self.warnings))
        object.__setattr__(self, "visible_share", float(self.visible_share))

    @property
    def heights(self) -> np.ndarray:
        """Height of each object point above the table, metres."""
        return self.table.signed_distance(self.points_cam)


class ObjectSegmenter(Protocol):
    name: str

    def segment(self, frame: RGBDFrame, object_name: str | None, scene: Any = None) -> ObjectSegmentation: ...


# ------------------------------------------------------------------------------------------------ helpers
def _table_from_frame(frame: RGBDFrame, exclude: np.ndarray | None, stride: int, cfg: DepthConfig, return_points: bool = False):
    valid = frame.valid_depth
    if not valid.any():
        raise EmptyMaskError("the depth image has no valid pixel (all zero, NaN or inf); capture depth again")
    sub = np.zeros(frame.shape, bool)
    sub[::stride, ::stride] = True
    m = sub & valid
    if exclude is not None:
        m &= ~exclude
    pts, px = backproject(frame.depth_m, frame.intrinsics, m)
    fit = fit_table_plane(pts, cfg.plane_distance_m, cfg.plane_iterations, cfg.min_table_share, seed=cfg.seed)
    return (fit, pts, px) if return_points else fit


def _height_map(
    frame: RGBDFrame, table: TablePlane, stride: int = 1, rows_cols: tuple[slice, slice] | None = None
) -> np.ndarray:
    """Height above the table of every pixel (NaN where depth is missing), optionally on every
    ``stride``-th pixel or in a crop ``(row slice, col slice)``."""
    intr = frame.intrinsics
    H, W = frame.shape
    ys, xs = rows_cols if rows_cols is not None else (slice(0, H), slice(0, W))
    ys = slice(ys.start, ys.stop, stride)
    xs = slice(xs.start, xs.stop, stride)
    z = frame.depth_m[ys, xs].astype(np.float64)
    cols = (np.arange(W)[xs] - intr.cx) / intr.fx
    rows = (np.arange(H)[ys] - intr.cy) / intr.fy
    n = table.normal
    # n . (x, y, z) + d with x = col_term * z, y = row_term * z
    hmap = z * (n[0] * cols[None, :] + n[1] * rows[:, None] + n[2]) + table.offset
    hmap[z <= 0] = np.nan
    return hmap


def visible_share_of(mask: np.ndarray) -> tuple[float, list[str]]:
    """Share of the object's silhouette outline that is real object boundary rather than image border.

    1.0 when the mask does not touch the border. A rough proxy for how much of the object is in view:
    the part beyond the border is unseen, so this can only flag truncation, not measure it exactly.
    """
    sides = {"top": mask[0, :], "bottom": mask[-1, :], "left": mask[:, 0], "right": mask[:, -1]}
    touched = [k for k, v in sides.items() if v.any()]
    if not touched:
        return 1.0, []
    outline = mask & ~ndimage.binary_erosion(mask, border_value=0)
    on_border = sum(int(v.sum()) for v in sides.values())
    interior_outline = max(int(outline.sum()) - on_border, 0)
    # The hidden remainder is unknown; treat each border pixel of the cut as at least as much hidden
    # outline beyond it as the visible outline per cut width (symmetric extrapolation).
    share = interior_outline / max(interior_outline + 2 * on_border, 1)
    return float(np.clip(share, 0.0, 1.0)), touched


def _label_medians(values: np.ndarray, labels: np.ndarray, n: int) -> np.ndarray:
    """(n,) the median of ``values`` over each label 1..n (as ``ndimage.median``, which took 30x longer)."""
    sel = labels > 0
    lab, val = labels[sel], values[sel]
    order = np.lexsort((val, lab))
    lab, val = lab[order], val[order]
    start = np.searchsorted(lab, np.arange(1, n + 1))
    count = np.bincount(lab, minlength=n + 1)[1:]
    lo, hi = start + (count - 1) // 2, start + count // 2
    return (val[lo] + val[hi]) / 2.0


def choose_target(labels: np.ndarray, n: int, image_shape: tuple[int, int], min_rel_area: float) -> tuple[int, str]:
    """Among clusters whose pixel area is at least ``min_rel_area`` of the largest, the one whose pixel
    centroid is nearest the image centre (ties: larger area, then lower label)."""
    idx = np.arange(1, n + 1)
    rows, cols = np.nonzero(labels)
    lab = labels[rows, cols]
    areas = np.bincount(lab, minlength=n + 1)[1:].astype(float)
    cents = np.column_stack(
        [np.bincount(lab, rows, n + 1)[1:] / np.maximum(areas, 1), np.bincount(lab, cols, n + 1)[1:] / np.maximum(areas, 1)]
    )
    keep = areas >= min_rel_area * areas.max()
    c = np.array([(image_shape[0] - 1) / 2, (image_shape[1] - 1) / 2])
    dist = np.linalg.norm(cents - c, axis=1)
    order = sorted(np.flatnonzero(keep), key=lambda i: (round(float(dist[i]), 3), -areas[i], i))
    best = order[0]
    how = (
        f"nearest the image centre among {int(keep.sum())} of {n} clusters with >= {min_rel_area:.0%} "
        f"of the largest cluster's area (centroid {dist[best]:.0f} px from the centre)"
        if n > 1
        else "the only cluster above the table"
    )
    return int(idx[best]), how


def _colour_fill(
    frame: RGBDFrame,
    obj: np.ndarray,
    table_px: np.ndarray,
    radius: int,
    rounds: int = 3,
    margin: float = 2.0,
    low_px: np.ndarray | None = None,
    reach: int | None = None,
) -> np.ndarray:
    """Pixels next to ``obj`` that have no depth (or are enclosed by it) and whose colour is closer to the
    object's than to the surrounding table's, connected to the object; returns the added pixels.

    ``low_px``: pixels with depth just above the table but under the height threshold (thin parts lying
    flat, the base of an object); they are candidates too. Works on the bounding box of the object plus
    a margin, so cost scales with the object, not the image.
    """
    H, W = obj.shape
    r0, c0, r1, c1 = bbox_of(obj)
    reach = max(int(reach or 0), radius * rounds)  # depth-less pixels may be this far (a specular blade)
    mg = max(2 * radius * rounds, reach + radius) + 4
    ys, xs = slice(max(r0 - mg, 0), min(r1 + mg + 1, H)), slice(max(c0 - mg, 0), min(c1 + mg + 1, W))
    o = obj[ys, xs]
    valid = frame.valid_depth[ys, xs]
    tp = table_px[ys, xs]
    low = low_px[ys, xs] if low_px is not None else np.zeros_like(o)
    free = ~valid | low  # pixels whose depth does not decide: missing, or too close to the table to tell
    col = frame.color[ys, xs].astype(np.float32)
    holes = _holes(o)
    dist = ndimage.distance_transform_edt(~o)
    ring = (dist > radius) & (dist <= 3 * radius) & tp & ~low
    out = np.zeros_like(obj)
    if ring.sum() < 20 or o.sum() < 20:
        out[ys, xs] = holes & ~valid
        return out
    co, ct = _kmeans_centres(_chroma(col[o]), 3), _kmeans_centres(_chroma(col[ring]), 3)

    def objectlike(m: np.ndarray, margin: float = margin) -> np.ndarray:
        f = _chroma(col[m])
        do = np.min(((f[:, None, :] - co[None]) ** 2).sum(-1), axis=1)
        dt = np.min(((f[:, None, :] - ct[None]) ** 2).sum(-1), axis=1)
        res = np.zeros_like(m)
        # specular highlights: saturated and depth-less, they are shine on the object, not matte table
        res[m] = (do * margin < dt) | ((col[m].min(axis=1) >= 245) & ~valid[m])
        return res

    # enclosed pixels: where depth cannot decide, the likelier colour wins; where depth says table (the
    # table seen through a scissor loop) they stay out
    holes &= free
    add = objectlike(holes, 1.0)
    add |= holes & ~valid
    cur = o | add
    # candidates up to rounds * radius away, classified once; kept when connected to the object
    cand = (((dist <= radius * rounds) & free) | ((dist <= reach) & ~valid)) & ~cur
    if cand.any():
        new = objectlike(cand)
        lab, _ = ndimage.label(cur | new, structure=np.ones((3, 3)))
        keep = np.unique(lab[o])
        new &= np.isin(lab, keep[keep > 0])
        cur |= new
    out[ys, xs] = cur & ~o
    return out


def _holes(m: np.ndarray) -> np.ndarray:
    """Background pixels enclosed by ``m`` (components of ~m that do not touch the array border);
    the same as ``binary_fill_holes(m) & ~m`` but by one labelling instead of iterated dilations."""
    lab, n = ndimage.label(~m)
    if n == 0:
        return np.zeros_like(m)
    edge = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
    enclosed = np.ones(n + 1, bool)
    enclosed[edge] = False
    enclosed[0] = False
    return enclosed[lab]


def _chroma(rgb: np.ndarray) -> np.ndarray:
    """Colour features that weigh chromaticity over brightness (shadows darken the table)."""
    s = rgb.sum(axis=1, keepdims=True) + 30.0  # the offset damps the chroma noise of dark pixels
    return np.hstack([rgb / s * 3.0, rgb / 255.0])


def _kmeans_centres(x: np.ndarray, k: int, iters: int = 6) -> np.ndarray:
    if len(x) > 800:
        x = x[np.linspace(0, len(x) - 1, 800).astype(int)]
    k = min(k, len(x))
    c = x[np.linspace(0, len(x) - 1, k).astype(int)].copy()
    for _ in range(iters):
        a = np.argmin(((x[:, None, :] - c[None]) ** 2).sum(-1), axis=1)
        for j in range(k):
            if np.any(a == j):
                c[j] = x[a == j].mean(axis=0)
    return c


# ------------------------------------------------------------------------------------------------ config
@dataclass(frozen=True)
class DepthConfig:
    """Parameters of the ``depth`` backend (metres / pixels)."""

    table_stride: int = 4  # pixel stride of the cloud the table plane is fitted to
    plane_distance_m: float = 0.006  # RANSAC inlier distance
    plane_iterations: int = 120
    min_table_share: float = 0.15
    min_height_m: float = 0.0015  # lowest height above the table that counts as object
    low_fraction: float = 0.3  # pixels between this share of the threshold and it: decided by colour
    noise_factor: float = 4.0  # height threshold = max(min_height_m, noise_factor * table noise)
    max_height_threshold_m: float = 0.012
    max_height_m: float = 0.6  # ignore anything higher (arms, camera rig)
    min_cluster_px: int = 150  # at 640x480; scaled with the image area
    min_rel_area: float = 0.2  # target candidates: clusters with >= this share of the largest area
    merge_distance_m: float = 0.02  # clusters this close (3D) to the target join it
    bridge_px: int = 16  # ... and clusters linked to it through missing depth within this many pixels
    bridge_max_m: float = 0.12  # ... if no farther than this in 3D
    join_fragments: bool = True  # speckle-sized fragments clearly above the table join the target when near it in 3D
    fill_by_colour: bool = True  # assign depth-less pixels next to the object by colour
    max_fill_reach_px: int = 120  # depth-less object pixels are looked for up to the object's size, capped
    normal_voxel_m: float = 0.003
    normal_knn: int = 12
    scene_radius_m: float = 0.25  # scene points kept within this distance of the object centre
    scene_voxel_m: float = 0.01
    seed: int = 0

    @classmethod
    def from_kwargs(cls, **cfg: Any) -> DepthConfig:
        check_known_options(cls, cfg, "depth-segmenter")
        return cls(**cfg)


def _finish(
    frame: RGBDFrame,
    mask: np.ndarray,
    table: TablePlane,
    backend: str,
    chosen_by: str,
    cfg: DepthConfig,
    n_candidates: int = 1,
    cloud: tuple[np.ndarray, np.ndarray] | None = None,
    what: str = "object mask",
) -> ObjectSegmentation:
    """Build the result from a final mask: cloud, normals, colours, visible share, scene points."""
    m = Mask(np.asarray(mask, bool), name="object")
    if m.empty:
        raise EmptyMaskError(f"the {what} is empty; nothing to segment")
    pts, px = backproject(frame.depth_m, frame.intrinsics, m)
    if len(pts) == 0:
        raise EmptyMaskError(
            f"the {what} ({m.area} pixels) has no pixel with valid depth; the object cannot be placed in 3D — "
            "check depth/colour registration or recapture"
        )
    warnings: list[str] = []
    if len(pts) < 0.2 * m.area:
        warnings.append(f"only {len(pts) / m.area:.0%} of the {what} has valid depth")
    share, sides = visible_share_of(m.data)
    if sides:
        warnings.append(
            f"the object is cut by the image border ({', '.join(sides)}); about {share:.0%} of it is visible — "
            "its geometry and parts are partial"
        )
    for w in warnings:
        log.warning("%s", w)
    colors = frame.color[px[:, 0], px[:, 1]].astype(np.float32) / 255.0
    normals = estimate_normals(pts, cfg.normal_voxel_m, cfg.normal_knn)
    scene_pts = _scene_points(frame, m.data, pts.mean(axis=0), cfg, cloud)
    return ObjectSegmentation(
        mask=m,
        points_cam=pts,
        pixels=px,
        normals_cam=normals,
        colors=colors,
        table=table,
        visible_share=share,
        chosen_by=chosen_by,
        scene_points_cam=scene_pts,
        backend=backend,
        n_candidates=n_candidates,
        warnings=tuple(warnings),
    )


def _scene_points(frame, obj_mask, center, cfg: DepthConfig, cloud=None) -> np.ndarray:
    """Non-object points within ``scene_radius_m`` of the object centre, voxel-downsampled; ``cloud`` is
    a (points, pixels) subsample of the frame to reuse (else every 3rd pixel is back-projected)."""
    if cloud is None:
        sub = np.zeros(frame.shape, bool)
        sub[::3, ::3] = True
        cloud = backproject(frame.depth_m, frame.intrinsics, sub)
    pts, px = cloud
    keep = ~obj_mask[px[:, 0], px[:, 1]]
    pts = pts[keep]
    pts = pts[np.einsum("ij,ij->i", pts - center, pts - center) <= cfg.scene_radius_m**2]
    if len(pts) == 0:
        return np.zeros((0, 3))
    rep, _ = voxel_downsample(pts, cfg.scene_voxel_m)
    return pts[rep]


# ------------------------------------------------------------------------------------------------ backends
@dataclass(frozen=True)
class TableClusters:
    """The depth segmenter's step 1: the table, the height threshold, and the clusters above it at
    ``stride`` (half) resolution -- ``heights``/``above``/``labels`` are (H/stride, W/stride) arrays,
    labels 1..n. ``cloud``: the (points, pixels) subsample the table was fitted on."""

    table: TablePlane
    threshold_m: float
    stride: int
    heights: np.ndarray
    above: np.ndarray
    labels: np.ndarray
    n: int
    min_px: int
    cloud: tuple[np.ndarray, np.ndarray]


class DepthSegmenter:
    """Table plane by RANSAC, clusters above it, target nearest the image centre, colour fill."""

    name = "depth"

    def __init__(self, **cfg: Any):
        self.cfg = DepthConfig.from_kwargs(**cfg)

    def segment(self, frame: RGBDFrame, object_name: str | None = None, scene: Any = None) -> ObjectSegmentation:
        cfg = self.cfg
        cl = self.clusters(frame)
        target, how = choose_target(cl.labels, cl.n, cl.labels.shape, cfg.min_rel_area)
        obj2 = self._merge_near(frame, cl.labels, cl.n, target, cl.labels == target, cfg, cl.stride)
        if cfg.join_fragments:
            obj2 = self._join_near_fragments(frame, cl, obj2)
        obj = self.full_resolution(frame, cl, obj2)
        name = f" for {object_name!r}" if object_name else ""
        return _finish(frame, obj, cl.table, self.name, how + name, cfg, n_candidates=cl.n, cloud=cl.cloud)

    def clusters(self, frame: RGBDFrame) -> TableClusters:
        """Step 1: the table plane and the clusters above it, at half resolution (raises
        :class:`ObjectNotFoundError` when nothing stands above the table)."""
        cfg = self.cfg
        fit, tpts, tpx = _table_from_frame(frame, None, cfg.table_stride, cfg, return_points=True)
        table = fit.plane
        thr = float(np.clip(cfg.noise_factor * fit.noise_m, cfg.min_height_m, cfg.max_height_threshold_m))
        # 1. clusters above the table, found at half resolution
        st = 2
        h2 = _height_map(frame, table, stride=st)
        with np.errstate(invalid="ignore"):
            above2 = (h2 > thr) & (h2 < cfg.max_height_m)
        # no morphological opening here: at half resolution it would erase shafts and thin handles;
        # speckle is removed by the minimum cluster size below
        scale = frame.shape[0] * frame.shape[1] / (640 * 480)
        min_px = max(int(cfg.min_cluster_px * scale / st**2), 3)
        labels, n = ndimage.label(above2, structure=np.ones((3, 3)))
        if n:
            areas = np.bincount(labels.ravel(), minlength=n + 1)
            small = areas < min_px
            small[0] = False
            if small.any():
                remap = np.cumsum(~small) - 1  # label 0 stays 0; surviving labels renumbered 1..n'
                remap[small] = 0
                labels = remap[labels]
                n = int(remap.max())
        if n == 0:
            labels, n = self._join_fragments(frame, h2, above2, thr, min_px, cfg, st)
        if n == 0:
            raise ObjectNotFoundError(
                f"nothing stands above the table: no cluster of >= {min_px * st * st} pixels is more than "
                f"{thr * 1000:.1f} mm above the fitted plane; is the object in view and is the depth valid on it?"
            )
        return TableClusters(table=table, threshold_m=thr, stride=st, heights=h2, above=above2, labels=labels,
                             n=int(n), min_px=min_px, cloud=(tpts, tpx))

    def full_resolution(self, frame: RGBDFrame, cl: TableClusters, obj2: np.ndarray) -> np.ndarray:
        """Step 2: the full-resolution mask of the half-resolution object ``obj2`` (its pixels above the
        table near it, plus the depth-less pixels next to it assigned by colour)."""
        cfg, table, thr, st = self.cfg, cl.table, cl.threshold_m, cl.stride
        H, W = frame.shape
        r0, c0, r1, c1 = bbox_of(obj2)
        area_full = int(obj2.sum()) * st * st
        radius = int(np.clip(0.1 * np.sqrt(area_full), 3, 25)) if cfg.fill_by_colour else 0
        diag = int(np.hypot(r1 - r0 + 1, c1 - c0 + 1)) * st
        reach = int(np.clip(diag, 4 * radius, cfg.max_fill_reach_px)) if cfg.fill_by_colour else 0
        mg = max(6 * radius, reach + radius) + 2 * st + 4
        ys = slice(max(r0 * st - mg, 0), min((r1 + 1) * st + mg, H))
        xs = slice(max(c0 * st - mg, 0), min((c1 + 1) * st + mg, W))
        hc = _height_map(frame, table, rows_cols=(ys, xs))
        with np.errstate(invalid="ignore"):
            above = (hc > thr) & (hc < cfg.max_height_m)
            table_c = np.abs(hc) <= thr
        up = np.zeros((H, W), bool)
        up[: H - H % st or H, : W - W % st or W] = np.kron(obj2, np.ones((st, st), bool))[: H, : W]
        seed = ndimage.binary_dilation(up[ys, xs], iterations=st)
        obj_c = above & seed
        obj = np.zeros((H, W), bool)
        obj[ys, xs] = obj_c
        if cfg.fill_by_colour and obj.any():
            tp = np.zeros((H, W), bool)
            tp[ys, xs] = table_c
            lowp = np.zeros((H, W), bool)
            with np.errstate(invalid="ignore"):
                lowp[ys, xs] = (hc > cfg.low_fraction * thr) & (hc <= thr)
            obj |= _colour_fill(frame, obj, tp, radius, low_px=lowp, reach=reach)
        return obj

    @staticmethod
    def _join_fragments(frame, h2, above2, thr, min_px, cfg: DepthConfig, st) -> tuple[np.ndarray, int]:
        """Fallback when no cluster is big enough: a thin shiny object (a flat spoon) whose depth is
        mostly missing shows as fragments above the table separated by depth-less pixels. Fragments
        linked through missing depth (within ``bridge_px``) form one candidate, kept when its pixels
        standing clearly above the table (over twice the threshold; table noise rarely does) reach the
        minimum cluster size. An empty table, even with depth holes, yields nothing."""
        invalid = ~frame.valid_depth[::st, ::st]
        if not above2.any() or not invalid.any():
            return np.zeros(above2.shape, np.int32), 0
        with np.errstate(invalid="ignore"):
            strong = above2 & (h2 > 2 * thr)
        # single noisy pixels do not count as fragments
        flab, fn = ndimage.label(strong, structure=np.ones((3, 3)))
        if fn == 0:
            return np.zeros(above2.shape, np.int32), 0
        fsz = np.bincount(flab.ravel(), minlength=fn + 1)
        frag = strong & (fsz[flab] >= 3)
        if frag.sum() < min_px:
            return np.zeros(above2.shape, np.int32), 0
        near = invalid & (ndimage.distance_transform_edt(~frag) <= cfg.bridge_px / st)
        glab, gn = ndimage.label(frag | near, structure=np.ones((3, 3)))
        counts = np.bincount(glab[frag], minlength=gn + 1)
        keep = counts >= min_px
        keep[0] = False
        if not keep.any():
            return np.zeros(above2.shape, np.int32), 0
        remap = np.zeros(gn + 1, np.int32)
        remap[keep] = np.arange(1, int(keep.sum()) + 1)
        labels = np.where(above2, remap[glab], 0).astype(np.int32)
        log.info("no single cluster above the table; %d group(s) of fragments joined through missing depth", int(keep.sum()))
        return labels, int(keep.sum())

    def _join_near_fragments(self, frame: RGBDFrame, cl: TableClusters, obj2: np.ndarray, max_rounds: int = 8) -> np.ndarray:
        """Fragments of the above-table mask smaller than a cluster (removed as speckle in step 1) that
        stand clearly above the table (median height over twice the threshold) and lie within
        ``merge_distance_m`` (3D) of the object join it, repeatedly, so a chain of fragments joins too: a
        shiny screwdriver shaft or spoon handle whose depth is mostly lost shows as such fragments, and
        without them the shaft and tip are not part of the object at all."""
        from scipy.spatial import cKDTree

        cfg, st, thr = self.cfg, cl.stride, cl.threshold_m
        frag = cl.above & (cl.labels == 0)
        if not frag.any() or not obj2.any():
            return obj2
        flab, fn = ndimage.label(frag, structure=np.ones((3, 3)))
        sl = ndimage.find_objects(flab)
        med = _label_medians(cl.heights, flab, fn)
        g = int(cfg.bridge_max_m * 1000) // st  # fragments are looked for near the object's image box only
        depth, intr = frame.depth_m[::st, ::st], frame.intrinsics

        def pts_of(r, c):
            return points_at_pixels(r * st, c * st, depth[r, c], intr)

        cand = {i + 1 for i in range(fn) if sl[i] is not None and np.asarray(med)[i] > 2 * thr}
        out = obj2.copy()
        new = obj2
        tree_pts = np.zeros((0, 3))
        for _ in range(max_rounds):
            r, c = np.nonzero(new)
            p = pts_of(r, c)
            tree_pts = np.concatenate([tree_pts, p[voxel_downsample(p, 0.004)[0]]])
            tree = cKDTree(tree_pts)
            r0, c0, r1, c1 = bbox_of(out)
            joined = []
            for i in sorted(cand):
                s = sl[i - 1]
                if s[0].start > r1 + g or s[0].stop < r0 - g or s[1].start > c1 + g or s[1].stop < c0 - g:
                    continue
                fr, fc = np.nonzero(flab[s] == i)
                d, _ = tree.query(pts_of(fr + s[0].start, fc + s[1].start), k=1)
                if d.min() <= cfg.merge_distance_m:
                    joined.append(i)
            if not joined:
                break
            cand -= set(joined)
            new = np.isin(flab, joined)
            out |= new
        return out

    @staticmethod
    def _merge_near(frame, labels, n, target, obj, cfg: DepthConfig, st) -> np.ndarray:
        """Other clusters join the target when within ``merge_distance_m`` of it in 3D, or when linked to
        it through missing-depth pixels near it and within ``bridge_max_m`` (a handle cut off by a hole)."""
        dist_m = cfg.merge_distance_m
        if n <= 1:
            return obj
        invalid = ~frame.valid_depth[::st, ::st]
        bridge = invalid & (ndimage.distance_transform_edt(~obj) <= cfg.bridge_px / st)
        blab, _ = ndimage.label(bridge | (labels > 0), structure=np.ones((3, 3)))
        linked = set(np.unique(labels[(blab == blab[obj][0]) & (labels > 0)]).tolist()) - {target}
        from scipy.spatial import cKDTree

        depth = frame.depth_m[::st, ::st]
        intr = frame.intrinsics

        def pts_of(m):
            r, c = np.nonzero(m)
            return points_at_pixels(r * st, c * st, depth[r, c], intr)

        tp = pts_of(obj)
        rep, _ = voxel_downsample(tp, 0.004)
        tree = cKDTree(tp[rep])
        # only clusters whose bounding box comes near the target's in the image are checked
        sl = ndimage.find_objects(labels)
        r0, c0, r1, c1 = bbox_of(obj)
        out = obj.copy()
        for i in range(1, n + 1):
            if i == target or sl[i - 1] is None:
                continue
            s = sl[i - 1]
            g = 60 // st
            if s[0].start > r1 + g or s[0].stop < r0 - g or s[1].start > c1 + g or s[1].stop < c0 - g:
                continue
            op = pts_of(labels == i)
            d, _ = tree.query(op[:: max(len(op) // 500, 1)], k=1)
            if d.min() <= dist_m or (i in linked and d.min() <= cfg.bridge_max_m):
                out |= labels == i
        return out


class GtObjectSegmenter:
    """The scene's ground-truth object mask (ablations); the table is fitted outside the mask."""

    name = "gt"

    def __init__(self, **cfg: Any):
        self.cfg = DepthConfig.from_kwargs(**cfg)

    def segment(self, frame: RGBDFrame, object_name: str | None = None, scene: Any = None) -> ObjectSegmentation:
        if scene is None or getattr(scene, "object_mask", None) is None:
            where = getattr(scene, "path", None)
            raise InputError(
                f"the 'gt' object segmenter needs a scene with object_mask.png (scene {where}); "
                "use --segmenter depth for captures without ground truth"
            )
        m = scene.object_mask.data
        if m.shape != frame.shape:
            raise InputError(f"ground-truth object mask is {m.shape}, frame is {frame.shape}")
        fit = _table_from_frame(frame, ndimage.binary_dilation(m, iterations=3), self.cfg.table_stride, self.cfg)
        return _finish(frame, m.copy(), fit.plane, self.name, "ground-truth object mask", self.cfg, what="ground-truth object mask")


def object_from_mask(frame: RGBDFrame, mask: Mask | np.ndarray, backend: str = "mask", **cfg: Any) -> ObjectSegmentation:
    """An :class:`ObjectSegmentation` from any given object mask (e.g. from an external segmenter)."""
    c = DepthConfig.from_kwargs(**cfg)
    m = mask.data if isinstance(mask, Mask) else np.asarray(mask, bool)
    if m.shape != frame.shape:
        raise InputError(f"object mask is {m.shape}, frame is {frame.shape}; they must match")
    fit = _table_from_frame(frame, ndimage.binary_dilation(m, iterations=3), c.table_stride, c)
    return _finish(frame, m.copy(), fit.plane, backend, "given mask", c)


# ------------------------------------------------------------------------------------------------ factory
#: object segmenter name -> class / factory(**cfg); optional ones are imported when chosen
OBJECT_SEGMENTERS: Registry[Callable[..., Any]] = Registry("object segmenter")
OBJECT_SEGMENTERS.register("depth", DepthSegmenter)
OBJECT_SEGMENTERS.register("gt", GtObjectSegmenter)
OBJECT_SEGMENTERS.register("langsam", "llm_handover.perception.langsam:LangSamSegmenter")


def make_object_segmenter(name: str = "depth", **cfg: Any) -> ObjectSegmenter:
    """Build an object segmenter by name; :class:`ConfigError` lists the names on a miss."""
    return OBJECT_SEGMENTERS.get(name)(**cfg)


def segment_object(
    frame: RGBDFrame, object_name: str | None = None, backend: str = "depth", scene: Any = None, **cfg: Any
) -> ObjectSegmentation:
    """Segment the target object of ``frame`` with the named backend (see module docstring)."""
    if not isinstance(frame, RGBDFrame):
        raise InputError(f"frame must be an RGBDFrame, got {type(frame).__name__}; load it with io.scene.load_scene")
    if not frame.valid_depth.any():
        raise EmptyMaskError("the depth image has no valid pixel (all zero, NaN or inf); capture depth again")
    return make_object_segmenter(backend, **cfg).segment(frame, object_name, scene=scene)


__all__ = [
    "OBJECT_SEGMENTERS",
    "DepthConfig",
    "DepthSegmenter",
    "GtObjectSegmenter",
    "NoTableError",
    "ObjectSegmentation",
    "choose_target",
    "make_object_segmenter",
    "object_from_mask",
    "segment_object",
    "visible_share_of",
]
