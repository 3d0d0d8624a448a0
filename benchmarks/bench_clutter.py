"""Instance segmentation and grounding on a cluttered set (``dataset generate --clutter``).

Per scene: every ground-truth instance with >= 200 visible pixels is matched to its best predicted
instance (mask IoU; full-resolution instances), and the pipeline's stage 2 (``perception.locate_target``)
is scored: right object (target mask IoU >= 0.3), a typed error (ambiguous / not found), or another
object. Scenes with a second instance of the target's class are reported apart (the name alone cannot
tell them apart: an AmbiguousTargetError is the right answer there). Medians of the times, and the load.

    PYTHONPATH=src python3 benchmarks/bench_clutter.py DATA_DIR [--limit N]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import time
from collections import Counter
from pathlib import Path

import numpy as np

from llm_handover.datasets.clutter import read_instance_image
from llm_handover.errors import HandoverError
from llm_handover.io.scene import dataset_scene_dirs, load_scene
from llm_handover.perception.grounding import locate_target
from llm_handover.perception.instances import segment_instances


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("data", type=Path)
    ap.add_argument("--limit", type=int, default=None)
    a = ap.parse_args()
    print(subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())
    ious, t_seg, t_ground = [], [], []
    outcome: Counter = Counter()
    same: Counter = Counter()
    for d in dataset_scene_dirs(a.data)[: a.limit]:
        sc = load_scene(d)
        gt = read_instance_image(d)
        meta = sc.meta
        t0 = time.perf_counter()
        seg = segment_instances(sc.frame, full_resolution=True)
        t_seg.append(time.perf_counter() - t0)
        for k in range(1, int(gt.max()) + 1):
            g = gt == k
            if g.sum() >= 200:
                ious.append(max([(i.mask.data & g).sum() / (i.mask.data | g).sum() for i in seg.instances] + [0.0]))
        twin = sum(r["class"] == meta["object"] for r in meta["instances"]) > 1
        visible = meta["instances"][0]["visible_fraction"] >= 0.5
        t0 = time.perf_counter()
        try:
            objseg, g = locate_target(sc.frame, meta["object"])
            m, gm = objseg.mask.data, sc.object_mask.data
            res = "right" if (m & gm).sum() / max((m | gm).sum(), 1) >= 0.3 else "wrong"
        except HandoverError as e:
            res = type(e).__name__
        t_ground.append(time.perf_counter() - t0)
        (same if twin else outcome)[(res, "visible" if visible else "hidden")] += 1
    ious = np.array(ious)
    print(json.dumps({
        "scenes": len(t_seg), "gt_instances": len(ious), "instance_iou_ge_0.5": int((ious >= 0.5).sum()),
        "instance_iou_median": round(float(np.median(ious)), 3),
        "grounding_distinct_classes": {f"{k[0]} ({k[1]})": v for k, v in sorted(outcome.items())},
        "grounding_with_a_same_class_distractor": {f"{k[0]} ({k[1]})": v for k, v in sorted(same.items())},
        "segment_instances_s_median": round(statistics.median(t_seg), 3),
        "locate_target_s_median": round(statistics.median(t_ground), 3),
    }, indent=1))
    print(subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())


if __name__ == "__main__":
    main()
