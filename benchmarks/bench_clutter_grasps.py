"""Grasps among neighbours with ground-truth inputs: the variants of grasping.clutter side by side on a
cluttered set and its ``--alone`` twin, and a per-case diagnosis of the cases that fail in clutter and
succeed alone.

    PYTHONPATH=src python3 benchmarks/bench_clutter_grasps.py --clutter DATA_C --alone DATA_A \
        [--variants base,resample,occupancy,both] [--limit N] [--diagnose] [--json OUT.json]

Each case is `eval grasps`' ground-truth half (object/part masks, the neighbours' visible points from
instances.png, the metric with rule 5 against the neighbours' full meshes), selector ``llm``. Variants:
``base`` (neither fix), ``resample`` (re-sampling on the robot's part), ``occupancy`` (the neighbours'
unseen volume), ``both`` (the default ClutterGraspConfig). ``--diagnose``: for every base failure whose
twin succeeds alone, the failed rule, how many candidates the sampler makes on the robot's part without
neighbours, how many of those the visible neighbours remove (approach/closing, lift), how many of them
are truly clear of the neighbours' full meshes, and whether the alone winner is. Prints medians of the
per-case generation+selection time per variant and the machine load (uptime).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import time
from dataclasses import replace
from pathlib import Path

import numpy as np


def _uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def _suffix(name: str) -> str:
    return name.split("_", 1)[1] if "_" in name else name


VARIANTS = {
    "base": dict(hidden_depth_m=0.0, robot_part_min=0),
    "resample": dict(hidden_depth_m=0.0),
    "occupancy": dict(robot_part_min=0),
    "both": {},
    "both-border": dict(robot_part_clear_m=0.0),  # the trigger counts grasps at the parts' border
    "both-rich": dict(robot_part_tilts_deg=(0.0, -35.0, 35.0, -60.0, 60.0), robot_part_axial_tilts_deg=(-35.0, 35.0),
                      robot_part_rolls_deg=(0.0, 22.5, 45.0, 67.5, 90.0, 112.5, 135.0, 157.5)),
}


def _cases(data: Path, limit: int | None):
    from llm_handover.evaluation import grasps as G

    return {c.name: c for c in G._scene_sources(data, None, 5, 3, 0, limit)}


def _run(G, case, pair, hp, reasoner, clutter):
    """One GT case with selector llm; returns (outcome, selected grasp, ms)."""
    got = {}
    t0 = time.perf_counter()
    out = G.run_gt_case(case, pair, hp, ("llm",), reasoner, clutter=clutter,
                        on_selected=lambda method, grasp: got.setdefault("grasp", grasp))[0]
    return out, got.get("grasp"), (time.perf_counter() - t0) * 1e3


def _diagnose(G, case, pair, hp, alone_grasp) -> dict:
    """Where the robot-part candidates went in a cluttered GT case (see the module doc)."""
    from llm_handover import grasping, selection
    from llm_handover.core.geometry import backproject
    from llm_handover.evaluation.grasp_metric import _clear_of_neighbours
    from llm_handover.grasping import PANDA, hand_collides
    from llm_handover.grasping.lift import check_lift

    sc = case.scene
    fr = sc.frame
    pts, _ = backproject(fr.depth_m, fr.intrinsics, sc.object_mask)
    nrm = grasping.estimate_normals(pts)
    table = G.table_from_cam2world(np.asarray(fr.cam2world))
    up = table.normal
    parts = {}
    for n, m in sc.part_masks.items():
        p, _ = backproject(fr.depth_m, fr.intrinsics, m)
        if len(p) >= 3:
            parts[n] = p
    parts = G.split_human_region(pair.object, hp, parts, case.cam2object())
    parts = {n: p for n, p in parts.items() if len(p) >= 3}
    pref = selection.off_part_mask(parts, hp)
    free = grasping.generate_grasps(pts, nrm, table, seed=0, max_checked=2304).grasps
    on_robot = [g for g, m in zip(free, pref(list(free)) if pref else [False] * len(free)) if m]
    vis, full = case.neighbours_visible_cam, case.neighbours_cam
    app = [hand_collides(g.pose, min(g.width + 0.02, PANDA.max_width), vis, 0.10) > 0 for g in on_robot]
    chk = check_lift(list(on_robot), pts, vis, table) if on_robot else None
    lift = [i not in set(chk.kept) or chk.all_hit for i in range(len(on_robot))] if chk else []
    truly = [_clear_of_neighbours(g, full, up, PANDA, 0.10, 0.01, 0.15)[0] for g in on_robot]
    out = {"robot_part_sampled": len(on_robot), "removed_approach": int(sum(app)),
           "removed_lift_only": int(sum(lf and not a for a, lf in zip(app, lift))),
           "truly_clear": int(sum(truly)),
           "kept_but_hit_hidden": int(sum(t is False and not a and not lf for a, lf, t in zip(app, lift, truly))),
           "removed_but_clear": int(sum(t and (a or lf) for a, lf, t in zip(app, lift, truly)))}
    if alone_grasp is not None:
        out["alone_winner_clear_full"] = bool(_clear_of_neighbours(alone_grasp, full, up, PANDA, 0.10, 0.01, 0.15)[0])
        out["alone_winner_hits_visible"] = bool(hand_collides(alone_grasp.pose, min(alone_grasp.width + 0.02, PANDA.max_width),
                                                              vis, 0.10) > 0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--clutter", type=Path, required=True)
    ap.add_argument("--alone", type=Path, required=True)
    ap.add_argument("--variants", default="base,resample,occupancy,both")
    ap.add_argument("--limit", type=int, default=None)
    ap.add_argument("--diagnose", action="store_true")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    from llm_handover.evaluation import grasps as G
    from llm_handover.grasping.clutter import ClutterGraspConfig
    from llm_handover.llm import make_reasoner

    print(_uptime())
    reasoner = make_reasoner(None)
    human, _ = G.load_human_parts(None)
    cc, ca = _cases(a.clutter, a.limit), {_suffix(n): c for n, c in _cases(a.alone, a.limit).items()}
    names = [v.strip() for v in a.variants.split(",") if v.strip()]
    rows: list[dict] = []
    for name, case in cc.items():
        twin = ca.get(_suffix(name))
        if twin is None:
            continue
        for pair in (p for p in G.PAPER_PAIRS if p.object == case.object_name):
            hp = human.get((pair.object, pair.task))
            if hp is None or hp not in case.gt_points_cam:
                continue
            o_a, g_a, _ = _run(G, twin, pair, hp, reasoner, None)
            row = {"case": name, "task": pair.task, "alone": o_a.success, "alone_reason": o_a.reason}
            for v in names:
                o, _, ms = _run(G, case, pair, hp, reasoner, replace(ClutterGraspConfig(), **VARIANTS[v]))
                row[v], row[v + "_reason"], row[v + "_ms"] = o.success, o.reason, ms
            if a.diagnose and o_a.success and not row.get("base", True):
                row["diag"] = _diagnose(G, case, pair, hp, g_a)
            rows.append(row)
            print(json.dumps(row, default=float), flush=True)
    n = len(rows)
    s_a = sum(r["alone"] for r in rows)
    print(f"\n{n} GT cases; alone {s_a}/{n}")
    print("| variant | clutter success | ratio to alone | clutter-fails/alone-ok | clutter-ok/alone-fails | hits_neighbour | too_close | off_object | median ms |")
    print("|---|---|---|---|---|---|---|---|---|")
    for v in names:
        s = sum(r[v] for r in rows)
        lost = sum(r["alone"] and not r[v] for r in rows)
        won = sum(r[v] and not r["alone"] for r in rows)
        cnt = lambda pre: sum(r[v + "_reason"].startswith(pre) for r in rows)  # noqa: E731
        print(f"| {v} | {s}/{n} | {100 * s / max(s_a, 1):.0f} % | {lost} | {won} | {cnt('hits_neighbour')} | "
              f"{cnt('too_close')} | {cnt('off_object')} | {statistics.median(r[v + '_ms'] for r in rows):.0f} |")
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1, default=float))
    print(_uptime())


if __name__ == "__main__":
    main()
