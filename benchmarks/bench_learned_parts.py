"""Inference time of the learned part segmenter, side by side with the geometric one.

    python3 benchmarks/bench_learned_parts.py --data /tmp/pq_test --scenes 36 --repeats 3

Per scene (object from the ground-truth mask, so only the part stage is timed): the network forward pass
on the sampled points (``predict_parts``), the whole ``learned`` backend (sampling, forward, labels to
every point and pixel, masks) and the ``geometric`` backend. Medians and p90 in ms, and the machine load.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default="", help="dataset folder; default: 24 scenes made in memory (seed 0)")
    ap.add_argument("--scenes", type=int, default=36)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--real-captures", default="", help="also report class and part shares on real captures "
                    "(e.g. ../shared/ext/real_rgbd; object from the capture's mask, else the depth segmenter)")
    args = ap.parse_args(argv)

    from llm_handover.core.catalog import CLASS_PARTS
    from llm_handover.perception.geometric_parts import GeometricPartSegmenter
    from llm_handover.perception.learned_parts import LearnedPartSegmenter, _one_blas_thread
    from llm_handover.perception.object_segmentation import object_from_mask
    from llm_handover.perception.part_net import predict_parts

    items = []
    if args.data:
        from llm_handover.io.scene import dataset_scene_dirs, load_scene

        for d in dataset_scene_dirs(args.data)[: args.scenes]:
            sc = load_scene(d)
            items.append((sc.frame, sc.object_mask, sc.meta["object"]))
    else:
        from llm_handover.datasets import make_scene

        for i, cls in enumerate(list(CLASS_PARTS) * 2):
            gs = make_scene(cls, instance=i // 12, pose=0, seed=0)
            items.append((gs.scene.frame, gs.scene.object_mask, cls))
    learned, geo = LearnedPartSegmenter(), GeometricPartSegmenter()
    t_net, t_learned, t_geo, npts = [], [], [], []
    c_net, c_learned, c_geo = [], [], []
    for frame, mask, cls in items:
        objseg = object_from_mask(frame, mask)
        names = list(CLASS_PARTS[cls])
        npts.append(len(objseg.points_cam))
        for _ in range(args.repeats):
            with _one_blas_thread():
                t, c = time.perf_counter(), time.process_time()
                predict_parts(learned.net, objseg.points_cam, objseg.normals_cam, objseg.table.normal, objseg.table.offset, cls,
                              dense=learned.dense)
                t_net.append(time.perf_counter() - t)
                c_net.append(time.process_time() - c)
            t, c = time.perf_counter(), time.process_time()
            learned.segment(frame, objseg, cls, names)
            t_learned.append(time.perf_counter() - t)
            c_learned.append(time.process_time() - c)
            t, c = time.perf_counter(), time.process_time()
            geo.segment(frame, objseg, cls, names)
            t_geo.append(time.perf_counter() - t)
            c_geo.append(time.process_time() - c)
    ms = lambda v: f"{1000 * np.median(v):.1f} ms (p90 {1000 * np.percentile(v, 90):.1f})"
    print(f"{len(items)} objects x {args.repeats}, median {int(np.median(npts))} object points; arch {learned.net.arch}, "
          f"{learned.net.n_points} sampled points")
    print("wall time, then CPU time of this process (the wall time grows with the machine's load):")
    print(f"predict_parts (sample + forward + labels to all points): {ms(t_net)}; CPU {ms(c_net)}")
    print(f"learned backend (+ masks):                             {ms(t_learned)}; CPU {ms(c_learned)}")
    print(f"geometric backend:                                     {ms(t_geo)}; CPU {ms(c_geo)}")
    print(f"load average {tuple(round(x, 2) for x in os.getloadavg())} on {os.cpu_count()} cores")
    if args.real_captures:
        real_captures(args.real_captures, learned)
    return 0


def real_captures(root: str, learned) -> None:
    """Per capture: the shape head's class and confidence, and the learned part masks' pixel shares."""
    from pathlib import Path

    from llm_handover.io.scene import load_scene
    from llm_handover.perception.object_segmentation import object_from_mask, segment_object
    from llm_handover.perception.part_net import classify_object

    names = {"mug": "mug", "pan": "pan", "spat": "spatula"}
    for d in sorted(Path(root).iterdir()):
        if not (d / "depth.png").exists():
            continue
        sc = load_scene(d)
        obj = names.get(d.name.split("_")[0], d.name)
        try:
            objseg = object_from_mask(sc.frame, sc.object_mask) if sc.object_mask is not None else segment_object(sc.frame)
        except Exception as e:  # noqa: BLE001 - report and go on
            print(f"{d.name}: no object ({type(e).__name__}: {e})")
            continue
        cls, conf, _ = classify_object(objseg.points_cam, objseg.normals_cam, objseg.table.normal, objseg.table.offset,
                                       net=learned.net)
        line = f"{d.name} ({obj}, mask {'given' if sc.object_mask is not None else 'depth'}): shape head {cls} {conf:.2f}"
        from llm_handover.core.catalog import CLASS_PARTS

        if obj in CLASS_PARTS:
            parts = learned.segment(sc.frame, objseg, obj, list(CLASS_PARTS[obj]))
            area = objseg.mask.data.sum()
            line += "; parts " + ", ".join(f"{p.name} {p.mask.data.sum() / area:.0%} (score {p.score:.2f})" for p in parts)
            if "fallback" in learned.last_info:
                line += f"; fallback: {learned.last_info['fallback']}"
        print(line)


if __name__ == "__main__":
    raise SystemExit(main())
