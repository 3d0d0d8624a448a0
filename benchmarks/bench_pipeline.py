"""End-to-end ``run_pipeline`` timing with the offline default: median per scene, stage breakdown, peak RSS.

    python benchmarks/bench_pipeline.py --data /tmp/lh_dataset --n 24 [--selector llm,heuristic] [--refine on,off]

Runs every variant on the same scenes in one process (the machine is shared and noisy), reports the
median and p90 of the total and of each stage, the median LLM calls and the peak resident memory.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import time
from pathlib import Path

from llm_handover.io import dataset_scene_dirs, load_scene
from llm_handover.llm import make_reasoner
from llm_handover.pipeline import PipelineConfig, run_pipeline

TASKS = {
    "hammer": "hand me the hammer, I want to hit a nail", "knife": "hand me the knife, I need to cut bread",
    "mug": "hand me the mug, I want to drink", "screwdriver": "hand me the screwdriver, I need to screw",
    "pan": "hand me the pan, I want to cook", "spoon": "hand me the spoon, I want to stir",
    "scissor": "hand me the scissors, I need to cut paper", "plier": "hand me the pliers, I need to pinch a wire",
    "stapler": "hand me the stapler, I need to staple", "bottle": "hand me the bottle, I want to pour",
    "spraying bottle": "hand me the spray bottle, I need to spray", "toothbrush": "hand me the toothbrush, I want to brush my teeth",
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--n", type=int, default=24, help="scenes (spread over the dataset)")
    ap.add_argument("--selector", default="llm")
    ap.add_argument("--refine", default="on", help="clearance refinement + hidden side: on, off or on,off (side by side)")
    ap.add_argument("--out", type=Path, default=None, help="write the JSON summary here")
    args = ap.parse_args()
    dirs = dataset_scene_dirs(args.data)
    step = max(1, len(dirs) // args.n)
    scenes = [load_scene(d) for d in dirs[::step][: args.n]]
    reasoner = make_reasoner(None)
    summary = {"load_avg": os.getloadavg(), "cpus": os.cpu_count(), "n_scenes": len(scenes), "variants": {}}
    variants = [(sel, ref) for sel in args.selector.split(",") for ref in args.refine.split(",")]
    for selector, refine in variants:
        cfg = PipelineConfig(selector=selector, write_artifacts=False) if refine == "on" else \
            PipelineConfig(selector=selector, write_artifacts=False, clearance_target_m=0.0, hidden_side=False)
        totals, stages, calls, fails = [], {}, [], 0
        for s in scenes:
            obj = s.meta["object"]
            t0 = time.perf_counter()
            try:
                r = run_pipeline(s, TASKS[obj], obj, cfg, reasoner=reasoner)
            except Exception as e:  # noqa: BLE001 - a benchmark reports failures, it does not stop
                fails += 1
                print(f"  {s.name}: {type(e).__name__}: {e}")
                continue
            totals.append((time.perf_counter() - t0) * 1e3)
            calls.append(r.llm_calls)
            for k, v in r.timings_ms.items():
                stages.setdefault(k, []).append(v)
        q = lambda xs: {"median": round(statistics.median(xs), 1), "p90": round(sorted(xs)[int(0.9 * (len(xs) - 1))], 1)}  # noqa: E731
        summary["variants"][selector if len(variants) == 1 else f"{selector}/refine-{refine}"] = {
            "total_ms": q(totals) if totals else None,
            "stages_ms": {k: q(v) for k, v in stages.items()},
            "llm_calls_median": statistics.median(calls) if calls else None,
            "failures": fails,
        }
    summary["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    summary["load_avg_end"] = os.getloadavg()
    print(json.dumps(summary, indent=1))
    if args.out:
        args.out.write_text(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
