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
    NET_FEATURES,
    NONE_CLASS,
    GroundingConfig,
    _candidates,
    _net_posterior,
    cloud_features,
)
from llm_handover.perception.object_segmentation import segment_object


def _row(pts: np.ndarray, table, colors, net: bool) -> list[float]:
    """One sample: the features of ``FEATURE_NAMES`` and with ``net`` the shape head's posteriors."""
    f = list(cloud_features(pts, table, colors))
    if net:
        post = _net_posterior(pts, table)
        if post is None:
            raise SystemExit("--net needs the packaged part network (src/llm_handover/data/part_net.npz)")
        f += [post[c.removeprefix("net_")] for c in NET_FEATURES]
    return [round(float(v), 4) for v in f]


def _single_samples(data: Path, samples: dict[str, list], net: bool = False) -> int:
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
        samples[cls].append(_row(seg.points_cam, seg.table, seg.colors, net))
    return skipped


def _levels(frame, piece_edge: float, grounding: bool) -> list:
    """The segmentations whose candidates are samples: the rules' instances and the colour-edge pieces
    (``piece_edge``), or with ``grounding`` those grounding scores (``locate_target``): the rules, the
    learned merge at its default threshold and at each finer level (``GroundingConfig``)."""
    from llm_handover.perception.instances import segment_instances

    seg = segment_instances(frame, full_resolution=False)
    if grounding:
        cfg = GroundingConfig()
        return [seg] + [segment_instances(frame, full_resolution=False, clusters=seg.clusters, merge="learned",
                                          merge_model=cfg.merge_model, merge_threshold=t)
                        for t in (0.5, *cfg.finer_merge_thresholds)]
    return [seg] + ([segment_instances(frame, full_resolution=False, clusters=seg.clusters, colour_edge=piece_edge)]
                    if piece_edge > 0 else [])


def _clutter_samples(data: Path, samples: dict[str, list], piece_edge: float, grounding: bool = False,
                     net: bool = False) -> tuple[int, int]:
    from llm_handover.datasets.clutter import read_instance_image

    n_pos = n_none = 0
    for d in sorted(p for p in data.iterdir() if p.is_dir()):
        sc = load_scene(d)
        gt = read_instance_image(d)
        classes = {r["id"]: r["class"] for r in sc.meta["instances"]}
        gts = {k: gt == k for k in classes}
        try:
            levels = _levels(sc.frame, piece_edge, grounding)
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
                samples[label].append(_row(pts, level.table, sc.frame.color[px[:, 0], px[:, 1]] / 255.0, net))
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
    ap.add_argument("--grounding-levels", action="store_true",
                    help="candidates of the segmentations grounding scores (the learned merge at its default and "
                         "finer thresholds) instead of the rules' instances and colour-edge pieces")
    ap.add_argument("--net", action="store_true",
                    help="also the learned shape head's 12 posteriors per sample (for the shape-net-trees classifier)")
    ap.add_argument("--none", action="store_true", help="add 'none' samples (candidates that are not one object)")
    ap.add_argument("--also", type=Path, nargs="*", default=[],
                    help="samples files of other runs (the same features) to add: one run per core")
    ap.add_argument("--single", action=argparse.BooleanOptionalAction, default=True,
                    help="the single-object set's samples (--no-single: only the cluttered sets)")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "src/llm_handover/perception/class_priors.json")
    a = ap.parse_args()
    from llm_handover.datasets.clutter import generate_clutter_dataset

    t0 = time.perf_counter()
    samples: dict[str, list[list[float]]] = {c: [] for c in (*CLASSES, NONE_CLASS)}
    skipped = 0
    if a.single:
        if not (a.data / "index.json").exists():
            generate_dataset(a.data, instances=a.instances, poses=a.poses, seed=a.seed)
        skipped = _single_samples(a.data, samples, a.net)
    edge = a.colour_edge
    n_pos = n_none = 0
    for path, seed, n in zip(a.clutter_data, a.clutter_seeds, a.clutter_scenes):
        if not (path / "index.json").exists():
            generate_clutter_dataset(path, n, seed=seed)
        p, q = _clutter_samples(path, samples, edge, a.grounding_levels, a.net)
        n_pos, n_none = n_pos + p, n_none + q
    for other in a.also:
        for c, rows in json.loads(other.read_text())["samples"].items():
            samples[c] += rows
    cap = int(2 * np.mean([len(samples[c]) for c in CLASSES])) if a.none else 0
    if len(samples[NONE_CLASS]) > cap:
        keep = np.sort(np.random.default_rng(0).choice(len(samples[NONE_CLASS]), cap, replace=False))
        samples[NONE_CLASS] = [samples[NONE_CLASS][i] for i in keep]
    allf = np.array([f for v in samples.values() for f in v])
    levels = "of the grounding levels" if a.grounding_levels else "instances and pieces"
    parts = [f"llm-handover dataset generate --instances {a.instances} --poses {a.poses} --seed {a.seed}: depth "
             "segmenter clouds with mask IoU >= 0.5"] if a.single else []
    if a.clutter_seeds:
        parts.append("dataset generate " + ", ".join(f"--clutter --scenes {n} --seed {s}" for s, n in
                                                     zip(a.clutter_seeds, a.clutter_scenes))
                     + f": {n_pos} grounding candidates ({levels}) with IoU >= 0.5"
                     + (f", {len(samples[NONE_CLASS])} of {n_none} with IoU < 0.25 as '{NONE_CLASS}'" if a.none else ""))
    parts += [json.loads(other.read_text())["fitted_on"] for other in a.also]
    out = {
        "classifier": "size-shape-trees",
        "features": list(FEATURE_NAMES) + (list(NET_FEATURES) if a.net else []),
        "fitted_on": "; ".join(parts),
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
