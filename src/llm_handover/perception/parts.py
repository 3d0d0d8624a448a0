"""Stage 3(a) — off-the-shelf part segmentation, and the fusion of 2D part masks with depth into 3D parts.

Backends, chosen by name (:func:`make_part_segmenter`):

- ``geometric`` (embedded default): proposals from the object's 3D shape and colour
  (:mod:`llm_handover.perception.geometric_parts`), tentatively named from general cues;
- ``learned``: the point network trained on generated objects of the 12 classes
  (:mod:`llm_handover.perception.learned_parts`); ``geometric`` for other objects and low confidence;
- ``gt``: the scene's ground-truth part masks (ablations);
- ``gt-degraded``: ground truth corrupted the way VLPart fails — a part missed, two parts merged, a part
  labelled as its neighbour, a mask spilling outside the object — seeded and configurable, so later
  stages can be measured against known errors;
- ``vlpart``: VLPart from a local checkpoint (:mod:`llm_handover.perception.vlpart`), optional extra.

All return image-size :class:`PartMask` lists. ``geometric`` and ``gt`` masks lie inside the object mask;
``gt-degraded`` (its "spill" corruption) and ``vlpart`` may not — stage 3(b)'s refine step checks that.
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from scipy import ndimage

from llm_handover.core.catalog import CLASS_PARTS
from llm_handover.core.config import check_known_options
from llm_handover.core.geometry import geometry_in_frame
from llm_handover.core.registry import Registry
from llm_handover.core.types import Mask, PartGeometry, PartMask, RGBDFrame
from llm_handover.errors import ConfigError, EmptyMaskError, InputError
from llm_handover.perception.object_segmentation import ObjectSegmentation

log = logging.getLogger(__name__)


class PartSegmenter(Protocol):
    name: str

    def segment(
        self, frame: RGBDFrame, objseg: ObjectSegmentation, object_name: str, part_names: list[str], scene: Any = None, seed: int = 0
    ) -> list[PartMask]: ...


def _need_gt_parts(scene: Any, backend: str) -> dict[str, Mask]:
    parts = getattr(scene, "part_masks", None) if scene is not None else None
    if not parts:
        where = getattr(scene, "path", None)
        raise InputError(
            f"the {backend!r} part segmenter needs a scene with ground-truth parts/<part>.png (scene {where}); "
            "use --parts-backend geometric for captures without part labels"
        )
    return dict(parts)


class GtPartSegmenter:
    """The scene's ground-truth part masks, in the order of ``part_names`` (then any others)."""

    name = "gt"

    def __init__(self, **cfg: Any):
        if cfg:
            raise ConfigError(f"the 'gt' part segmenter takes no options, got {sorted(cfg)}")

    def segment(self, frame, objseg, object_name, part_names, scene=None, seed=0) -> list[PartMask]:
        gt = _need_gt_parts(scene, self.name)
        order = [n for n in part_names if n in gt] + sorted(n for n in gt if n not in part_names)
        return [PartMask(name=n, mask=Mask(gt[n].data, name=n), score=1.0, source="gt") for n in order if not gt[n].empty]


# ------------------------------------------------------------------------------------------------ degraded
ERROR_KINDS = ("miss", "merge", "mislabel", "spill")


@dataclass(frozen=True)
class DegradeConfig:
    """Probability of each corruption per scene (each drawn independently, at most ``max_errors``)."""

    p_miss: float = 0.25
    p_merge: float = 0.25
    p_mislabel: float = 0.25
    p_spill: float = 0.25
    max_errors: int = 2
    spill_px: int = 8  # a spilled mask grows by this many pixels, beyond the object too
    kinds: tuple[str, ...] = ERROR_KINDS  # which corruptions may happen at all

    @classmethod
    def from_kwargs(cls, **cfg: Any) -> DegradeConfig:
        check_known_options(cls, cfg, "gt-degraded")
        if isinstance(cfg.get("kinds"), str):
            cfg["kinds"] = tuple(k for k in cfg["kinds"].split(",") if k)
        c = cls(**cfg)
        unknown = [k for k in c.kinds if k not in ERROR_KINDS]
        if unknown:
            raise ConfigError(f"unknown corruption kind(s) {unknown}; known: {list(ERROR_KINDS)}")
        for k in ERROR_KINDS:
            p = getattr(c, f"p_{k}")
            if not 0.0 <= p <= 1.0:
                raise ConfigError(f"gt-degraded p_{k} must be in [0, 1], got {p}")
        return c


def _neighbours(parts: list[PartMask], i: int) -> list[int]:
    """Indices of parts whose masks touch part ``i`` (within 2 pixels), most shared border first."""
    grown = ndimage.binary_dilation(parts[i].mask.data, iterations=2)
    touch = [(int((grown & p.mask.data).sum()), j) for j, p in enumerate(parts) if j != i]
    return [j for c, j in sorted(touch, reverse=True) if c > 0]


def degrade_parts(parts: Sequence[PartMask], rng: np.random.Generator, cfg: DegradeConfig) -> tuple[list[PartMask], list[str]]:
    """Apply VLPart-like corruptions to ground-truth parts; returns the parts and a log of what was done."""
    out = [PartMask(p.name, p.mask, 1.0, "gt-degraded") for p in parts]
    done: list[str] = []
    kinds = [k for k in cfg.kinds if rng.random() < getattr(cfg, f"p_{k}")]
    rng.shuffle(kinds)
    for kind in kinds[: cfg.max_errors]:
        if not out:
            break
        i = int(rng.integers(len(out)))
        if kind == "miss" and len(out) > 1:
            done.append(f"miss({out[i].name})")
            out.pop(i)
        elif kind in ("merge", "mislabel"):
            nb = _neighbours(out, i)
            if not nb:
                continue
            j = nb[0]
            a, b = out[i], out[j]
            if kind == "merge":  # one mask covering both parts, carrying one of the two names
                merged = Mask(a.mask.data | b.mask.data, name=a.name)
                out[i] = PartMask(a.name, merged, 0.8, "gt-degraded:merge")
                out.pop(j)
                done.append(f"merge({a.name}<-{b.name})")
            else:
                out[i] = PartMask(b.name, Mask(a.mask.data, name=b.name), 0.7, "gt-degraded:mislabel")
                done.append(f"mislabel({a.name}->{b.name})")
        elif kind == "spill":
            a = out[i]
            grown = ndimage.binary_dilation(a.mask.data, iterations=max(int(cfg.spill_px), 1))
            out[i] = PartMask(a.name, Mask(grown, name=a.name), 0.8, "gt-degraded:spill")
            done.append(f"spill({a.name},{cfg.spill_px}px)")
    return out, done


class GtDegradedPartSegmenter:
    """Ground truth with seeded VLPart-like errors (see :class:`DegradeConfig`). The random stream is
    seeded by ``seed`` and the scene's name, so every scene gets its own reproducible corruption."""

    name = "gt-degraded"

    def __init__(self, **cfg: Any):
        self.cfg = DegradeConfig.from_kwargs(**cfg)
        self.last_log: list[str] = []

    def segment(self, frame, objseg, object_name, part_names, scene=None, seed=0) -> list[PartMask]:
        clean = GtPartSegmenter().segment(frame, objseg, object_name, part_names, scene=scene)
        key = f"{seed}:{getattr(scene, 'name', '')}:{object_name}".encode()
        rng = np.random.default_rng(int.from_bytes(hashlib.sha256(key).digest()[:8], "little"))
        parts, self.last_log = degrade_parts(clean, rng, self.cfg)
        if self.last_log:
            log.info("gt-degraded %s: %s", getattr(scene, "name", ""), ", ".join(self.last_log))
        return parts


# ------------------------------------------------------------------------------------------------ factory
#: part segmenter name -> class / factory(**cfg); optional ones are imported when chosen
PART_SEGMENTERS: Registry[Callable[..., Any]] = Registry("part segmenter")
PART_SEGMENTERS.register("geometric", "llm_handover.perception.geometric_parts:GeometricPartSegmenter")
PART_SEGMENTERS.register("gt", GtPartSegmenter)
PART_SEGMENTERS.register("gt-degraded", GtDegradedPartSegmenter)
PART_SEGMENTERS.register("vlpart", "llm_handover.perception.vlpart:VLPartSegmenter")
PART_SEGMENTERS.register("learned", "llm_handover.perception.learned_parts:LearnedPartSegmenter")


def make_part_segmenter(name: str = "geometric", **cfg: Any) -> PartSegmenter:
    """Build a stage-(a) part segmenter by name; :class:`ConfigError` lists the names on a miss."""
    return PART_SEGMENTERS.get(name)(**cfg)


def resolve_part_names(object_name: str | None, part_names: Sequence[str] | None) -> list[str]:
    """The given part names, else the catalogue's for a known class; :class:`InputError` otherwise."""
    if part_names:
        names = [str(n).strip() for n in part_names if str(n).strip()]
        if len(set(names)) != len(names):
            raise InputError(f"part names must be unique, got {list(part_names)}")
        return names
    if object_name in CLASS_PARTS:
        return list(CLASS_PARTS[object_name])
    raise InputError(
        f"no part names for object {object_name!r}: pass them (e.g. --parts handle,head) or use one of the "
        f"known classes {', '.join(CLASS_PARTS)}"
    )


def segment_parts(
    frame: RGBDFrame,
    objseg: ObjectSegmentation,
    object_name: str | None,
    part_names: Sequence[str] | None = None,
    backend: str | PartSegmenter = "geometric",
    scene: Any = None,
    seed: int = 0,
    **cfg: Any,
) -> list[PartMask]:
    """Stage-(a) part masks (image size) of the segmented object; names from ``part_names`` or ""."""
    names = resolve_part_names(object_name, part_names)
    seg = make_part_segmenter(backend, **cfg) if isinstance(backend, str) else backend
    parts = seg.segment(frame, objseg, object_name or "", names, scene=scene, seed=seed)
    for p in parts:
        if p.mask.shape != frame.shape:
            raise InputError(f"part segmenter {seg.name!r} returned a {p.mask.shape} mask for a {frame.shape} image")
    return parts


# ------------------------------------------------------------------------------------------------ geometry
def part_points(frame: RGBDFrame, objseg: ObjectSegmentation, mask: Mask) -> np.ndarray:
    """3D camera-frame points of the object that fall inside ``mask`` (the 2D mask x depth fusion)."""
    inside = mask.data[objseg.pixels[:, 0], objseg.pixels[:, 1]]
    return objseg.points_cam[inside]


def part_geometries(
    frame: RGBDFrame, objseg: ObjectSegmentation, parts: Sequence[PartMask], min_points: int = 3
) -> dict[str, PartGeometry]:
    """Geometry of the object (key "object") and of each named part (unlabelled ones as "unlabelled_<i>"),
    in the world frame when ``frame.cam2world`` is known, else the camera frame.

    Only object points count (a mask spilling onto the table does not move a part's geometry); parts with
    fewer than ``min_points`` points are left out and logged. Two masks with the same name are fused.
    """
    out: dict[str, PartGeometry] = {"object": geometry_in_frame(objseg.points_cam, "object", frame.cam2world)}
    groups: dict[str, np.ndarray] = {}
    k = 0
    for p in parts:
        key = p.name
        if not key:
            key = f"unlabelled_{k}"
            k += 1
        m = p.mask.data if key not in groups else (groups[key] | p.mask.data)
        groups[key] = m
    for key, m in groups.items():
        pts = part_points(frame, objseg, Mask(m, name=key))
        if len(pts) < min_points:
            log.warning("part %r has %d 3D points (need %d); its geometry is left out", key, len(pts), min_points)
            continue
        out[key] = geometry_in_frame(pts, key, frame.cam2world)
    return out


__all__ = [
    "ERROR_KINDS",
    "PART_SEGMENTERS",
    "DegradeConfig",
    "EmptyMaskError",
    "GtDegradedPartSegmenter",
    "GtPartSegmenter",
    "degrade_parts",
    "make_part_segmenter",
    "part_geometries",
    "part_points",
    "resolve_part_names",
    "segment_parts",
]
