"""Samples of the learned region merge (``perception/merge_pairs.json``, ``InstanceConfig.merge = "learned"``).

For every scene of the given sets (cluttered sets with ``instances.png``; single-object sets, whose
object mask is the one instance): the over-segmentation the learned merge starts from (depth steps and
colour edges at ``learned_colour_edge``, half resolution), every pair of segments that meet
(``perception.instances._segment_pairs``), their :data:`~llm_handover.perception.instances.PAIR_FEATURES`,
and the label: 1 when both segments' majority ground-truth instance is the same, else 0. Use sets of
seeds that no evaluation uses (generated for training: clutter seeds 2000 / 3000, single seed 1000).

    PYTHONPATH=src python3 benchmarks/fit_merge_model.py DIR [DIR ...] [--single-limit N] [--out FILE]

The packaged samples (8748 pairs; 167 s at load ~9 on 2 cores):

    llm-handover dataset generate --clutter --scenes 80 --seed 2000 --out data/c2000    # and 120 of 3000, 6000
    llm-handover dataset generate --instances 5 --poses 3 --seed 1000 --out data/s1000
    PYTHONPATH=src python3 benchmarks/fit_merge_model.py data/c2000 data/c3000 data/c6000 data/s1000 --single-limit 90

Prints the sample counts, 5-fold cross-validated accuracy and the run time.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import time
from pathlib import Path

import numpy as np

from llm_handover.datasets.clutter import read_instance_image
from llm_handover.io.scene import dataset_scene_dirs, load_scene
from llm_handover.perception.instances import (
    PAIR_FEATURES,
    InstanceConfig,
    _segment_clouds,
    _segment_pairs,
    _segments,
    pair_features,
)
from llm_handover.perception.object_segmentation import DepthSegmenter


def scene_samples(d: Path, cfg: InstanceConfig) -> tuple[list, list]:
    sc = load_scene(d)
    gt = read_instance_image(d)
    if gt is None:
        gt = sc.object_mask.data.astype(np.int32)
    cl = DepthSegmenter().clusters(sc.frame)
    seg, n = _segments(sc.frame, cl, InstanceConfig(colour_edge=cfg.learned_colour_edge))
    if n < 2:
        return [], []
    st = cl.stride
    g = gt[::st, ::st][: seg.shape[0], : seg.shape[1]]
    major = {}
    for k in range(1, n + 1):
        ids, cnt = np.unique(g[seg == k], return_counts=True)
        major[k] = int(ids[np.argmax(cnt)])
    direct, pairs = _segment_pairs(sc.frame, cl, seg, cfg)
    feats = pair_features(sc.frame, cl, seg, n, pairs, direct, _segment_clouds(sc.frame, cl, seg))
    X = [feats[p].round(5).tolist() for p in sorted(feats)]
    y = [int(major[a] == major[b]) for a, b in sorted(feats)]
    return X, y


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("data", nargs="+", type=Path)
    ap.add_argument("--single-limit", type=int, default=60, help="at most this many scenes of a single-object set")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "src/llm_handover/perception/merge_pairs.json")
    a = ap.parse_args()
    print(subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip())
    t0 = time.perf_counter()
    cfg = InstanceConfig(merge="learned")
    X, y, sources = [], [], []
    for root in a.data:
        dirs = dataset_scene_dirs(root)
        if not (dirs and (dirs[0] / "instances.png").exists()):
            dirs = dirs[: a.single_limit]
        for d in dirs:
            xs, ys = scene_samples(d, cfg)
            X += xs
            y += ys
        idx = json.loads((root / "index.json").read_text()) if (root / "index.json").exists() else {}
        sources.append({"set": root.name, "seed": idx.get("seed"), "scenes": len(dirs)})
        print(f"{root}: {len(dirs)} scenes, {len(X)} pairs so far", flush=True)
    from sklearn.ensemble import ExtraTreesClassifier
    from sklearn.model_selection import cross_val_score

    Xa, ya = np.asarray(X), np.asarray(y)
    cv = cross_val_score(ExtraTreesClassifier(n_estimators=200, min_samples_leaf=2, random_state=0, n_jobs=1),
                         Xa, ya, cv=5)
    a.out.write_text(json.dumps({"features": list(PAIR_FEATURES), "X": X, "y": y, "sources": sources,
                                 "colour_edge": cfg.learned_colour_edge,
                                 "cv_accuracy": round(float(cv.mean()), 4)}, separators=(",", ":")))
    print(f"{len(y)} pairs ({sum(y)} same object), 5-fold CV accuracy {cv.mean():.3f}; majority-class "
          f"{max(np.mean(ya), 1 - np.mean(ya)):.3f}; {time.perf_counter() - t0:.0f} s; wrote {a.out}")
    print(subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip())


if __name__ == "__main__":
    main()
