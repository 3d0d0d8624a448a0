"""``llm-handover eval parts --data DIR --out DIR [--parts-backend a,b] [--segmenter depth]``.

The paper's part-segmentation table per class — detection rate, pixel F1, IoU (match rule in
:mod:`llm_handover.evaluation.metrics_parts` and docs/perception.md) — for any stage-(a) backend, side by
side, plus the object-segmentation IoU per class. ``evaluate_parts(..., post_steps={...})`` also scores a
post-step (part reasoning) applied after each backend, as "<backend>+<step>".
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from llm_handover.core.progress import progress as progress_bar
from llm_handover.errors import HandoverError, InputError
from llm_handover.evaluation.metrics_parts import IOU_THRESHOLD, SceneScore, TableRow, aggregate, score_scene

log = logging.getLogger(__name__)

KIND = "parts"
HELP = "part-segmentation table per class: detection rate, F1, IoU (stage-(a) backends side by side)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--parts-backend", default="geometric,gt-degraded", help="comma list of stage-(a) backends to compare")
    p.add_argument("--segmenter", default="depth", help="object segmenter used before the part stage (depth|gt|langsam)")
    p.add_argument("--classes", default=None, help="comma list of classes to evaluate (default: all in the dataset)")
    p.add_argument("--limit", type=int, default=None, help="evaluate at most this many scenes")
    p.add_argument("--iou-threshold", type=float, default=IOU_THRESHOLD, help="IoU for a part to count as detected")
    p.add_argument("--seed", type=int, default=0, help="seed of the gt-degraded corruptions")
    p.add_argument("--weights", type=Path, default=None,
                   help="the learned backend's exported parameters (.npz of scripts/train_part_segmenter.py; "
                        "default: the shipped data/part_net.npz)")
    from llm_handover.evaluation.parts_reasoning import add_arguments as add_reasoning_arguments

    add_reasoning_arguments(p)  # --reasoning {off,on,both}, --reasoner (part-reasoning helper)


def evaluate_parts(
    data: str | Path,
    out: str | Path | None,
    backends: Sequence[str] = ("geometric", "gt-degraded"),
    segmenter: str = "depth",
    classes: Sequence[str] | None = None,
    limit: int | None = None,
    iou_threshold: float = IOU_THRESHOLD,
    seed: int = 0,
    post_steps: Mapping[str, Any] | None = None,
    backend_cfg: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, Any]:
    """Run every backend (and backend + post step) on each scene; return and write the tables.

    ``post_steps``: name -> callable(frame, objseg, parts, object_name, part_names) -> parts, e.g. part
    reasoning; each is scored as "<backend>+<name>" next to the raw backend.
    """
    from llm_handover.io.scene import dataset_scene_dirs, load_scene
    from llm_handover.perception.object_segmentation import segment_object
    from llm_handover.perception.parts import PART_SEGMENTERS, make_part_segmenter, resolve_part_names

    for b in backends:
        PART_SEGMENTERS.get(b)  # UnknownNameError listing the known names
    segs = {b: make_part_segmenter(b, **dict((backend_cfg or {}).get(b, {}))) for b in backends}
    post_steps = dict(post_steps or {})
    dirs = dataset_scene_dirs(data)
    want = set(classes) if classes else None
    variants = [b for b in backends] + [f"{b}+{p}" for b in backends for p in post_steps]
    scores: dict[str, list[SceneScore]] = {v: [] for v in variants}
    obj_iou: dict[str, list[float]] = {}
    failures: list[dict[str, str]] = []
    times: dict[str, list[float]] = {v: [] for v in variants}
    n = 0
    for d in progress_bar(dirs, total=len(dirs), desc="eval parts", unit="scene"):
        scene = load_scene(d)
        cls = scene.object_name or "unknown"
        if want and cls not in want:
            continue
        if limit is not None and n >= limit:
            break
        n += 1
        if not scene.part_masks:
            raise InputError(f"scene {d} has no ground-truth parts/ folder; the parts eval needs labelled scenes")
        names = resolve_part_names(cls, scene.meta.get("parts"))
        gt = {k: m for k, m in scene.part_masks.items()}
        try:
            objseg = segment_object(scene.frame, cls, backend=segmenter, scene=scene)
        except HandoverError as e:
            failures.append({"scene": scene.name, "stage": "object", "error": f"{type(e).__name__}: {e}"})
            obj_iou.setdefault(cls, []).append(0.0)
            for v in variants:
                scores[v].append(score_scene([], gt, scene.name, cls, iou_threshold))
            continue
        if scene.object_mask is not None:
            obj_iou.setdefault(cls, []).append(objseg.mask.iou(scene.object_mask))
        for b, seg in segs.items():
            t = time.perf_counter()
            try:
                parts = seg.segment(scene.frame, objseg, cls, names, scene=scene, seed=seed)
            except HandoverError as e:
                failures.append({"scene": scene.name, "stage": b, "error": f"{type(e).__name__}: {e}"})
                parts = []
            times[b].append((time.perf_counter() - t) * 1e3)
            scores[b].append(score_scene(parts, gt, scene.name, cls, iou_threshold))
            for pname, step in post_steps.items():
                v = f"{b}+{pname}"
                t = time.perf_counter()
                post = list(step(scene.frame, objseg, list(parts), cls, names))
                times[v].append((time.perf_counter() - t) * 1e3)
                scores[v].append(score_scene(post, gt, scene.name, cls, iou_threshold))
    if n == 0:
        raise InputError(f"no scenes to evaluate in {data} (classes filter {sorted(want) if want else None})")
    tables = {v: aggregate(scores[v], iou_threshold) for v in variants}
    result = {
        "data": str(data),
        "n_scenes": n,
        "segmenter": segmenter,
        "iou_threshold": iou_threshold,
        "seed": seed,
        "variants": variants,
        "tables": {v: [r.to_dict() for r in rows] for v, rows in tables.items()},
        "object_iou": {
            **{c: round(float(np.mean(v)), 4) for c, v in sorted(obj_iou.items())},
            "all": round(float(np.mean([x for v in obj_iou.values() for x in v])), 4) if obj_iou else None,
        },
        "median_ms": {v: round(float(np.median(t)), 2) for v, t in times.items() if t},
        "failures": failures,
        "scenes": {v: [asdict(s) for s in scores[v]] for v in variants},
    }
    md = to_markdown(result, tables)
    result["markdown"] = md
    if out is not None:
        o = Path(out)
        o.mkdir(parents=True, exist_ok=True)
        (o / "parts.md").write_text(md)
        (o / "parts.json").write_text(json.dumps({k: v for k, v in result.items() if k != "markdown"}, indent=1))
        _plot(tables, o / "parts.png")
    return result


def to_markdown(result: Mapping[str, Any], tables: Mapping[str, list[TableRow]]) -> str:
    variants = list(tables)
    groups = [r.group for r in tables[variants[0]]]
    lines = [
        f"# Part segmentation, stage (a) — {result['n_scenes']} scenes, object segmenter `{result['segmenter']}`",
        "",
        (
            f"DR = detection rate (a GT part is detected when a mask carrying its name has IoU >= "
            f"{result['iou_threshold']}); F1, IoU pixel-wise per part (union of masks carrying the name); "
            "pDR / bIoU = name-agnostic proposal detection rate / best IoU with any mask."
        ),
        "",
    ]
    head = "| class | n |" + "".join(f" {v} DR | F1 | IoU | pDR | bIoU |" for v in variants)
    lines += [head, "|" + "---|" * (2 + 5 * len(variants))]
    for i, g in enumerate(groups):
        cells = [g, str(tables[variants[0]][i].n_parts)]
        for v in variants:
            r = tables[v][i]
            cells += [f"{r.detection_rate:.2f}", f"{r.f1:.2f}", f"{r.iou:.2f}", f"{r.proposal_dr:.2f}", f"{r.best_iou:.2f}"]
        lines.append("| " + " | ".join(cells) + " |")
    oi = result["object_iou"]
    lines += ["", f"Object segmentation (`{result['segmenter']}`) mask IoU per class:", "", "| class | IoU |", "|---|---|"]
    lines += [f"| {c} | {v:.3f} |" for c, v in oi.items() if v is not None]
    if result["failures"]:
        lines += ["", f"{len(result['failures'])} stage failures (see parts.json)."]
    return "\n".join(lines) + "\n"


def _plot(tables: Mapping[str, list[TableRow]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    variants = list(tables)
    groups = [r.group for r in tables[variants[0]]]
    x = np.arange(len(groups))
    w = 0.8 / len(variants)
    fig, ax = plt.subplots(figsize=(max(6, 0.7 * len(groups)), 3.5))
    for k, v in enumerate(variants):
        ax.bar(x + k * w, [r.iou for r in tables[v]], w, label=v)
    ax.set_xticks(x + 0.4 - w / 2, groups, rotation=45, ha="right")
    ax.set_ylabel("part IoU")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_cli(args: argparse.Namespace) -> int:
    backends = [b.strip() for b in str(getattr(args, "parts_backend", "geometric")).split(",") if b.strip()]
    classes = [c.strip() for c in args.classes.split(",")] if getattr(args, "classes", None) else None
    step = None
    if getattr(args, "reasoning", "off") != "off":  # with/without the 3D part reasoning (part-reasoning helper)
        from llm_handover.evaluation.parts_reasoning import ReasoningPostStep

        step = ReasoningPostStep(getattr(args, "reasoner", None))
    res = evaluate_parts(
        args.data,
        args.out,
        backends=backends,
        segmenter=getattr(args, "segmenter", "depth") or "depth",
        classes=classes,
        limit=getattr(args, "limit", None),
        iou_threshold=getattr(args, "iou_threshold", IOU_THRESHOLD),
        seed=getattr(args, "seed", 0),
        post_steps={"reasoning": step} if step is not None else None,
        backend_cfg={"learned": {"weights": str(args.weights)}} if getattr(args, "weights", None) else None,
    )
    import sys

    sys.stdout.write(res["markdown"])
    if step is not None:
        from llm_handover.evaluation.parts_reasoning import comparison_markdown, write_comparison

        cmp = step.comparison(res)
        write_comparison(cmp, args.out)
        sys.stdout.write("\n" + comparison_markdown(cmp) + "\n")
    return 0
