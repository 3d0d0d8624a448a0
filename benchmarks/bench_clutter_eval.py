"""Clutter against the same targets alone: `eval grasps` and `eval handover` on a cluttered set and on its
``--alone`` twin (``dataset generate --clutter [--alone] --seed S``: the same targets, poses, cameras and
noise), one table side by side.

    PYTHONPATH=src python3 benchmarks/bench_clutter_eval.py --clutter DATA_C --alone DATA_A --out OUT \
        [--grounding pipeline|pointed|ask] [--reuse] [--limit N] [--jobs 2]

Rows: target found (the pipeline's mask IoU >= 0.3 with the true target, target >= 50 % visible), the
grasp on the target, robot-grasp success (`eval grasps`, end to end, ours: the paper's metric plus, with
neighbours, rule 5 -- the hand clear of the other objects' true surfaces on its approach and lift), the
same on the cases whose target was found (alone: the same cases), HSR (`eval handover --mode pipeline
--constraints on --every-scene`), simulated handovers without a neighbour collision, and those refused
because another object lies on the target. ``--grounding pointed`` is the oracle that points at the true
target (--target-pixel), to separate grounding from grasping; ``--grounding ask`` grounds by name and,
when the pipeline answers that two objects are equally likely (the service's 422), points as that oracle
does and runs again (the "asked to point" rows count those runs). ``--reuse`` reprints from OUT's JSON files.
``--jobs N`` runs the four evaluations in N processes (longest first; each process one torch/BLAS thread).
Prints the machine load (uptime) before and after, and each evaluation's wall time.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import time
from pathlib import Path


def _uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def _suffix(name: str) -> str:
    """``clutter_012_mug`` / ``alone_012_mug`` -> ``012_mug`` (the twin sets' shared scene key)."""
    return name.split("_", 1)[1] if "_" in name else name


def _eval(kind: str, data: Path, out: Path, grounding: str, limit: int | None) -> tuple[str, str, float]:
    """One evaluation (``grasps`` or ``handover``) of one set into ``out/<kind>/``; returns its wall time."""
    t0 = time.perf_counter()
    if kind == "grasps":
        from llm_handover.evaluation import grasps as G

        G.run_eval(out / "grasps", data=data, grounding=grounding, limit=limit)
    else:
        from llm_handover.evaluation import handover as H

        (out / "handover").mkdir(parents=True, exist_ok=True)
        rep = H.evaluate(mode="pipeline", data=data, constraints=(True,), every_scene=True, grounding=grounding)
        (out / "handover" / "handover.json").write_text(json.dumps(rep, indent=1, default=float))
        (out / "handover" / "handover.md").write_text(H.markdown_report(rep))
    return kind, str(out), time.perf_counter() - t0


def _json(out: Path, kind: str) -> dict:
    return json.loads((out / kind / f"{kind}.json").read_text())


def _run_all(sets: dict[str, Path], out: Path, grounding: str, limit: int | None, reuse: bool, jobs: int) -> dict:
    """The four evaluations (``sets``: name -> data), ``jobs`` at a time, the longest (clutter handovers)
    first; returns {(set, kind): wall s} of those run."""
    todo = [(kind, name) for name in sets for kind in ("handover", "grasps")
            if not (reuse and (out / name / kind / f"{kind}.json").exists())]
    walls: dict = {}
    if jobs <= 1:
        for kind, name in todo:
            walls[(name, kind)] = _eval(kind, sets[name], out / name, grounding, limit)[2]
        return walls
    for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # one thread per process
        os.environ.setdefault(v, "1")
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as ex:
        futs = {ex.submit(_eval, kind, sets[name], out / name, grounding, limit): (name, kind) for kind, name in todo}
        for f, key in futs.items():
            walls[key] = f.result()[2]
    return walls


def _pct(a: int, n: int) -> str:
    return f"{a}/{n} ({100 * a / n:.0f} %)" if n else "-"


def table(gc: dict, ga: dict, hc: dict, ha: dict) -> str:
    e2e = lambda g: [o for o in g["outcomes"] if o["half"] == "e2e" and o["method"] == "llm"]  # noqa: E731
    oc, oa = e2e(gc), {(_suffix(o["case"]), o["task"]): o for o in e2e(ga)}
    found = [o for o in oc if (o.get("target_iou") or 0) >= 0.3]
    pairs = [(o, oa[(_suffix(o["case"]), o["task"])]) for o in found if (_suffix(o["case"]), o["task"]) in oa]
    gt = lambda g: {(_suffix(o["case"]), o["task"]): o for o in g["outcomes"] if o["half"] == "gt" and o["method"] == "llm"}  # noqa: E731
    gtc, gta = gt(gc), gt(ga)
    gt_pairs = [(c, gta[k]) for k, c in gtc.items() if k in gta]
    gs_c, gs_a = sum(c["success"] for c, _ in gt_pairs), sum(a["success"] for _, a in gt_pairs)
    s_c, s_a = sum(o["success"] for o in oc), sum(o["success"] for o in oa.values())
    r_c = s_c / len(oc) if oc else 0.0
    r_a = s_a / len(oa) if oa else 0.0
    pf_c, pf_a = sum(c["success"] for c, _ in pairs), sum(a["success"] for _, a in pairs)
    cl = hc.get("clutter") or {}
    rec_c, rec_a = hc["records"], {_suffix(r["scene_id"]): r for r in ha["records"]}
    hsr = lambda recs: sum(r["success"] for r in recs)  # noqa: E731
    same = [(r, rec_a[_suffix(r["scene_id"])]) for r in rec_c if (r.get("target_iou") or 0) >= 0.3
            and _suffix(r["scene_id"]) in rec_a]
    ran = cl.get("n_simulated_with_neighbours", 0)
    rows = [
        ("grounding", gc.get("grounding", "pipeline"), "-"),
        ("eval handover: right object (target >= 50 % visible, mask IoU >= 0.3)",
         _pct(cl.get("target_found", 0), cl.get("n_target_visible", 0)), "-"),
        *([("  asked to point (two objects equally likely) / right by name alone",
            f"{cl.get('asked', 0)} / {_pct(cl.get('right_by_name', 0), cl.get('n_target_visible', 0))}", "-"),
           ("eval grasps: asked to point", str(sum(o.get("asked", False) for o in oc)), "-")]
          if gc.get("grounding") == "ask" else []),
        ("eval grasps: target found (mask IoU >= 0.3)", _pct(len(found), len(oc)), "-"),
        ("eval grasps: grasp on the target", _pct(sum(not o["reason"].startswith(("off_object", "pipeline failed"))
                                                      for o in oc), len(oc)), "-"),
        ("eval grasps: robot-grasp success (ours, end to end)", _pct(s_c, len(oc)), _pct(s_a, len(oa))),
        ("  ratio clutter / alone", f"{100 * r_c / r_a:.0f} %" if r_a else "-", ""),
        ("  grasps that would hit a neighbour (rule 5)", str(sum(o["reason"].startswith("hits_neighbour") for o in oc)), "-"),
        ("  on the cases whose target was found", _pct(pf_c, len(pairs)), _pct(pf_a, len(pairs))),
        ("  ratio there", f"{100 * pf_c / pf_a:.0f} %" if pf_a else "-", ""),
        ("eval grasps: ground-truth inputs (llm)", _pct(gs_c, len(gt_pairs)), _pct(gs_a, len(gt_pairs))),
        ("  ratio there", f"{100 * gs_c / gs_a:.0f} %" if gs_a else "-", ""),
        ("  GT inputs: grasps that would hit a neighbour (rule 5)",
         str(sum(c["reason"].startswith("hits_neighbour") for c, _ in gt_pairs)), "-"),
        ("eval handover: HSR", _pct(hsr(rec_c), len(rec_c)), _pct(hsr(list(rec_a.values())), len(rec_a))),
        ("  HSR where the target was found", _pct(sum(c["success"] for c, _ in same), len(same)),
         _pct(sum(a["success"] for _, a in same), len(same))),
        ("  **no neighbour collision** (simulated handovers)",
         _pct(ran - cl.get("neighbour_disturbed", 0), ran), "-"),
        ("  refused: another object lies on the target", str(cl.get("target_covered", 0)), "-"),
        ("  disturbed neighbours by phase", str(cl.get("disturbed_in", {})), "-"),
    ]
    out = ["| | cluttered | alone (same scenes) |", "|---|---|---|"]
    out += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--clutter", type=Path, required=True)
    ap.add_argument("--alone", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--grounding", choices=("pipeline", "pointed", "ask"), default="pipeline")
    ap.add_argument("--limit", type=int, default=None, help="eval grasps: only the first N scenes")
    ap.add_argument("--reuse", action="store_true", help="reprint from the JSON files already in --out")
    ap.add_argument("--jobs", type=int, default=1, help="evaluations run in parallel processes (default 1)")
    a = ap.parse_args()
    print(_uptime(), flush=True)
    t0 = time.perf_counter()
    walls = _run_all({"clutter": a.clutter, "alone": a.alone}, a.out, a.grounding, a.limit, a.reuse, a.jobs)
    gc, hc = _json(a.out / "clutter", "grasps"), _json(a.out / "clutter", "handover")
    ga, ha = _json(a.out / "alone", "grasps"), _json(a.out / "alone", "handover")
    text = table(gc, ga, hc, ha)
    (a.out / "clutter_table.md").write_text(text + "\n")
    print(text)
    print("wall: " + ", ".join(f"{n} {k} {w:.0f} s" for (n, k), w in walls.items())
          + f"; total {time.perf_counter() - t0:.0f} s with --jobs {a.jobs}")
    print(_uptime())


if __name__ == "__main__":
    main()
