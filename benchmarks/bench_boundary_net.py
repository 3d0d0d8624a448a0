"""The boundary net's time per scene and its held-out edge precision / recall, nets side by side.

    PYTHONPATH=src python3 benchmarks/bench_boundary_net.py DATA_DIR [--limit N] [--nets A.npz,B.npz]

Per scene of DATA_DIR (a cluttered set, ``dataset generate --clutter``): the depth segmenter's step 1,
then :func:`~llm_handover.perception.boundary_net.boundary_map` with each net in turn (the packaged one
first, named ``packaged``), after one warm-up scene (neither timed nor scored): its time, and each net's per-pixel precision / recall of
the object-object band (``boundary_targets`` of ``instances.png``) at 0.5 and 0.8, over the pixels of
objects above the table (the training loss's pixels). Medians of the times, and the load.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import time
from pathlib import Path

import numpy as np

from llm_handover.datasets.clutter import read_instance_image
from llm_handover.io.scene import dataset_scene_dirs, load_scene
from llm_handover.perception.boundary_net import (
    BoundaryNet,
    boundary_map,
    boundary_targets,
    load_boundary_net,
)
from llm_handover.perception.object_segmentation import DepthSegmenter


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data", type=Path)
    ap.add_argument("--limit", type=int, default=20, help="scenes measured (after the warm-up scene)")
    ap.add_argument("--nets", default="", help="comma-separated .npz files to compare with the packaged net")
    a = ap.parse_args()
    nets = {"packaged": load_boundary_net()} | {Path(p).name: BoundaryNet.load(p) for p in a.nets.split(",") if p}
    print(subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip())
    times: dict[str, list[float]] = {k: [] for k in nets}
    counts = {k: {t: [0, 0, 0] for t in (0.5, 0.8)} for k in nets}  # tp, fp, fn
    for i, d in enumerate(dataset_scene_dirs(a.data)[: a.limit + 1]):
        sc = load_scene(d)
        cl = DepthSegmenter().clusters(sc.frame)
        gt = read_instance_image(d)
        above = cl.labels > 0
        g = gt[:: cl.stride, :: cl.stride][: above.shape[0], : above.shape[1]]
        y, m = boundary_targets(g, above)
        t_, w = y[0].astype(bool), m[0].astype(bool)
        for k, net in nets.items():
            t0 = time.perf_counter()
            p = boundary_map(sc.frame, cl, net)
            if not i:  # the first scene warms up: neither timed nor scored
                continue
            times[k].append(time.perf_counter() - t0)
            for thr, c in counts[k].items():
                q = p >= thr
                c[0] += int((q & t_ & w).sum())
                c[1] += int((q & ~t_ & w).sum())
                c[2] += int((~q & t_ & w).sum())
    print("| net | weights | boundary_map median ms | P / R at 0.5 | P / R at 0.8 |")
    print("|---|---|---|---|---|")
    for k, net in nets.items():
        n_w = sum(int(np.prod(w.shape)) + int(np.prod(b.shape)) for w, b, _ in net.layers)
        pr = " | ".join(f"{c[0] / max(c[0] + c[1], 1):.3f} / {c[0] / max(c[0] + c[2], 1):.3f}" for c in counts[k].values())
        print(f"| {k} | {n_w} | {1e3 * statistics.median(times[k]):.0f} | {pr} |")
    print(subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip())


if __name__ == "__main__":
    main()
