"""VN-EdgeGrasp against the antipodal generator, side by side on the same scenes.

Usage (the parameters in $LLM_HANDOVER_EDGEGRASP_DIR; the data sets generated after the last code change):

    llm-handover dataset generate --out GEN --instances 1 --poses 1 --seed 97
    llm-handover dataset generate --out SCANS --real-scans ../shared/ext --poses 1 --seed 97
    python3 benchmarks/bench_vn_edgegrasp.py --sim GEN --sim SCANS --captures ../shared/ext/real_rgbd \
        --per-task 1 --json vn_vs_antipodal.json

Per grasp backend and data set:

- ``scenes``, ``candidates/scene`` (the generator's grasps, median) and ``generation s/scene`` (median
  wall time of the pipeline's grasp-generation stage; CPU seconds beside it: the machine is shared);
- simulated sets only (generated and real-scan renders, which carry their meshes), on the cases of
  ``eval handover`` (its 15 object-task pairs, ``--per-task`` scenes each, constraints on): every
  the first ``--execute-first`` (4) diverse candidates the selector is offered (the diverse list is in
  furthest-point order, not by score) are executed in the PyBullet cell as the evaluation executes its
  choice; ``candidates hold`` = the fraction whose pick holds the object through the transfer (no
  motion failure, no slip or drop; the later handover checks do not count); then, with our selector
  and the evaluation's re-selection after a failed motion check: ``robot grasp`` = the executed choice
  holds, ``HSR`` = the whole handover succeeds;
- real captures (no meshes, nothing to simulate): the pipeline runs and its grasp counts and times.

``--timing SET``: generation alone on the set's ground-truth object clouds, wall and CPU seconds per
scene. Prints the machine load before and after (``os.getloadavg``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

BACKENDS = ("antipodal", "vn-edgegrasp")
HOLD_FAILURES = {"motion_failure", "grasp_slip_drop"}


def _median(v):
    return round(statistics.median(v), 3) if v else None


def _run_pipeline_with(backend: str, real_run):
    """``run_pipeline`` with the grasp backend set to ``backend`` (everything else as the caller asks)."""

    def run(scene, task, object_name=None, config=None, *a, **kw):
        from llm_handover.pipeline import PipelineConfig

        return real_run(scene, task, object_name, (config or PipelineConfig()).with_overrides({"grasp_backend": backend}),
                        *a, **kw)

    return run


def run_sim_set(data: Path, backend: str, per_task: int, seed: int, execute_first: int = 4) -> dict[str, Any]:
    import llm_handover.evaluation.handover as H
    import llm_handover.pipeline as P
    from llm_handover.simulation import PandaKinematics, SimulationConfig

    real_run, real_exec = P.run_pipeline, P.execute_with_reselection
    current: dict[str, Any] = {}

    def execute_all(result, execute, motion_failure, max_reselections=None, replan=True):
        sel0 = result.selection
        cache: dict[int, Any] = {}

        def run(i: int):
            if i not in cache:
                g = result.candidates[i]
                cache[i] = execute(replace(result, selection=replace(sel0, grasp=g, index=i), grasp=g))
            return cache[i]

        holds = []
        for i in range(min(execute_first, len(result.candidates))):  # the first candidates of the diverse list
            res = run(i)[0]
            holds.append(bool(res is not None and (res.success or res.failure_cause not in HOLD_FAILURES)))
        current.update(holds=holds, n_generated=result.n_generated,
                       gen_ms=float(result.timings_ms.get("grasp_generation", float("nan"))))
        executed = real_exec(result, lambda rr: run(int(rr.selection.index)), motion_failure, max_reselections, replan)
        res = executed[1][0]
        current["robot_grasp"] = bool(res is not None and (res.success or res.failure_cause not in HOLD_FAILURES))
        return executed

    classes = set()
    from llm_handover.io.scene import dataset_scene_dirs

    for d in dataset_scene_dirs(data):
        if (d / "meta.json").exists():
            classes.add(json.loads((d / "meta.json").read_text()).get("object"))
    pairs = [p for p in H.hardware_pairs() if p.object in classes]
    rows = []
    P.run_pipeline, P.execute_with_reselection = _run_pipeline_with(backend, real_run), execute_all
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        cfg = SimulationConfig()
        with PandaKinematics(cfg) as kin:
            for case in H.build_cases(pairs, per_task, data, seed):
                current.clear()
                H._PIPELINE_CACHE.clear()  # keyed without the backend
                rec = H.run_pipeline_case(case, case.load(), True, cfg, kin, seed)
                rows.append({"scene": case.scene_id, "task": case.pair.task, "success": bool(rec.success),
                             "cause": rec.cause, **current})
                print(f"  {backend:12s} {case.scene_id:28s} {case.pair.task[:22]:22s} "
                      f"{'ok' if rec.success else rec.cause}  cands={current.get('n_generated')} "
                      f"hold={sum(current.get('holds', []))}/{len(current.get('holds', []))}", flush=True)
    finally:
        P.run_pipeline, P.execute_with_reselection = real_run, real_exec
    holds = [h for r in rows for h in r.get("holds", [])]
    return {
        "cases": len(rows),
        "candidates_per_scene": _median([r["n_generated"] for r in rows if "n_generated" in r]),
        "generation_s_per_scene": _median([r["gen_ms"] / 1e3 for r in rows if "gen_ms" in r]),
        "candidates_executed": len(holds),
        "candidates_hold": round(sum(holds) / len(holds), 3) if holds else None,
        "robot_grasp": sum(bool(r.get("robot_grasp")) for r in rows),
        "hsr": sum(r["success"] for r in rows),
        "no_grasp": sum(r["cause"] == "no_diverse_grasps" for r in rows),
        "wall_s": round(time.perf_counter() - t0, 1), "cpu_s": round(time.process_time() - c0, 1),
        "rows": rows,
    }


def run_captures(root: Path, backend: str, seed: int) -> dict[str, Any]:
    from llm_handover.errors import HandoverError
    from llm_handover.io import load_scene
    from llm_handover.pipeline import PipelineConfig, run_pipeline

    tasks = {"mug": "drink", "pan": "cook", "spatula": "flip a pancake"}
    rows = []
    for d in sorted(p for p in root.iterdir() if (p / "meta.json").exists()):
        sc = load_scene(d)
        obj = json.loads((d / "meta.json").read_text()).get("object", d.name.split("_")[0])
        cfg = PipelineConfig(seed=seed, write_artifacts=False).with_overrides({"grasp_backend": backend})
        c0 = time.process_time()
        try:
            r = run_pipeline(sc, f"Hand me the {obj}, I need to {tasks.get(obj, 'use it')}.", obj, cfg)
            rows.append({"scene": d.name, "ok": True, "n_generated": r.n_generated,
                         "gen_ms": float(r.timings_ms.get("grasp_generation", float("nan"))),
                         "score": r.grasp.score, "cpu_s": time.process_time() - c0})
        except HandoverError as e:
            rows.append({"scene": d.name, "ok": False, "error": f"{type(e).__name__}: {e}"[:160]})
        print(f"  {backend:12s} {d.name:12s} {rows[-1]}", flush=True)
    ok = [r for r in rows if r["ok"]]
    return {"cases": len(rows), "with_grasp": len(ok),
            "candidates_per_scene": _median([r["n_generated"] for r in ok]),
            "generation_s_per_scene": _median([r["gen_ms"] / 1e3 for r in ok]), "rows": rows}


def run_timing(data: Path, backends, seed: int) -> dict[str, Any]:
    """Generation alone on each scene's ground-truth object cloud: wall and CPU time, candidates."""
    from llm_handover import grasping
    from llm_handover.core.geometry import backproject
    from llm_handover.errors import NoFeasibleGraspError
    from llm_handover.evaluation.grasps import table_from_cam2world
    from llm_handover.io.scene import dataset_scene_dirs, load_scene

    clouds = []
    for d in dataset_scene_dirs(data):
        sc = load_scene(d)
        P, _ = backproject(sc.frame.depth_m, sc.frame.intrinsics, sc.object_mask)
        clouds.append((d.name, P, grasping.estimate_normals(P), table_from_cam2world(sc.frame.cam2world)))
    out = {}
    for b in backends:
        rows = []
        for name, P, N, table in clouds:
            t, c = time.perf_counter(), time.process_time()
            try:
                n = len(grasping.generate_grasps(P, N, table, backend=b, seed=seed))
            except NoFeasibleGraspError:
                n = 0
            rows.append({"scene": name, "n": n, "wall_s": time.perf_counter() - t, "cpu_s": time.process_time() - c})
            print(f"  timing {b:12s} {name:28s} {rows[-1]}", flush=True)
        out[b] = {"scenes": len(rows), "candidates_median": _median([r["n"] for r in rows]),
                  "wall_s_median": _median([r["wall_s"] for r in rows]),
                  "cpu_s_median": _median([r["cpu_s"] for r in rows]), "rows": rows}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim", type=Path, action="append", default=[], help="a generated data set (repeatable)")
    ap.add_argument("--captures", type=Path, default=None, help="folder of real captures (../shared/ext/real_rgbd)")
    ap.add_argument("--per-task", type=int, default=1)
    ap.add_argument("--execute-first", type=int, default=4,
                    help="candidates executed per case for the hold fraction (the first of the diverse list)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--backends", default=",".join(BACKENDS))
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--timing", type=Path, action="append", default=[],
                    help="also time generation alone on this set's ground-truth object clouds (wall and CPU)")
    args = ap.parse_args(argv)
    backends = [b.strip() for b in args.backends.split(",") if b.strip()]
    print(f"load before: {os.getloadavg()}", flush=True)
    out: dict[str, Any] = {"load_before": os.getloadavg(), "sets": {}}
    for data in args.sim:
        for b in backends:
            print(f"{data} [{b}]", flush=True)
            out["sets"].setdefault(str(data), {})[b] = run_sim_set(data, b, args.per_task, args.seed, args.execute_first)
            if args.json:
                args.json.write_text(json.dumps(out, indent=1, default=float))
    if args.captures:
        for b in backends:
            print(f"{args.captures} [{b}]", flush=True)
            out["sets"].setdefault(str(args.captures), {})[b] = run_captures(args.captures, b, args.seed)
    for data in args.timing:
        print(f"{data} [timing]", flush=True)
        out.setdefault("timing", {})[str(data)] = run_timing(data, backends, args.seed)
    out["load_after"] = os.getloadavg()
    print(f"load after: {out['load_after']}")
    print("\n| set | generator | scenes | candidates/scene | generation s/scene | candidates hold | robot grasp | HSR |")
    print("|---|---|---|---|---|---|---|---|")
    for s, per in out["sets"].items():
        for b, r in per.items():
            hold = "-" if r.get("candidates_hold") is None else f"{100 * r['candidates_hold']:.0f} % of {r['candidates_executed']}"
            rg = f"{r['robot_grasp']}/{r['cases']}" if "robot_grasp" in r else "-"
            hsr = f"{r['hsr']}/{r['cases']}" if "hsr" in r else f"{r.get('with_grasp')}/{r['cases']} with a grasp"
            print(f"| {Path(s).name} | {b} | {r['cases']} | {r['candidates_per_scene']} | {r['generation_s_per_scene']} "
                  f"| {hold} | {rg} | {hsr} |")
    for s_, per in out.get("timing", {}).items():
        print(f"\ngeneration alone on {Path(s_).name} (GT object clouds, median per scene):")
        for b, r in per.items():
            print(f"  {b:12s} candidates {r['candidates_median']}  wall {r['wall_s_median']} s  cpu {r['cpu_s_median']} s")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
