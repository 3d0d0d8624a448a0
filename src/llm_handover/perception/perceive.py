"""``perceive``: object segmentation -> stage-(a) parts -> (optional post-step) -> 3D geometry.

The pipeline inserts part reasoning (stage 3(b)) through ``post_parts``; the CLI verb ``perceive`` is a
thin wrapper around :func:`perceive` and :func:`write_perception`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from llm_handover.core.types import Mask, PartGeometry, PartMask, RGBDFrame
from llm_handover.io.scene import Scene, save_scene
from llm_handover.perception.object_segmentation import ObjectSegmentation, segment_object
from llm_handover.perception.parts import part_geometries, resolve_part_names, segment_parts

log = logging.getLogger(__name__)

#: post_parts(frame, objseg, parts, object_name, part_names) -> parts (e.g. part reasoning)
PartsPostStep = Callable[[RGBDFrame, ObjectSegmentation, list[PartMask], str, list[str]], list[PartMask]]


@dataclass(frozen=True)
class PerceptionResult:
    object_name: str
    part_names: tuple[str, ...]
    objseg: ObjectSegmentation
    parts: tuple[PartMask, ...]
    geometry: Mapping[str, PartGeometry]
    timings_ms: Mapping[str, float] = field(default_factory=dict)
    config: Mapping[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "object": self.object_name,
            "part_names": list(self.part_names),
            "object_segmentation": {
                "backend": self.objseg.backend,
                "chosen_by": self.objseg.chosen_by,
                "n_candidates": self.objseg.n_candidates,
                "mask_pixels": self.objseg.mask.area,
                "n_points": len(self.objseg.points_cam),
                "visible_share": round(self.objseg.visible_share, 3),
                "warnings": list(self.objseg.warnings),
                "table": {"normal": self.objseg.table.normal.tolist(), "offset": self.objseg.table.offset, "frame": "cam"},
            },
            "parts_stage_a": [
                {"name": p.name, "pixels": p.mask.area, "score": round(p.score, 3), "source": p.source} for p in self.parts
            ],
            "parts": [g.to_dict() for k, g in self.geometry.items() if k != "object"],
            "object_geometry": self.geometry["object"].to_dict(),
            "timings_ms": {k: round(v, 2) for k, v in self.timings_ms.items()},
            "config": dict(self.config),
        }


def perceive(
    frame: RGBDFrame,
    object_name: str | None,
    part_names: Sequence[str] | None = None,
    segmenter: str = "depth",
    parts_backend: str = "learned",
    scene: Scene | None = None,
    seed: int = 0,
    segmenter_cfg: Mapping[str, Any] | None = None,
    parts_cfg: Mapping[str, Any] | None = None,
    post_parts: PartsPostStep | None = None,
) -> PerceptionResult:
    """Stages 2 and 3(a) on one frame, plus the 3D geometry of the object and its parts."""
    names = resolve_part_names(object_name, part_names)
    t0 = time.perf_counter()
    objseg = segment_object(frame, object_name, backend=segmenter, scene=scene, **dict(segmenter_cfg or {}))
    t1 = time.perf_counter()
    parts = segment_parts(
        frame, objseg, object_name, names, backend=parts_backend, scene=scene, seed=seed, **dict(parts_cfg or {})
    )
    t2 = time.perf_counter()
    timings = {"object_segmentation": (t1 - t0) * 1e3, "part_segmentation": (t2 - t1) * 1e3}
    if post_parts is not None:
        parts = list(post_parts(frame, objseg, list(parts), object_name or "", names))
        t2b = time.perf_counter()
        timings["part_post_step"] = (t2b - t2) * 1e3
        t2 = t2b
    geom = part_geometries(frame, objseg, parts)
    t3 = time.perf_counter()
    timings["geometry"] = (t3 - t2) * 1e3
    timings["total"] = (t3 - t0) * 1e3
    cfg = {"segmenter": segmenter, "parts_backend": parts_backend, "seed": seed}
    return PerceptionResult(object_name or "", tuple(names), objseg, tuple(parts), geom, timings, cfg)


def part_mask_images(result: PerceptionResult) -> dict[str, Mask]:
    """One mask per part name for writing ``parts/<part>.png``: masks with the same name are fused,
    unlabelled ones become ``unlabelled_<i>``, merged labels keep their "a+b" name."""
    out: dict[str, Mask] = {}
    k = 0
    for p in result.parts:
        name = p.name
        if not name:
            name = f"unlabelled_{k}"
            k += 1
        if name in out:
            out[name] = Mask(out[name].data | p.mask.data, name=name)
        else:
            out[name] = Mask(p.mask.data, name=name)
    return out


def write_perception(result: PerceptionResult, frame: RGBDFrame, out_dir: str | Path) -> dict[str, str]:
    """Write ``object_mask.png`` and ``parts/<part>.png`` (0/255) plus the frame, in the scene layout."""
    from llm_handover.core.text import safe_filename
    from llm_handover.io.outputs import prepare_output_dir

    out = prepare_output_dir(out_dir).path  # the CLI claimed it already (then this returns it unchanged)
    meta = {"object": result.object_name, "parts": list(result.part_names), "perception": result.to_dict()}
    parts = part_mask_images(result)
    save_scene(Scene(frame=frame, meta=meta, object_mask=result.objseg.mask, part_masks=parts), out)
    paths = {"object_mask": str(out / "object_mask.png")}
    paths.update({f"part:{n}": str(out / "parts" / f"{safe_filename(n, 'part name')}.png") for n in parts})
    return paths
