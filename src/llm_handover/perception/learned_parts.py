"""The ``learned`` part backend: the trained point network of :mod:`llm_handover.perception.part_net`.

For one of the 12 catalogue classes the network labels every object point with one of the class's parts
(numpy forward pass, no torch); labels go to the image through the point <-> pixel correspondence and to
depth-less object pixels from the nearest labelled pixel, so the masks tile the object mask exactly as
the ``geometric`` backend's do. Each mask's ``score`` is the network's mean softmax confidence on its
points: part reasoning (stage 3(b)) treats a mask under its ``tentative_score`` as only tentatively named.

The ``geometric`` backend runs instead — and the backend says so in ``last_info`` and in each mask's
``source`` (``geometric:<kind>|fallback:<why>``) — when

* the object is not one of the 12 classes, or its part names are not that class's (the network knows
  only the catalogue's parts);
* the network's mean confidence over the object's points is below ``min_confidence``;
* the shape head is confident (>= ``class_veto``) that the object is another class than the named one
  (off by default: 1.0).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from llm_handover.core.catalog import CLASS_PARTS, CLASSES
from llm_handover.core.types import Mask, PartMask, RGBDFrame
from llm_handover.errors import ConfigError

log = logging.getLogger(__name__)

SOURCE = "learned"


@dataclass(frozen=True)
class LearnedPartsConfig:
    """The ``learned`` backend's options (``parts.learned`` of the pipeline config); see the class below."""

    weights: str = ""  # "" = the shipped data/part_net.npz
    min_confidence: float = 0.55
    class_veto: float = 1.0
    fallback: str = "geometric"
    dense: int = 1024
    min_island_share: float = 0.02  # 0 = off; see clean_label_islands


class LearnedPartSegmenter:
    """Options: ``weights`` (path of an exported ``.npz``; default the shipped one), ``min_confidence``
    (0.55), ``class_veto`` (1.0 = off), ``fallback`` ("geometric" or "none"), ``dense`` (1024: the part head
    labels up to this many 3 mm voxel points; 0 = only the network's sample), ``min_island_share`` (0.02; 0 = off:
    a part label's connected pieces on the point graph other than its largest one, each under this share of
    the object's points, take their neighbours' label; :func:`clean_label_islands`)."""

    name = "learned"
    OPTIONS = tuple(f.name for f in fields(LearnedPartsConfig))

    def __init__(self, **cfg: Any):
        bad = sorted(set(cfg) - set(self.OPTIONS))
        if bad:
            raise ConfigError(f"unknown learned part-segmenter option(s) {bad}; known: {list(self.OPTIONS)}")
        self.weights = cfg.get("weights") or None
        self.min_confidence = float(cfg.get("min_confidence", 0.55))
        self.class_veto = float(cfg.get("class_veto", 1.0))
        self.fallback = str(cfg.get("fallback", "geometric"))
        self.dense = int(cfg.get("dense", 1024))
        self.min_island_share = float(cfg.get("min_island_share", 0.02))
        if not 0.0 <= self.min_island_share < 0.5:
            raise ConfigError(f"learned min_island_share must be in [0, 0.5), got {self.min_island_share}")
        if self.fallback not in ("geometric", "none"):
            raise ConfigError(f"learned fallback must be 'geometric' or 'none', got {self.fallback!r}")
        if not 0.0 <= self.min_confidence <= 1.0:
            raise ConfigError(f"learned min_confidence must be in [0, 1], got {self.min_confidence}")
        from llm_handover.perception.part_net import load_part_net

        self.net = load_part_net(self.weights)
        self.last_info: dict[str, Any] = {}

    def _fallback(self, frame, objseg, object_name, part_names, scene, seed, why: str) -> list[PartMask]:
        self.last_info["fallback"] = why
        if self.fallback == "none":
            log.warning("learned parts: %s; no fallback configured, returning no parts", why)
            return []
        log.info("learned parts: %s; using the geometric backend", why)
        from llm_handover.perception.geometric_parts import GeometricPartSegmenter

        parts = GeometricPartSegmenter().segment(frame, objseg, object_name, part_names, scene=scene, seed=seed)
        return [PartMask(p.name, p.mask, p.score, f"{p.source}|fallback:{why}") for p in parts]

    def segment(self, frame: RGBDFrame, objseg, object_name: str, part_names: list[str], scene=None, seed: int = 0):
        from llm_handover.perception.geometric_parts import _label_image
        from llm_handover.perception.part_net import predict_parts

        self.last_info = {"backend": self.name}
        cls = object_name
        if cls not in CLASS_PARTS:
            return self._fallback(frame, objseg, object_name, part_names, scene, seed, f"{object_name!r} is not a trained class")
        names = list(CLASS_PARTS[cls])
        if not set(part_names) <= set(names):
            return self._fallback(frame, objseg, object_name, part_names, scene, seed,
                                  f"part names {list(part_names)} are not the {cls!r} parts {names}")
        if len(objseg.points_cam) < 10:
            return self._fallback(frame, objseg, object_name, part_names, scene, seed, "fewer than 10 object points")
        with _one_blas_thread():
            pred = predict_parts(self.net, objseg.points_cam, objseg.normals_cam, objseg.table.normal, objseg.table.offset, cls,
                                 seed=seed, dense=self.dense)
        conf = float(pred.confidence.mean())
        k = int(np.argmax(pred.class_probs))
        self.last_info.update(confidence=round(conf, 4), predicted_class=CLASSES[k],
                              class_confidence=round(float(pred.class_probs[k]), 4))
        if conf < self.min_confidence:
            return self._fallback(frame, objseg, object_name, part_names, scene, seed,
                                  f"network confidence {conf:.2f} < {self.min_confidence:.2f}")
        if CLASSES[k] != cls and pred.class_probs[k] >= self.class_veto:
            return self._fallback(frame, objseg, object_name, part_names, scene, seed,
                                  f"the shape head says {CLASSES[k]!r} ({pred.class_probs[k]:.2f}), not {cls!r}")
        labels = pred.labels
        if self.min_island_share > 0:
            labels, n_moved = clean_label_islands(objseg.points_cam, labels, self.min_island_share)
            self.last_info["island_points_relabelled"] = n_moved
        lab_img = _label_image(frame.shape, objseg.pixels, labels, objseg.mask.data)
        out: list[PartMask] = []
        for slot, nm in enumerate(names):
            if nm not in part_names:
                continue
            m = lab_img == slot
            if not m.any():
                continue
            score = float(pred.confidence[labels == slot].mean()) if (labels == slot).any() else 0.0
            out.append(PartMask(name=nm, mask=Mask(m, name=nm), score=round(score, 4), source=SOURCE))
        return out


def clean_label_islands(points_cam: np.ndarray, labels: np.ndarray, min_share: float, voxel_m: float = 0.003,
                        link_m: float = 0.0045) -> tuple[np.ndarray, int]:
    """Connected-component cleanup of per-point part labels: ``(labels, n_points_relabelled)``.

    On the object's ``voxel_m`` voxel subsample, voxels within ``link_m`` are linked (the 26-neighbourhood
    of the grid); each label's connected pieces are found on the links between voxels of that label. A
    piece that is not its label's largest one and holds under ``min_share`` of the voxels is an island (a
    stray blob of one part inside another): its points take the label that most of its links to other
    labels lead to. Islands without such links (a separate cluster) keep their label; the largest piece of
    every label is kept, so a small part is never erased by its size alone."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    from llm_handover.perception.cloud import voxel_downsample

    labels = np.asarray(labels).copy()
    rep, inverse = voxel_downsample(np.asarray(points_cam, np.float64), voxel_m)
    lv = labels[rep]
    n = len(rep)
    if n < 3:
        return labels, 0
    pairs = cKDTree(np.asarray(points_cam, np.float64)[rep]).query_pairs(link_m, output_type="ndarray")
    if not len(pairs):
        return labels, 0
    same = lv[pairs[:, 0]] == lv[pairs[:, 1]]
    sp = pairs[same]
    g = coo_matrix((np.ones(len(sp)), (sp[:, 0], sp[:, 1])), shape=(n, n))
    _, comp = connected_components(g, directed=False)
    new_lv = lv.copy()
    cross = pairs[~same]
    for lab in np.unique(lv):
        comps, sizes = np.unique(comp[lv == lab], return_counts=True)
        for c, sz in zip(comps, sizes):
            if sz == sizes.max() and c == comps[np.argmax(sizes)] or sz >= min_share * n:
                continue
            inside = comp == c
            a, b = inside[cross[:, 0]], inside[cross[:, 1]]
            other = np.concatenate([lv[cross[a & ~b, 1]], lv[cross[b & ~a, 0]]])
            if len(other):
                new_lv[inside] = np.bincount(other).argmax()
    moved_vox = new_lv != lv
    if not moved_vox.any():
        return labels, 0
    pt_moved = moved_vox[inverse] & (labels == lv[inverse])
    labels[pt_moved] = new_lv[inverse][pt_moved]
    return labels, int(pt_moved.sum())


def _one_blas_thread():
    """BLAS limited to one thread (a threaded OpenBLAS spin-waits on these small products: 10x slower on
    a loaded 2-core machine)."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(1, user_api="blas")


__all__ = ["LearnedPartSegmenter", "LearnedPartsConfig", "clean_label_islands"]
