"""Fit the grounding baseline's class priors (src/llm_handover/perception/class_priors.json).

The ``size-shape-kde`` baseline (llm_handover.perception.grounding) keeps, per class, the shape features
of perceived clouds: the depth segmenter's on generated single-object scenes, and the instance
segmenter's on generated cluttered scenes (occluded and touching objects, as the grounding sees them).
This script generates both on their own seeds (1000 and 2000; no evaluation set uses them), keeps the
clouds whose mask overlaps a ground-truth object (IoU >= 0.5 single, >= 0.4 clutter, whose masks are the
half-resolution segments) labelled with that object's class, and writes the JSON.

    PYTHONPATH=src python3 benchmarks/fit_class_priors.py [--data DIR] [--clutter-data DIR] [--clutter-scenes 80]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import time
from pathlib import Path

import numpy as np

from llm_handover.core.catalog import CLASSES
from llm_handover.datasets import generate_dataset
from llm_handover.io.scene import load_scene
from llm_handover.perception.grounding import FEATURE_NAMES, cloud_features
from llm_handover.perception.object_segmentation import segment_object


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, default=Path("/tmp/llm_handover_prior_train"))
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--instances", type=int, default=5)
    ap.add_argument("--poses", type=int, default=3)
    ap.add_argument("--clutter-data", type=Path, default=Path("/tmp/llm_handover_prior_clutter"))
    ap.add_argument("--clutter-seed", type=int, default=2000)
    ap.add_argument("--clutter-scenes", type=int, default=80)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "src/llm_handover/perception/class_priors.json")
    a = ap.parse_args()
    if not (a.data / "index.json").exists():
        generate_dataset(a.data, instances=a.instances, poses=a.poses, seed=a.seed)
    samples: dict[str, list[list[float]]] = {c: [] for c in CLASSES}
    skipped = 0
    t0 = time.perf_counter()
    for d in sorted(p for p in a.data.iterdir() if p.is_dir()):
        sc = load_scene(d)
        cls = sc.meta["object"]
        try:
            seg = segment_object(sc.frame, cls)
        except Exception:
            skipped += 1
            continue
        gt = sc.object_mask.data
        iou = (seg.mask.data & gt).sum() / max((seg.mask.data | gt).sum(), 1)
        if iou < 0.5:
            skipped += 1
            continue
        samples[cls].append([round(float(v), 4) for v in cloud_features(seg.points_cam, seg.table, seg.colors)])
    from llm_handover.datasets.clutter import generate_clutter_dataset, read_instance_image
    from llm_handover.perception.instances import segment_instances

    if a.clutter_scenes and not (a.clutter_data / "index.json").exists():
        generate_clutter_dataset(a.clutter_data, a.clutter_scenes, seed=a.clutter_seed)
    n_clutter = 0
    for d in sorted(p for p in a.clutter_data.iterdir() if p.is_dir()) if a.clutter_scenes else ():
        sc = load_scene(d)
        gt = read_instance_image(d)
        classes = {r["id"]: r["class"] for r in sc.meta["instances"]}
        try:
            seg = segment_instances(sc.frame, full_resolution=False)
        except Exception:
            continue
        for inst in seg.instances:
            m = inst.mask.data
            ids, cnt = np.unique(gt[m], return_counts=True)
            cnt, ids = cnt[ids > 0], ids[ids > 0]
            if not len(ids):
                continue
            k = int(ids[np.argmax(cnt)])
            g = gt == k
            if (m & g).sum() / max((m | g).sum(), 1) >= 0.4:
                col = sc.frame.color[inst.pixels[:, 0], inst.pixels[:, 1]] / 255.0
                samples[classes[k]].append([round(float(v), 4) for v in cloud_features(inst.points_cam, seg.table, col)])
                n_clutter += 1
    allf = np.array([f for v in samples.values() for f in v])
    out = {
        "classifier": "size-shape-kde",
        "features": list(FEATURE_NAMES),
        "fitted_on": f"llm-handover dataset generate --instances {a.instances} --poses {a.poses} --seed {a.seed}; "
                     "depth segmenter clouds with mask IoU >= 0.5; "
                     f"dataset generate --clutter --scenes {a.clutter_scenes} --seed {a.clutter_seed}: "
                     f"{n_clutter} instance clouds with IoU >= 0.4",
        "n_skipped": skipped,
        "scale": [round(float(v), 4) for v in allf.std(axis=0)],
        "samples": samples,
    }
    a.out.write_text(json.dumps(out, indent=0))
    print(f"{len(allf)} samples ({skipped} skipped) in {time.perf_counter() - t0:.0f} s -> {a.out}")
    print(subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())


if __name__ == "__main__":
    main()
