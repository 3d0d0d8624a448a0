"""The clear-side re-sampling (pipeline.run._clear_side_resample) on data sets: where it fires and what
it changes, with and without it, side by side.

Pass 1 runs the pipeline alone on every handover case of the hardware table (``eval handover``'s
cases) and notes the cases where the re-sampling replaced the diverse candidates; pass 2 executes only
those in simulation, with the re-sampling and without it (every other case runs identically either
way, so the HSR difference over the whole set is the difference over these). Also prints the median
``grasp_selection`` time of the changed cases with and without it, and the machine load.

    python3 benchmarks/bench_clear_resample.py DATA [DATA ...] [--parts-backend learned|gt|geometric] [--pairs knife,toothbrush]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data", nargs="+", help="data sets (dataset generate folders)")
    ap.add_argument("--parts-backend", default="learned")
    ap.add_argument("--pairs", default=None, help="only these pairs (eval handover --pairs syntax)")
    args = ap.parse_args(argv)

    import llm_handover.pipeline.run as run_mod
    from llm_handover.evaluation import handover as H
    from llm_handover.errors import HandoverError
    from llm_handover.io.scene import load_scene
    from llm_handover.pipeline import PipelineConfig, run_pipeline
    from llm_handover.simulation import PandaKinematics, SimulationConfig

    with_it = run_mod._clear_side_resample
    state = {"changed": False}

    def spy(pool, diverse, refined, *a, **k):
        d2, r2 = with_it(pool, diverse, refined, *a, **k)
        state["changed"] = state["changed"] or d2 is not diverse
        return d2, r2

    def without(pool, diverse, refined, *a, **k):
        return diverse, refined

    print(f"load {tuple(round(x, 2) for x in os.getloadavg())}", flush=True)
    t0 = time.perf_counter()
    changed, n_cases = [], 0
    for data in args.data:
        for case in H.build_cases(H.select_pairs(args.pairs), 5, Path(data), 0):
            run_mod._clear_side_resample, state["changed"] = spy, False
            loaded = case.load()
            scene = loaded.scene if hasattr(loaded, "scene") else load_scene(loaded)
            n_cases += 1
            try:
                run_pipeline(scene, H.task_text(case.pair, scene.meta), case.pair.object,
                             PipelineConfig(seed=0, write_artifacts=False, parts_backend=args.parts_backend))
            except HandoverError:
                pass
            if state["changed"]:
                changed.append((data, case))
    print(f"pass 1: re-sampling changed the candidates of {len(changed)} of {n_cases} cases "
          f"({time.perf_counter() - t0:.0f} s)", flush=True)
    cfg = SimulationConfig()
    wins = losses = 0
    ms = {"with": [], "without": []}
    print("| set | scene | task | with | without | grasp_selection ms with / without |\n|---|---|---|---|---|---|")
    with PandaKinematics(cfg) as kin:
        for data, case in changed:
            loaded, out = case.load(), {}
            for name, fn in (("with", with_it), ("without", without)):
                run_mod._clear_side_resample = fn
                H._PIPELINE_CACHE.clear()
                rec = H.run_pipeline_case(case, loaded, True, cfg, kin, 0, None, parts_backend=args.parts_backend)
                r = next(iter(H._PIPELINE_CACHE.values()))
                sel_ms = r.timings_ms.get("grasp_selection", float("nan")) if not isinstance(r, Exception) else float("nan")
                ms[name].append(sel_ms)
                out[name] = (rec.success, rec.cause, sel_ms)
            wins += out["with"][0] and not out["without"][0]
            losses += out["without"][0] and not out["with"][0]
            print(f"| {Path(data).name} | {case.scene_id} | {case.pair.task} | "
                  + " | ".join("ok" if out[n][0] else str(out[n][1]) for n in ("with", "without"))
                  + f" | {out['with'][2]:.0f} / {out['without'][2]:.0f} |", flush=True)
    run_mod._clear_side_resample = with_it
    print(f"\n{n_cases} cases: {len(changed)} changed; with the re-sampling {wins} handovers better, {losses} worse")
    if changed:
        print(f"median grasp_selection of the changed cases: {statistics.median(ms['with']):.0f} ms with, "
              f"{statistics.median(ms['without']):.0f} ms without")
    print(f"load {tuple(round(x, 2) for x in os.getloadavg())}; {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
