"""Clutter against the same targets alone: `eval grasps` and `eval handover` on a cluttered set and on its
``--alone`` twin (``dataset generate --clutter [--alone] --seed S``: the same targets, poses, cameras and
noise), one table side by side.

    PYTHONPATH=src python3 benchmarks/bench_clutter_eval.py --clutter DATA_C --alone DATA_A --out OUT \
        [--grounding pipeline|pointed] [--reuse] [--limit N]

Rows: target found (the pipeline's mask IoU >= 0.3 with the true target, target >= 50 % visible), the
grasp on the target, robot-grasp success (`eval grasps`, end to end, ours: the paper's metric plus, with
neighbours, rule 5 -- the hand clear of the other objects' true surfaces on its approach and lift), the
same on the cases whose target was found (alone: the same cases), HSR (`eval handover --mode pipeline
--constraints on --every-scene`), simulated handovers without a neighbour collision, and those refused
because another object lies on the target. ``--grounding pointed`` is the oracle that points at the true
target (--target-pixel), to separate grounding from grasping. ``--reuse`` reprints from OUT's JSON files.
Prints the machine load (uptime) before and after.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import time
from pathlib import Path


def _uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def _suffix(name: str) -> str:
    """``clutter_012_mug`` / ``alone_012_mug`` -> ``012_mug`` (the twin sets' shared scene key)."""
    return name.split("_", 1)[1] if "_" in name else name


def _run(data: Path, out: Path, grounding: str, limit: int | None, reuse: bool) -> tuple[dict, dict]:
    from llm_handover.evaluation import grasps as G
    from llm_handover.evaluation import handover as H

    g_p, h_p = out / "grasps" / "grasps.json", out / "handover" / "handover.json"
    if not (reuse and g_p.exists()):
        G.run_eval(out / "grasps", data=data, grounding=grounding, limit=limit)
    if not (reuse and h_p.exists()):
        (out / "handover").mkdir(parents=True, exist_ok=True)
        rep = H.evaluate(mode="pipeline", data=data, constraints=(True,), every_scene=True, grounding=grounding)
        h_p.write_text(json.dumps(rep, indent=1, default=float))
        (out / "handover" / "handover.md").write_text(H.markdown_report(rep))
    return json.loads(g_p.read_text()), json.loads(h_p.read_text())


def _pct(a: int, n: int) -> str:
    return f"{a}/{n} ({100 * a / n:.0f} %)" if n else "-"


def table(gc: dict, ga: dict, hc: dict, ha: dict) -> str:
    e2e = lambda g: [o for o in g["outcomes"] if o["half"] == "e2e" and o["method"] == "llm"]  # noqa: E731
    oc, oa = e2e(gc), {(_suffix(o["case"]), o["task"]): o for o in e2e(ga)}
    found = [o for o in oc if (o.get("target_iou") or 0) >= 0.3]
    pairs = [(o, oa[(_suffix(o["case"]), o["task"])]) for o in found if (_suffix(o["case"]), o["task"]) in oa]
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
        ("eval grasps: target found (mask IoU >= 0.3)", _pct(len(found), len(oc)), "-"),
        ("eval grasps: grasp on the target", _pct(sum(not o["reason"].startswith(("off_object", "pipeline failed"))
                                                      for o in oc), len(oc)), "-"),
        ("eval grasps: robot-grasp success (ours, end to end)", _pct(s_c, len(oc)), _pct(s_a, len(oa))),
        ("  ratio clutter / alone", f"{100 * r_c / r_a:.0f} %" if r_a else "-", ""),
        ("  grasps that would hit a neighbour (rule 5)", str(sum(o["reason"].startswith("hits_neighbour") for o in oc)), "-"),
        ("  on the cases whose target was found", _pct(pf_c, len(pairs)), _pct(pf_a, len(pairs))),
        ("  ratio there", f"{100 * pf_c / pf_a:.0f} %" if pf_a else "-", ""),
        ("eval handover: HSR", _pct(hsr(rec_c), len(rec_c)), _pct(hsr(list(rec_a.values())), len(rec_a))),
        ("  HSR where the target was found", _pct(sum(c["success"] for c, _ in same), len(same)),
         _pct(sum(a["success"] for _, a in same), len(same))),
        ("  no neighbour collision (simulated handovers)",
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
    ap.add_argument("--grounding", choices=("pipeline", "pointed"), default="pipeline")
    ap.add_argument("--limit", type=int, default=None, help="eval grasps: only the first N scenes")
    ap.add_argument("--reuse", action="store_true", help="reprint from the JSON files already in --out")
    a = ap.parse_args()
    print(_uptime())
    t0 = time.perf_counter()
    gc, hc = _run(a.clutter, a.out / "clutter", a.grounding, a.limit, a.reuse)
    t1 = time.perf_counter()
    ga, ha = _run(a.alone, a.out / "alone", a.grounding, a.limit, a.reuse)
    t2 = time.perf_counter()
    text = table(gc, ga, hc, ha)
    (a.out / "clutter_table.md").write_text(text + "\n")
    print(text)
    print(f"wall: cluttered {t1 - t0:.0f} s, alone {t2 - t1:.0f} s")
    print(_uptime())


if __name__ == "__main__":
    main()
