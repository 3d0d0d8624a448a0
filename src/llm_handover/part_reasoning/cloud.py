"""The object's point cloud with the pixel <-> point correspondence, the working part masks, DBSCAN of
unlabelled points, and the geometric descriptors the reasoner receives.

All 3D work happens in the *reasoning frame*: world when the frame has ``cam2world`` (z up, table at
z = 0), camera otherwise. Masks stay image-size booleans throughout, so every 3D decision maps back to
pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from llm_handover.core.geometry import backproject, geometry_from_points, voxel_index
from llm_handover.core.transforms import transform_points
from llm_handover.core.types import Mask, PartGeometry, RGBDFrame, TablePlane
from llm_handover.errors import EmptyMaskError, InputError
from llm_handover.part_reasoning.config import PartReasoningConfig


@dataclass
class WorkingPart:
    """A part mask while the reasoning edits it (mutable; frozen :class:`PartMask` only at the end)."""

    name: str
    mask: np.ndarray  # (H, W) bool, owned copy
    score: float = 1.0
    source: str = ""
    spilled: bool = False  # it reached beyond the object mask's tolerance (its borders are unreliable)
    band: np.ndarray | None = None  # pixels taken off a spilled mask by eroding it by its spill width

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(n for n in self.name.split("+") if n)


#: point sets are described (PCA box, spreads) from at most this many evenly spaced points
DESCRIBE_MAX_POINTS = 2000


def _even_subsample(idx: np.ndarray, max_points: int | None) -> np.ndarray:
    """``idx``, or every k-th of it so that at most ``max_points`` remain (None: all)."""
    idx = np.asarray(idx)
    if max_points is not None and len(idx) > max_points:
        return idx[:: int(np.ceil(len(idx) / max_points))]
    return idx


class ObjectCloud:
    """Points of the object mask (valid depth only) in the reasoning frame, indexable by image masks."""

    def __init__(self, frame: RGBDFrame, object_mask: Mask, table: TablePlane | None, cfg: PartReasoningConfig):
        if object_mask.shape != frame.shape:
            raise InputError(
                f"object_mask is {object_mask.shape} but the frame is {frame.shape}; pass the mask of this image"
            )
        self.cfg = cfg
        self.shape = frame.shape
        self.object_mask = np.asarray(object_mask.data, bool)
        points_cam, pixels = backproject(frame.depth_m, frame.intrinsics, object_mask)
        if len(points_cam) < 10:
            raise EmptyMaskError(
                f"object mask has {len(points_cam)} pixels with valid depth (need >= 10); "
                "check the mask and the depth image"
            )
        rows, cols = np.nonzero(self.object_mask)
        self.bbox = (int(rows.min()), int(rows.max()) + 1, int(cols.min()), int(cols.max()) + 1)
        self.frame_name = "cam" if frame.cam2world is None else "world"
        self.points = points_cam if frame.cam2world is None else transform_points(frame.cam2world, points_cam)
        self.pixels = pixels
        self.index = np.full(self.shape, -1, np.int32)
        self.index[pixels[:, 0], pixels[:, 1]] = np.arange(len(pixels), dtype=np.int32)
        self.geometry = geometry_from_points(self.points, "object", self.frame_name)
        self.up, self.table_offset = self._up_direction(frame, table)
        # Axis coordinate of every point along the object's dominant axis, and its range.
        self.axial = (self.points - self.geometry.center) @ self.geometry.axis
        self.axial_min, self.axial_max = float(self.axial.min()), float(self.axial.max())
        #: per point: index of the base segmenter's unlabelled mask that holds it (-1 = none); clusters split
        #: along these segment boundaries (set with :meth:`set_hints`)
        self.hint_label = np.full(self.n, -1, np.int32)
        self.hint_names: list[str] = []

    def set_hints(self, masks: list[np.ndarray], names: list[str] | None = None) -> None:
        self.hint_label[:] = -1
        #: per hint mask: the tentative name the base segmenter gave it ("" = none)
        self.hint_names = list(names) if names is not None else [""] * len(masks)
        for k, m in enumerate(masks):
            idx = self.indices(m)
            free = idx[self.hint_label[idx] < 0]
            self.hint_label[free] = k

    def crop_slices(self, margin: int) -> tuple[slice, slice]:
        """Slices of the object's bounding box grown by ``margin`` pixels (clipped to the image): 2D
        morphology runs there instead of on the whole image."""
        r0, r1, c0, c1 = self.bbox
        H, W = self.shape
        return slice(max(r0 - margin, 0), min(r1 + margin, H)), slice(max(c0 - margin, 0), min(c1 + margin, W))

    # -------------------------------------------------------------------------------- support
    def _up_direction(self, frame: RGBDFrame, table: TablePlane | None) -> tuple[np.ndarray | None, float]:
        if table is not None:
            n, d = np.asarray(table.normal, float), float(table.offset)
            if table.frame == "cam" and self.frame_name == "world":
                R, t = frame.cam2world[:3, :3], frame.cam2world[:3, 3]
                n = R @ n
                d = d - float(n @ t)
            elif table.frame == "world" and self.frame_name == "cam":
                raise InputError("table plane is in the world frame but the frame has no cam2world; pass it in 'cam'")
            return n, d
        if self.frame_name == "world":
            return np.array([0.0, 0.0, 1.0]), 0.0
        return None, 0.0

    def height(self, points: np.ndarray) -> np.ndarray | None:
        """Height above the table (or world z when only cam2world is known); None without either."""
        if self.up is None:
            return None
        return points @ self.up + self.table_offset

    @property
    def n(self) -> int:
        return len(self.points)

    def indices(self, mask2d: np.ndarray) -> np.ndarray:
        idx = self.index[np.asarray(mask2d, bool)]
        return idx[idx >= 0]

    def mask_from_indices(self, idx: np.ndarray) -> np.ndarray:
        m = np.zeros(self.shape, bool)
        px = self.pixels[np.asarray(idx, np.int64)]
        m[px[:, 0], px[:, 1]] = True
        return m

    def part_geometry(self, idx: np.ndarray, name: str, max_points: int | None = None) -> PartGeometry:
        """Geometry of the points ``idx``; with ``max_points``, PCA on an even subsample (descriptors)."""
        return geometry_from_points(self.points[_even_subsample(idx, max_points)], name, self.frame_name)

    # -------------------------------------------------------------------------------- remainder and clusters
    def remainder(self, parts: list[WorkingPart], open_px: int | None = None) -> np.ndarray:
        """Indices of object points in no part mask, after a 2D opening that removes border slivers."""
        labelled = np.zeros(self.shape, bool)
        for p in parts:
            labelled |= p.mask
        rest = self.object_mask & ~labelled
        k = self.cfg.remainder_open_px if open_px is None else open_px
        if k > 0 and rest.any():
            sl = self.crop_slices(k + 1)
            opened = np.zeros_like(rest)
            opened[sl] = ndimage.binary_opening(rest[sl], structure=np.ones((3, 3), bool), iterations=k)
            rest = opened
        return self.indices(rest)

    def clusters(self, idx: np.ndarray, eps_m: float | None = None) -> list[np.ndarray]:
        """DBSCAN of the points ``idx`` (voxelised first); clusters >= min_cluster_fraction, largest first."""
        idx = np.asarray(idx, np.int64)
        min_pts = max(int(np.ceil(self.cfg.min_cluster_fraction * self.n)), 5)
        if len(idx) < min_pts:
            return []
        eps = float(eps_m or self.cfg.dbscan_eps_m)
        voxel = min(self.cfg.voxel_m, eps / 2.0)
        _, inverse, counts = voxel_index(self.points[idx], voxel)
        centers = np.zeros((len(counts), 3))
        np.add.at(centers, inverse, self.points[idx])
        centers /= counts[:, None]
        labels = _dbscan(centers, counts, eps, self.cfg.dbscan_min_samples)
        point_labels = labels[inverse]
        out = []
        for lab in np.unique(point_labels):
            if lab < 0:
                continue
            members = idx[point_labels == lab]
            if len(members) < min_pts:
                continue
            out.extend(self._split_by_hints(members, min_pts))
        out.sort(key=len, reverse=True)
        return out

    def _split_by_hints(self, members: np.ndarray, min_pts: int) -> list[np.ndarray]:
        """A cluster spanning several of the segmenter's unlabelled masks splits along their boundaries;
        pieces below ``min_pts`` join the largest piece."""
        h = self.hint_label[members]
        keys, counts = np.unique(h, return_counts=True)
        if len(keys) == 1:
            return [members]
        big = [k for k, c in zip(keys, counts) if c >= min_pts]
        if len(big) <= 1:
            return [members]
        largest = keys[np.argmax(counts)]
        pieces = {k: [members[h == k]] for k in big}
        for k, c in zip(keys, counts):
            if k not in pieces:
                pieces[largest].append(members[h == k])
        return [np.concatenate(v) for v in pieces.values()]

    # -------------------------------------------------------------------------------- relations
    def min_distance(self, a: np.ndarray, b: np.ndarray) -> float:
        if len(a) == 0 or len(b) == 0:
            return float("inf")
        pa, pb = _subsample(self.points[a]), _subsample(self.points[b])
        d, _ = cKDTree(pb).query(pa, k=1)
        return float(d.min())

    def hint_name(self, idx: np.ndarray) -> str:
        """The tentative name of the hint mask holding most of the points ``idx`` ("" when none)."""
        h = self.hint_label[np.asarray(idx, np.int64)]
        h = h[h >= 0]
        if not len(h) or not self.hint_names:
            return ""
        vals, counts = np.unique(h, return_counts=True)
        k = int(vals[np.argmax(counts)])
        return self.hint_names[k] if counts.max() >= 0.5 * len(idx) and k < len(self.hint_names) else ""

    def describe(self, idx: np.ndarray, name: str) -> dict:
        """Geometry and layout of a point set, as the reasoner receives it (rounded, JSON-ready)."""
        g = self.part_geometry(idx, name, max_points=DESCRIBE_MAX_POINTS)
        span = max(self.axial_max - self.axial_min, 1e-9)
        ax = self.axial[idx]
        d = g.to_dict(decimals=4)
        d.pop("frame", None)
        d["n_points"] = len(idx)
        # cross-section: the 5-95 % spread along the box's second and third axes, so a few mixed-depth
        # silhouette pixels do not make a flat part look thick (a knife blade's full extent across its
        # plane was 12.6 mm on a 23 mm wide blade, as thick as its handle)
        pts = self.points[_even_subsample(idx, DESCRIBE_MAX_POINTS)]  # the points the box was fitted on
        loc = (pts - np.asarray(g.obb_center, float)) @ np.asarray(g.obb_rotation, float)
        spread = np.percentile(loc, 95, axis=0) - np.percentile(loc, 5, axis=0) if len(pts) >= 3 else g.obb_extent
        d["width"] = round(float(spread[1]), 4)
        d["thickness"] = round(float(spread[2]), 4)
        d["fraction_of_object"] = round(len(idx) / self.n, 3)
        d["axial_min"] = round(float((ax.min() - self.axial_min) / span), 3)
        d["axial_max"] = round(float((ax.max() - self.axial_min) / span), 3)
        d["axial_center"] = round(float((ax.mean() - self.axial_min) / span), 3)
        h = self.height(self.points[idx])
        if h is not None:
            d["height_center"] = round(float(h.mean()), 4)
            d["height_max"] = round(float(h.max()), 4)
        return d

    def describe_parts(self, parts: list[WorkingPart]) -> list[dict]:
        """Descriptions of the parts that have 3D points (depthless masks have no geometry to give)."""
        out = []
        for p in parts:
            idx = self.indices(p.mask)
            if len(idx):
                out.append(self.describe(idx, p.name))
        return out

    def describe_object(self) -> dict:
        d = self.geometry.to_dict(decimals=4)
        d.pop("frame", None)
        d["width"] = round(float(self.geometry.obb_extent[1]), 4)
        h = self.height(self.points)
        if h is not None:
            d["height_min"] = round(float(h.min()), 4)
            d["height_max"] = round(float(h.max()), 4)
        return d

    def describe_table(self) -> dict | None:
        if self.up is None:
            return None
        ax_up = float(abs(self.geometry.axis @ self.up))
        return {
            "normal": [round(float(x), 4) for x in self.up],
            "offset": round(self.table_offset, 4),
            "frame": self.frame_name,
            "object_axis_to_up_cos": round(ax_up, 3),
            "object_pose": "upright" if ax_up > 0.8 else ("lying" if ax_up < 0.4 else "tilted"),
        }


def _subsample(points: np.ndarray, max_n: int = 1500) -> np.ndarray:
    if len(points) <= max_n:
        return points
    step = int(np.ceil(len(points) / max_n))
    return points[::step]


def _dbscan(points: np.ndarray, weights: np.ndarray, eps: float, min_samples: int) -> np.ndarray:
    """Weighted DBSCAN (a voxel counts as many points as it holds); -1 = noise.

    Core voxels have at least ``min_samples`` points within ``eps`` (their own included); clusters are the
    connected components of core voxels linked within ``eps``; border voxels join a core neighbour's cluster.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(points)
    if n == 0:
        return np.zeros(0, np.int64)
    w = np.asarray(weights, float)
    pairs = cKDTree(points).query_pairs(r=eps, output_type="ndarray")
    i, j = (pairs[:, 0], pairs[:, 1]) if len(pairs) else (np.zeros(0, int), np.zeros(0, int))
    density = w.copy()
    np.add.at(density, i, w[j])
    np.add.at(density, j, w[i])
    core = density >= min_samples
    labels = np.full(n, -1, np.int64)
    if not core.any():
        return labels
    cc = core[i] & core[j]
    graph = coo_matrix((np.ones(int(cc.sum())), (i[cc], j[cc])), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    core_ids = np.flatnonzero(core)
    _, relabel = np.unique(comp[core_ids], return_inverse=True)
    labels[core_ids] = relabel.reshape(-1)
    # border voxels: take the cluster of a core neighbour
    for a, b in ((i, j), (j, i)):
        m = ~core[a] & core[b] & (labels[a] < 0)
        labels[a[m]] = labels[b[m]]
    return labels
