"""Statistics of a generated dataset from its meta.json files: scenes per class, object image area,
per-part visibility rates, and the "every visible part has a non-empty mask" check."""

from __future__ import annotations

import json
import os
from collections import defaultdict
from typing import Any

import numpy as np
from PIL import Image

from llm_handover.core.progress import progress as progress_bar
from llm_handover.io.scene import dataset_scene_dirs


def dataset_stats(dataset_dir: str | os.PathLike, check_masks: bool = True) -> dict[str, Any]:
    """Per-class counts and rates; ``check_masks`` re-reads parts/<part>.png of every visible part."""
    per: dict[str, dict[str, Any]] = defaultdict(lambda: {"scenes": 0, "area": [], "valid": [], "vis": defaultdict(int),
                                                           "dist": []})
    consistent = 0
    dirs = dataset_scene_dirs(dataset_dir)
    for d in progress_bar(dirs, total=len(dirs), desc="dataset stats", unit="scene"):
        m = json.loads((d / "meta.json").read_text())
        c = per[m["object"]]
        c["scenes"] += 1
        c["area"].append(m.get("object_pixels", 0))
        c["valid"].append(m.get("object_depth_valid_fraction", float("nan")))
        c["dist"].append(m.get("camera", {}).get("distance_m", float("nan")))
        for p in m["visible_parts"]:
            c["vis"][p] += 1
        ok = True
        if check_masks:
            for p in m["visible_parts"]:
                with Image.open(d / "parts" / f"{p}.png") as im:
                    if not np.asarray(im).any():
                        ok = False
        consistent += ok
    classes = {}
    for name, c in sorted(per.items()):
        parts = json.loads((next(d for d in dirs if json.loads((d / "meta.json").read_text())["object"] == name)
                            / "meta.json").read_text())["parts"]
        classes[name] = {
            "scenes": c["scenes"],
            "object_pixels_median": int(np.median(c["area"])),
            "object_pixels_min": int(np.min(c["area"])),
            "object_area_pct_median": round(100.0 * float(np.median(c["area"])) / (640 * 480), 2),
            "depth_valid_on_object_median": round(float(np.nanmedian(c["valid"])), 3),
            "camera_distance_m_median": round(float(np.nanmedian(c["dist"])), 3),
            "part_visible_rate": {p: round(c["vis"][p] / c["scenes"], 3) for p in parts},
        }
    n = len(dirs)
    return {"scenes": n, "classes": classes, "scenes_all_visible_parts_nonempty": consistent,
            "scenes_all_visible_parts_nonempty_pct": round(100.0 * consistent / max(n, 1), 2)}


def stats_markdown(st: dict[str, Any]) -> str:
    head = (f"{st['scenes']} scenes; every part marked visible has a non-empty mask in "
            f"{st['scenes_all_visible_parts_nonempty']} ({st['scenes_all_visible_parts_nonempty_pct']} %).")
    lines = [head, "",
             "| class | scenes | object px (median / min) | % of image | depth valid on object | camera m | visible rate per part |",
             "|---|---|---|---|---|---|---|"]
    for name, c in st["classes"].items():
        vis = ", ".join(f"{p} {100 * r:.0f}%" for p, r in c["part_visible_rate"].items())
        lines.append(f"| {name} | {c['scenes']} | {c['object_pixels_median']} / {c['object_pixels_min']} | "
                     f"{c['object_area_pct_median']} | {c['depth_valid_on_object_median']} | "
                     f"{c['camera_distance_m_median']} | {vis} |")
    return "\n".join(lines) + "\n"
