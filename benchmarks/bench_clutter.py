"""Instance segmentation and grounding on a cluttered set (``dataset generate --clutter``).

Per scene: every ground-truth instance with >= 200 visible pixels is matched to its best predicted
instance (mask IoU; full-resolution instances), and the pipeline's stage 2 (``perception.locate_target``)
is scored once per grounding classifier (``--classifiers``, side by side on the same scenes): right
object (target mask IoU >= 0.3), a typed error (ambiguous / not found), or another object. Scenes with a
second instance of the target's class are reported apart (the name alone cannot tell them apart: an
AmbiguousTargetError is the right answer there).

Each miss where the target is visible is put in one of three bins:

* ``segmentation`` -- no grounding candidate (an instance or a union of touching instances, the
  half-resolution segments grounding scores, of the variant's instance segmentation) overlaps the true target with IoU >= 0.5; sub-kinds
  ``merged`` (the instance holding most of the target also holds >= 30 % of another object),
  ``split`` (no instance holds half of it) or ``lost``;
* ``classification`` -- such a candidate exists but another one scored higher, or none scored enough;
* ``referring`` -- a same-class distractor and a referring phrase in the request ("the mug on the left",
  written by the generator from ground truth, read by ``reasoning.referring_from_task``), and not the target;
* ``ambiguity`` -- a same-class distractor, no phrase, and the other instance chosen (AmbiguousTargetError
  is the right answer there: ``right_or_ambiguous_without_phrase`` counts it).

The request is the one ``eval handover --every-scene`` makes: "Hand me the <noun phrase>, ...".

Per-instance accuracy: the argmax class of each classifier on every half-resolution instance that
matches a ground-truth instance with IoU >= 0.5. Medians of the times, and the load.

    PYTHONPATH=src python3 benchmarks/bench_clutter.py DATA_DIR [--limit N] [--classifiers a,b]
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import subprocess
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from llm_handover.core.catalog import CLASSES
from llm_handover.datasets.clutter import read_instance_image
from llm_handover.errors import HandoverError
from llm_handover.io.scene import dataset_scene_dirs, load_scene
from llm_handover.perception.grounding import GroundingConfig, _candidates, classify_cloud, locate_target
from llm_handover.perception.instances import segment_instances
from llm_handover.reasoning import referring_from_task


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def _segmentation_kind(seg, gt: np.ndarray, target: int = 1) -> str | None:
    """None when a grounding candidate of ``seg`` matches the target (IoU >= 0.5), else merged / split /
    lost (of ``seg``'s instances)."""
    g = gt == target
    by_id = {i.id: i for i in seg.instances}
    for cand in _candidates(seg):
        m = np.zeros_like(g)
        for k in cand:
            m |= by_id[k].mask.data
        if _iou(m, g) >= 0.5:
            return None
    best = max(seg.instances, key=lambda i: (i.mask.data & g).sum(), default=None)
    if best is None or (best.mask.data & g).sum() < 0.1 * g.sum():
        return "lost"
    m = best.mask.data
    for k in range(1, int(gt.max()) + 1):
        if k != target and (m & (gt == k)).sum() >= 0.3 * max((gt == k).sum(), 1):
            return "merged"
    return "split" if (m & g).sum() < 0.5 * g.sum() else "lost"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("data", type=Path)
    ap.add_argument("--limit", type=int, default=None)
    ap.add_argument("--classifiers", default=GroundingConfig().classifier,
                    help="comma-separated grounding classifiers to compare (perception.grounding.CLASSIFIERS), "
                         "each optionally NAME@PRIORS.json (the baseline's samples from that file) and/or "
                         "ending in /learned (the learned region merge), /learned:SAMPLES.json (the learned merge "
                         "fitted on those samples, benchmarks/fit_merge_model.py) or /rules, and then optionally "
                         "~coarse (no second look in finer segmentations: GroundingConfig.finer_merge_thresholds=()) and then "
                         "~anyclass (GroundingConfig.named_top_class=False)")
    ap.add_argument("--absent", action="store_true",
                    help="also ask each scene for a known class it does not hold (the right answer: ObjectNotFoundError)")
    ap.add_argument("--no-instance-iou", action="store_true", help="skip the full-resolution instance IoU")
    a = ap.parse_args()
    variants = [v.strip() for v in a.classifiers.split(",") if v.strip()]

    def config(v: str) -> GroundingConfig:
        merge, model = GroundingConfig().instance_merge, None
        finer = GroundingConfig().finer_merge_thresholds
        top = GroundingConfig().named_top_class
        if v.endswith("~anyclass"):  # any candidate whose posterior of the named class is high enough
            v, top = v[: -len("~anyclass")], False
        if v.endswith("~coarse"):  # no second look in finer segmentations
            v, finer = v[: -len("~coarse")], ()
        # ends in /rules, /learned or /learned:SAMPLES.json (the learned merge's samples file)
        found = re.search(r"/(rules|learned)(?::(.+))?$", v)
        if found:
            v, merge, model = v[: found.start()], found.group(1), found.group(2)
        name, _, priors = v.partition("@")
        return GroundingConfig(classifier=name, priors_path=priors or None, instance_merge=merge,
                               merge_model=model or None, finer_merge_thresholds=finer,
                               named_top_class=top)

    print(subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip())
    ious, t_seg = [], []
    t_ground: dict[str, list[float]] = defaultdict(list)
    t_merge: dict[str, list[float]] = defaultdict(list)
    outcome: dict[str, Counter] = defaultdict(Counter)
    bins: dict[str, Counter] = defaultdict(Counter)
    inst_acc: dict[str, list[int]] = defaultdict(list)
    seg_kinds: Counter = Counter()
    absent: dict[str, Counter] = defaultdict(Counter)
    n_scene = 0
    for d in dataset_scene_dirs(a.data)[: a.limit]:
        sc = load_scene(d)
        gt = read_instance_image(d)
        meta = sc.meta
        classes = {r["id"]: r["class"] for r in meta["instances"]}
        if not a.no_instance_iou:
            t0 = time.perf_counter()
            seg = segment_instances(sc.frame, full_resolution=True)
            t_seg.append(time.perf_counter() - t0)
            for k in range(1, int(gt.max()) + 1):
                g = gt == k
                if g.sum() >= 200:
                    ious.append(max([_iou(i.mask.data, g) for i in seg.instances] + [0.0]))
        half = segment_instances(sc.frame, full_resolution=False)
        kind_by_merge = {}
        for m, model in {(config(v).instance_merge, config(v).merge_model) for v in variants}:
            # as locate_target: the learned merge when the rules find more than one instance
            t0 = time.perf_counter()
            seg_m = half if m == "rules" or len(half) <= 1 else segment_instances(
                sc.frame, full_resolution=False, merge="learned", clusters=half.clusters, merge_model=model)
            if seg_m is not half:  # the learned merge's time on a scene the rules find several objects in
                t_merge[f"{m}{':' + model if model else ''}"].append(time.perf_counter() - t0)
            kind_by_merge[(m, model)] = _segmentation_kind(seg_m, gt)
        twin = sum(r["class"] == meta["object"] for r in meta["instances"]) > 1
        ref = meta.get("referring") or {}
        # the request a person makes (as eval handover --every-scene): the referring phrase when the scene has one
        task = f"Hand me the {ref.get('noun_phrase') if ref.get('kind') else meta['object']}, I need to use it."
        referring = referring_from_task(task, meta["object"])
        group = "distinct" if not twin else ("twin, phrase" if referring else "twin, no phrase")
        visible = meta["instances"][0]["visible_fraction"] >= 0.5
        if visible:
            for (m, model), k in kind_by_merge.items():
                seg_kinds[f"{m}{':' + model if model else ''}: {k or 'target found'}"] += 1
        for inst in half.instances:
            ids, cnt = np.unique(gt[inst.mask.data], return_counts=True)
            cnt, ids = cnt[ids > 0], ids[ids > 0]
            if not len(ids) or _iou(inst.mask.data, gt == ids[np.argmax(cnt)]) < 0.5 or len(inst.points_cam) < 10:
                continue
            truth = classes[int(ids[np.argmax(cnt)])]
            col = sc.frame.color[inst.pixels[:, 0], inst.pixels[:, 1]] / 255.0
            for v in variants:
                post, _, _ = classify_cloud(inst.points_cam, half.table, config(v), colors=col)
                inst_acc[v].append(int(max(post, key=post.get) == truth))
        for v in variants:
            t0 = time.perf_counter()
            try:
                objseg, g = locate_target(sc.frame, meta["object"], config=config(v), referring=referring)
                res = "right" if _iou(objseg.mask.data, sc.object_mask.data) >= 0.3 else "wrong"
            except HandoverError as e:
                res = type(e).__name__
            t_ground[v].append(time.perf_counter() - t0)
            outcome[v][(group, res, "visible" if visible else "hidden")] += 1
            # the right answer: the target, or with two of the class and no phrase the ambiguity error
            ok = res == "right" or (group == "twin, no phrase" and res == "AmbiguousTargetError")
            kind = kind_by_merge[(config(v).instance_merge, config(v).merge_model)]
            if visible and not ok:
                b = ("segmentation:" + kind if kind else
                     {"distinct": "classification", "twin, phrase": "referring"}.get(group, "ambiguity"))
                bins[v][f"{b} ({res})"] += 1
            log_line = f"{d.name}: {v} [{group}{': ' + referring.text if referring else ''}] -> {res}" + (
                f" [{kind}]" if kind else "")
            print(log_line, flush=True)
        if a.absent:  # a class not on this table, chosen by the scene's index (deterministic)
            present = {r["class"] for r in meta["instances"]}
            missing = [c for c in CLASSES if c not in present]
            name = missing[n_scene % len(missing)]
            for v in variants:
                try:
                    _, g = locate_target(sc.frame, name, config=config(v))
                    res = "an object taken: " + g.method.split(":")[0]
                except HandoverError as e:
                    res = type(e).__name__
                absent[v][res] += 1
                print(f"{d.name}: {v} [absent {name}] -> {res}", flush=True)
        n_scene += 1
    ious = np.array(ious)
    report = {"scenes": len(dataset_scene_dirs(a.data)[: a.limit]),
              "target_visible_segmentation": dict(seg_kinds)}
    if len(ious):
        report.update({"gt_instances": len(ious), "instance_iou_ge_0.5": int((ious >= 0.5).sum()),
                       "instance_iou_median": round(float(np.median(ious)), 3),
                       "segment_instances_s_median": round(statistics.median(t_seg), 3)})
    report["learned_merge_s_median"] = {k: round(statistics.median(ts), 3) for k, ts in t_merge.items()}
    for v in variants:
        vis = {k: n for k, n in outcome[v].items() if k[2] == "visible"}
        right = sum(n for k, n in vis.items() if k[1] == "right")
        amb_ok = sum(n for k, n in vis.items() if k[0] == "twin, no phrase" and k[1] == "AmbiguousTargetError")
        report[v] = {
            "right_target_visible": f"{right}/{sum(vis.values())}",
            "right_or_ambiguous_without_phrase_target_visible": f"{right + amb_ok}/{sum(vis.values())}",
            "instance_accuracy": f"{sum(inst_acc[v])}/{len(inst_acc[v])}",
            "grounding": {f"{k[0]}: {k[1]} ({k[2]})": n for k, n in sorted(outcome[v].items())},
            "misses_target_visible": dict(sorted(bins[v].items())),
            "locate_target_s_median": round(statistics.median(t_ground[v]), 3),
        }
        if a.absent:
            report[v]["absent_class"] = dict(sorted(absent[v].items()))
    print(json.dumps(report, indent=1))
    print(subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip())


if __name__ == "__main__":
    main()
