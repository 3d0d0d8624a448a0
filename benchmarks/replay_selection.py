"""Replay the grasp selection on recorded trials: the HSR of selector variants without re-simulating.

A change to how the pipeline *chooses* among its diverse candidates (the offline selector's weights,
the hold model) does not change the candidates. So every candidate of every evaluation case can be
executed once, and any variant of the choice replayed on those outcomes in seconds:

    # 1. record: the pipeline on each case of ``eval handover`` (constraints on), every diverse
    #    candidate executed as the evaluation executes its chosen one (about 6 minutes per data set)
    python3 benchmarks/replay_selection.py collect --data DS_SEED67 --out trials67.pkl
    # 2. replay the shipped selection and variants side by side (weights of the offline selector,
    #    ``llm_handover.llm.offline.grasp_selection.WEIGHTS``, and hold models)
    python3 benchmarks/replay_selection.py replay trials67.pkl trials71.pkl --weight hold=2,3 \
        --model my_hold_model.json

The replay runs the same selector on the same inputs and follows the evaluation's re-selection after
a motion-check failure (``pipeline.execute_with_reselection``), so the shipped selection reproduces the
recorded HSR exactly (``replay`` prints any case where it does not). ``oracle`` is the number of cases
where some candidate succeeds: what a perfect choice could reach. Cases that failed before selection
(reasoning, no grasp) count as recorded. The trial files are local pickles of perceived clouds and
grasps (tens of MB per data set), not a portable format.
"""

from __future__ import annotations

import argparse
import pickle
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np


def collect(data: Path, out: Path, per_task: int = 5, seed: int = 0) -> int:
    """Record every case of ``eval handover`` on ``data`` (pipeline mode, constraints on)."""
    import llm_handover.evaluation.handover as H
    import llm_handover.pipeline as P
    from llm_handover.grasping.hold import hold_features
    from llm_handover.simulation import PandaKinematics, SimulationConfig

    cases: list[dict[str, Any]] = []
    current: dict[str, Any] = {}
    real = P.execute_with_reselection

    def execute_all(result, execute, motion_failure, max_reselections=None, replan=True):
        sel0 = result.selection
        outcomes, cache = [], {}
        for i, g in enumerate(result.candidates):
            o = execute(replace(result, selection=replace(sel0, grasp=g, index=i), grasp=g))
            cache[i] = o
            res, upstream, detail = o
            outcomes.append({"success": bool(res is not None and res.success),
                             "cause": upstream if res is None else res.failure_cause,
                             "reselect": motion_failure(o), "held_s": None if res is None else float(res.held_s),
                             "detail": (detail if res is None else res.message)[:200]})
        ob = result.object_segmentation
        current["trial"] = {
            "candidates": list(result.candidates), "part_points_cam": dict(result.part_points_cam),
            "points_cam": np.asarray(ob.points_cam), "human_part": result.human_part,
            "robot_part": result.reasoning.robot_grasp_part, "task_text": result.task,
            "object": result.object_name, "clearances": result.hand_clearances,
            "holds": result.hold_probabilities, "selector": result.selection.selector,
            "seed": result.config.seed, "chosen": int(sel0.index), "outcomes": outcomes,
            "hold_features": hold_features(result.candidates, ob.points_cam, getattr(ob, "normals_cam", None), ob.table),
        }
        done = result.completion_cloud_cam
        if done is not None:  # the same features on the cloud the grasps were generated on
            current["trial"]["hold_features_completed"] = hold_features(result.candidates, done[0], done[1], ob.table)
        # the evaluation's own choice, on the outcomes just recorded (nothing runs twice)
        return real(result, lambda rr: cache[int(rr.selection.index)], motion_failure, max_reselections, replan)

    P.execute_with_reselection = execute_all
    n_ok, t0 = 0, time.perf_counter()
    try:
        cfg = SimulationConfig()
        with PandaKinematics(cfg) as kin:
            for case in H.build_cases(H.hardware_pairs(), per_task, data, seed):
                current.clear()
                rec = H.run_pipeline_case(case, case.load(), True, cfg, kin, seed)
                n_ok += rec.success
                row = {"scene_id": case.scene_id, "task": case.pair.task, "object": case.pair.object,
                       "recorded": {"success": bool(rec.success), "cause": rec.cause}}
                row.update(current.get("trial") or {"upstream": True})
                cases.append(row)
                out.write_bytes(pickle.dumps({"data": str(data), "cases": cases}))
    finally:
        P.execute_with_reselection = real
    print(f"{data}: HSR {n_ok}/{len(cases)} recorded in {time.perf_counter() - t0:.0f} s -> {out}")
    return 0


def _select(trial: dict[str, Any], keep: Sequence[int], holds: Sequence[float] | None) -> Any:
    from llm_handover import selection
    from llm_handover.core.geometry import geometry_in_frame
    from llm_handover.pipeline import resolve_part
    from llm_handover.reasoning.task import task_from_utterance

    ppc = trial["part_points_cam"]
    cl = trial["clearances"]
    return selection.select_grasp(
        [trial["candidates"][i] for i in keep], {n: geometry_in_frame(p, n, None) for n, p in ppc.items()}, ppc,
        geometry_in_frame(trial["points_cam"], "object", None), trial["human_part"],
        selector=trial["selector"], seed=trial["seed"], object_name=trial["object"],
        task=task_from_utterance(trial["task_text"]), robot_part=resolve_part(trial["robot_part"], ppc),
        hand_clearances=None if cl is None else [cl[i] for i in keep],
        hold_probabilities=None if holds is None else [holds[i] for i in keep],
    )


def replay_case(trial: dict[str, Any], holds: Sequence[float] | None) -> tuple[bool, int]:
    """(success, executed candidate) of the selection on ``trial`` with these hold probabilities,
    re-selecting after motion-check failures as ``pipeline.execute_with_reselection`` does."""
    n = len(trial["candidates"])
    idx = int(_select(trial, range(n), holds).index)
    tried = [idx]
    human = str(trial["human_part"] or "").split("+")
    while trial["outcomes"][idx]["reselect"] is not None:
        keep = [i for i in range(n) if i not in tried]
        if not keep:
            break
        sel = _select(trial, keep, holds)
        if sel.part is not None and sel.part in human:
            break
        idx = keep[int(sel.index)]
        tried.append(idx)
    return bool(trial["outcomes"][idx]["success"]), idx


def replay(cases: list[dict[str, Any]], holds_of: Callable[[dict], Sequence[float]] | None = None) -> tuple[int, list]:
    """(successes, [(scene, task, recorded, replayed)]) of one variant on one trial file."""
    total, rows = 0, []
    for c in cases:
        if c.get("upstream"):
            ok = c["recorded"]["success"]
        else:
            ok, _ = replay_case(c, c["holds"] if holds_of is None else list(holds_of(c)))
        total += ok
        rows.append((c["scene_id"], c["task"], c["recorded"]["success"], ok))
    return total, rows


def _parse_weights(specs: Sequence[str]) -> list[dict[str, float]]:
    """``["hold=2,3", "centre=0.9"]`` -> one variant per value: [{"hold": 2}, {"hold": 3}, {"centre": 0.9}]."""
    out = []
    for s in specs:
        name, _, vals = s.partition("=")
        if not vals:
            raise SystemExit(f"--weight {s!r}: give NAME=V[,V...]")
        out += [{name.strip(): float(v)} for v in vals.split(",")]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("collect", help="record every candidate's outcome on a data set")
    c.add_argument("--data", type=Path, required=True)
    c.add_argument("--out", type=Path, required=True)
    c.add_argument("--per-task", type=int, default=5)
    r = sub.add_parser("replay", help="the selection's HSR, shipped and variants, on trial files")
    r.add_argument("trials", type=Path, nargs="+")
    r.add_argument("--weight", action="append", default=[], help="NAME=V[,V...]: an offline selector weight")
    r.add_argument("--model", type=Path, action="append", default=[],
                   help="a hold model to try: a logistic JSON, a boosted .npz, or 'shipped' (the package's estimate now)")
    args = ap.parse_args(argv)
    if args.cmd == "collect":
        return collect(args.data, args.out, args.per_task)

    import llm_handover.llm.offline.grasp_selection as GS
    from llm_handover.grasping.hold import load_hold_model

    sets = {p.stem: pickle.loads(p.read_bytes())["cases"] for p in args.trials}
    oracle = {k: sum(c["recorded"]["success"] if c.get("upstream") else any(o["success"] for o in c["outcomes"])
                     for c in cs) for k, cs in sets.items()}
    recorded = {k: sum(c["recorded"]["success"] for c in cs) for k, cs in sets.items()}
    print(f"{'variant':28s} " + " ".join(f"{k:>10s}" for k in sets) + f" {'total':>7s}")
    print(f"{'recorded':28s} " + " ".join(f"{recorded[k]:10d}" for k in sets) + f" {sum(recorded.values()):7d}")
    print(f"{'oracle (best candidate)':28s} " + " ".join(f"{oracle[k]:10d}" for k in sets) + f" {sum(oracle.values()):7d}")
    models: list[tuple[str, Any]] = [("recorded hold estimates", None)] + [
        (p.name, load_hold_model(p)) for p in args.model]
    w0 = dict(GS.WEIGHTS)
    for label, model in models:
        holds_of = None if model is None else (
            lambda c, m=model: m.predict(np.asarray(c["hold_features"]), c["object"]))
        for w in [{}] + _parse_weights(args.weight):
            GS.WEIGHTS.update(w)
            try:
                res = {k: replay(cs, holds_of) for k, cs in sets.items()}
            finally:
                GS.WEIGHTS.clear()
                GS.WEIGHTS.update(w0)
            name = label + "".join(f", {k}={v:g}" for k, v in w.items())
            print(f"{name:28s} " + " ".join(f"{res[k][0]:10d}" for k in sets) + f" {sum(v[0] for v in res.values()):7d}",
                  flush=True)
            if model is None and not w:
                bad = [(k, s, t) for k, (_, rows) in res.items() for s, t, rec, ok in rows if rec != ok]
                if bad:
                    print(f"  replay differs from the record on {len(bad)} case(s): {bad[:5]}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
