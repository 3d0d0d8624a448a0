"""Accuracy of a mug's perceived up axis (``handover.constraints.perceived_up_axis``): the angle between the
axis the pipeline plans the handover with and the true one, over every mug scene of the given data sets.

    python3 benchmarks/bench_container_axis.py --data DATASET [--data DATASET2 ...] [--limit-deg 45]

Runs the whole pipeline (offline default, task "drink") on each ``mug_*`` scene folder and compares its
``PipelineResult.up_axis_world`` with the true up axis (``meta.json``'s ``object2world`` applied to the class's
up axis). Prints one line per view (error, sign cue) and the summary: median error, and the views more
than ``--limit-deg`` off (an upside-down mug is ~180 deg off).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    from llm_handover.core.transforms import angle_between_deg
    from llm_handover.errors import HandoverError
    from llm_handover.evaluation.handover import up_axis_object
    from llm_handover.io.scene import load_scene
    from llm_handover.pipeline import PipelineConfig, run_pipeline

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, action="append", required=True)
    ap.add_argument("--limit-deg", type=float, default=45.0)
    a = ap.parse_args(argv)
    errors: list[float] = []
    missing = 0
    for data in a.data:
        for d in sorted(Path(data).glob("mug_*")):
            try:
                r = run_pipeline(load_scene(d), "drink", "mug", PipelineConfig(write_artifacts=False))
            except HandoverError as e:
                print(f"{data.name:14s} {d.name:10s} pipeline failed: {type(e).__name__}: {e}")
                missing += 1
                continue
            up = r.up_axis_world
            if up is None:
                print(f"{data.name:14s} {d.name:10s} no up axis")
                missing += 1
                continue
            o2w = np.asarray(json.loads((d / "meta.json").read_text())["object2world"], float)
            err = angle_between_deg(np.asarray(up, float), o2w[:3, :3] @ up_axis_object("mug"))
            cue = r.container_axis.sign_cue if r.container_axis is not None else ""
            errors.append(err)
            print(f"{data.name:14s} {d.name:10s} {err:6.1f} deg  {cue}", flush=True)
    if errors:
        e = np.asarray(errors)
        print(f"\n{len(e)} views: median {np.median(e):.1f} deg, {int((e > a.limit_deg).sum())} more than "
              f"{a.limit_deg:.0f} deg off; {missing} without an axis")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
