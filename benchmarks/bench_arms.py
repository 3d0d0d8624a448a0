"""Accuracy of the two-armed fork cue (``part_reasoning.arms``): how much of the true handles the pipeline
labels as handles, and how much of the other parts it wrongly calls handles, with the cue off and on.

    python3 benchmarks/bench_arms.py --data DATASET [--data DATASET2 ...] [--classes plier,scissor]

Runs the whole pipeline (offline default) on every scene folder of those classes, with the task of the
hardware table, once with ``two_armed_fork=False`` and once with it on. Each perceived part point is
labelled by its nearest ground-truth surface point (``gt_points.npz``). Prints per class the mean recall
(true handle points labelled handles / true handle points) and the mean share of the other parts'
points labelled handles (false positives), with the worst view.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def handles_scores(part_points_cam: dict, gt_world: np.ndarray, gt_names: np.ndarray, cam2world: np.ndarray,
                   human: str = "handles") -> tuple[float, float]:
    """(recall of the true ``human`` points, share of the other parts' points labelled ``human``)."""
    from scipy.spatial import cKDTree

    from llm_handover.core.transforms import transform_points

    tree = cKDTree(gt_world)
    tp = n_true = fp = n_other = 0
    for name, pts in part_points_cam.items():
        if not len(pts):
            continue
        _, i = tree.query(transform_points(cam2world, np.asarray(pts, float)))
        true_h = gt_names[i] == human
        n_true += int(true_h.sum())
        n_other += int((~true_h).sum())
        if name == human:
            tp += int(true_h.sum())
            fp += int((~true_h).sum())
    return tp / max(n_true, 1), fp / max(n_other, 1)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, action="append", required=True, help="dataset folder (repeatable)")
    ap.add_argument("--classes", default="plier,scissor")
    args = ap.parse_args()

    from llm_handover.evaluation.handover import hardware_pairs, task_text
    from llm_handover.io.scene import dataset_scene_dirs, load_scene
    from llm_handover.pipeline import PipelineConfig, run_pipeline

    classes = [c.replace("_", " ") for c in args.classes.split(",")]
    pairs = {p.object: p for p in hardware_pairs()}
    rows: dict[str, list[tuple[str, tuple[float, float], tuple[float, float]]]] = {c: [] for c in classes}
    for data in args.data:
        for d in dataset_scene_dirs(data):
            meta = json.loads((d / "meta.json").read_text())
            cls = meta.get("object")
            if cls not in classes:
                continue
            gt = np.load(d / "gt_points.npz")
            names = np.asarray(gt["label_names"])[gt["labels"]]
            scene = load_scene(d)
            c2w = np.asarray(scene.frame.cam2world, float)
            out = []
            for on in (False, True):
                r = run_pipeline(scene, task_text(pairs[cls]), cls,
                                 PipelineConfig(two_armed_fork=on, write_artifacts=False))
                out.append(handles_scores(r.part_points_cam, gt["points_world"], names, c2w))
            rows[cls].append((f"{data.name}/{d.name}", out[0], out[1]))
            print(f"{data.name}/{d.name}: recall {out[0][0]:.3f} -> {out[1][0]:.3f}, "
                  f"others as handles {out[0][1]:.1%} -> {out[1][1]:.1%}", flush=True)
    print("\n| class | views | handles recall, cue off | cue on | others labelled handles, off | on (worst view) |")
    print("|---|---|---|---|---|---|")
    for cls, rs in rows.items():
        if not rs:
            continue
        worst = max(rs, key=lambda r: r[2][1])
        print(f"| {cls} | {len(rs)} | {np.mean([r[1][0] for r in rs]):.2f} | {np.mean([r[2][0] for r in rs]):.2f} | "
              f"{np.mean([r[1][1] for r in rs]):.1%} | {np.mean([r[2][1] for r in rs]):.1%} "
              f"({worst[2][1]:.0%}, {worst[0]}) |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
