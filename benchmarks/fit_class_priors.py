"""Fit the grounding baseline's class priors (src/llm_handover/perception/class_priors.json).

The ``size-shape-trees`` baseline (llm_handover.perception.grounding) is an extra-trees classifier fitted
at load time on the samples this script writes: the shape features of perceived clouds, labelled

* with the class of the generated single object the depth segmenter found (mask IoU >= 0.5), and
* on generated cluttered scenes, for every grounding candidate (an instance or a union of up to three
  touching instances, of the instance segmentation and of a finer one whose colour edges cut too at
  ``--colour-edge`` (0.045: the packaged priors were fitted so, when grounding also scored those pieces;
  0: the instances only)) that matches a ground-truth object with IoU >= 0.5, with that object's class; with ``--none``
  also the candidates that match none (IoU < 0.25: two objects merged, a piece of one) as the class
  ``none`` -- what is not one object -- capped at twice the mean count of a class (seeded draw). On the
  dev set (seed 5000) ``--none`` did not help (right object 44/57 either way, 3 more silent wrong
  choices), so the packaged priors are fitted without it.

The sets are generated on their own seeds (1000 single; 2000 and 3000 cluttered), which no evaluation
uses, unless they already exist.

    PYTHONPATH=src python3 benchmarks/fit_class_priors.py [--data DIR] [--clutter-data DIR ...] [--none]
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
from llm_handover.perception.grounding import (
    FEATURE_NAMES,
    NONE_CLASS,
    _candidates,
    cloud_features,
)
from llm_handover.perception.object_segmentation import segment_object


def _single_samples(data: Path, samples: dict[str, list]) -> int:
    skipped = 0
    for d in sorted(p for p in data.iterdir() if p.is_dir()):
        sc = load_scene(d)
        cls = sc.meta["object"]
        try:
            seg = segment_object(sc.frame, cls)
        except Exception:  # noqa: BLE001 -- a scene the segmenter fails on gives no sample
            skipped += 1
            continue
        gt = sc.object_mask.data
        if (seg.mask.data & gt).sum() / max((seg.mask.data | gt).sum(), 1) < 0.5:
            skipped += 1
            continue
        samples[cls].append([round(float(v), 4) for v in cloud_features(seg.points_cam, seg.table, seg.colors)])
    return skipped


def _clutter_samples(data: Path, samples: dict[str, list], piece_edge: float) -> tuple[int, int]:
    from llm_handover.datasets.clutter import read_instance_image
    from llm_handover.perception.instances import segment_instances

    n_pos = n_none = 0
    for d in sorted(p for p in data.iterdir() if p.is_dir()):
        sc = load_scene(d)
        gt = read_instance_image(d)
        classes = {r["id"]: r["class"] for r in sc.meta["instances"]}
        gts = {k: gt == k for k in classes}
        try:
            seg = segment_instances(sc.frame, full_resolution=False)
            levels = [seg] + ([segment_instances(sc.frame, full_resolution=False, clusters=seg.clusters,
                                                 colour_edge=piece_edge)] if piece_edge > 0 else [])
        except Exception:  # noqa: BLE001
            continue
        seen: set[bytes] = set()
        for level in levels:
            by_id = {i.id: i for i in level.instances}
            for cand in _candidates(level):
                m = np.logical_or.reduce([by_id[k].mask.data for k in cand])
                key = np.packbits(m).tobytes()
                if key in seen:
                    continue
                seen.add(key)
                pts = np.vstack([by_id[k].points_cam for k in cand])
                px = np.vstack([by_id[k].pixels for k in cand])
                if len(pts) < 10:
                    continue
                ious = {k: (m & g).sum() / max((m | g).sum(), 1) for k, g in gts.items()}
                k = max(ious, key=ious.get)
                label = classes[k] if ious[k] >= 0.5 else (NONE_CLASS if ious[k] < 0.25 else None)
                if label is None:
                    continue
                f = cloud_features(pts, level.table, sc.frame.color[px[:, 0], px[:, 1]] / 255.0)
                samples[label].append([round(float(v), 4) for v in f])
                n_pos += label != NONE_CLASS
                n_none += label == NONE_CLASS
    return n_pos, n_none


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, default=Path("/tmp/llm_handover_prior_train"))
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--instances", type=int, default=5)
    ap.add_argument("--poses", type=int, default=3)
    ap.add_argument("--clutter-data", type=Path, nargs="*",
                    default=[Path("/tmp/llm_handover_prior_clutter2000"), Path("/tmp/llm_handover_prior_clutter3000")])
    ap.add_argument("--clutter-seeds", type=int, nargs="*", default=[2000, 3000])
    ap.add_argument("--clutter-scenes", type=int, nargs="*", default=[80, 120])
    ap.add_argument("--colour-edge", type=float, default=0.045,
                    help="also the candidates of a segmentation with colour edges cut at this (0: instances only)")
    ap.add_argument("--none", action="store_true", help="add 'none' samples (candidates that are not one object)")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "src/llm_handover/perception/class_priors.json")
    a = ap.parse_args()
    from llm_handover.datasets.clutter import generate_clutter_dataset

    t0 = time.perf_counter()
    if not (a.data / "index.json").exists():
        generate_dataset(a.data, instances=a.instances, poses=a.poses, seed=a.seed)
    samples: dict[str, list[list[float]]] = {c: [] for c in (*CLASSES, NONE_CLASS)}
    skipped = _single_samples(a.data, samples)
    edge = a.colour_edge
    n_pos = n_none = 0
    for path, seed, n in zip(a.clutter_data, a.clutter_seeds, a.clutter_scenes):
        if not (path / "index.json").exists():
            generate_clutter_dataset(path, n, seed=seed)
        p, q = _clutter_samples(path, samples, edge)
        n_pos, n_none = n_pos + p, n_none + q
    cap = int(2 * np.mean([len(samples[c]) for c in CLASSES])) if a.none else 0
    if len(samples[NONE_CLASS]) > cap:
        keep = np.sort(np.random.default_rng(0).choice(len(samples[NONE_CLASS]), cap, replace=False))
        samples[NONE_CLASS] = [samples[NONE_CLASS][i] for i in keep]
    allf = np.array([f for v in samples.values() for f in v])
    clutter = ", ".join(f"--clutter --scenes {n} --seed {s}" for s, n in zip(a.clutter_seeds, a.clutter_scenes))
    out = {
        "classifier": "size-shape-trees",
        "features": list(FEATURE_NAMES),
        "fitted_on": f"llm-handover dataset generate --instances {a.instances} --poses {a.poses} --seed {a.seed}: "
                     f"depth segmenter clouds with mask IoU >= 0.5; dataset generate {clutter}: {n_pos} grounding "
                     f"candidates (instances and pieces) with IoU >= 0.5"
                     + (f", {len(samples[NONE_CLASS])} of {n_none} with IoU < 0.25 as '{NONE_CLASS}'" if a.none else ""),
        "n_skipped": skipped,
        "scale": [round(float(v), 4) for v in allf.std(axis=0)],
        "samples": {c: v for c, v in samples.items() if v},
    }
    a.out.write_text(json.dumps(out, indent=0))
    print(f"{len(allf)} samples ({skipped} skipped) in {time.perf_counter() - t0:.0f} s -> {a.out}")
    print({c: len(v) for c, v in samples.items()})
    print(subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip())


if __name__ == "__main__":
    main()
