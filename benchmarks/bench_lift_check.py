"""Cost and effect of the lift check (grasping.lift.check_lift) per handover on a cluttered set.

Per scene with several objects: the pipeline's stage 2 (perception.locate_target), its grasp stage's
inputs (grasping.clutter.ClutterGrasps: the neighbours' occupancy), the antipodal grasps on the target
against it, then, side by side on the same grasps, each timed 3 times (median):

* ``straight``: the straight lift only (``n_directions`` 0 and the object's sweep never blocking) -- the
  closed hand swept straight up and the cover test, what the check did before it planned paths;
* ``planned``: the default -- the held object swept along the straight lift and, when that drags a
  touching neighbour, along the slides away from it, each grasp on the first path it clears.

Printed: medians and maxima over the scenes, the grasps and obstacle points, how many scenes' straight
lift is blocked by a touching neighbour, how many got a slide, how many no path frees, and the load.

    PYTHONPATH=src python3 benchmarks/bench_lift_check.py DATA_DIR [--limit N]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import time
from dataclasses import replace
from pathlib import Path

from llm_handover.errors import HandoverError
from llm_handover.grasping import GraspingConfig, generate_grasps
from llm_handover.grasping.clutter import ClutterGrasps
from llm_handover.grasping.lift import check_lift
from llm_handover.io.scene import dataset_scene_dirs, load_scene
from llm_handover.perception.grounding import locate_target

VARIANTS = {"straight": dict(n_directions=0, max_object_points=10**9), "planned": {}}


def _uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def _scene(d: Path):
    """(the stage of a scene with several objects, its generated grasps) or None."""
    sc = load_scene(d)
    try:
        objseg, g = locate_target(sc.frame, sc.meta["object"])
    except HandoverError:
        return None
    if g.n_instances <= 1:
        return None
    cfg = GraspingConfig()
    stage = ClutterGrasps(lambda seed, pts, **kw: generate_grasps(objseg.points_cam, objseg.normals_cam, objseg.table,
                                                                  scene_points_cam=pts, seed=seed, **kw),
                          objseg.table, objseg.points_cam, objseg.scene_points_cam, cfg, several=True)
    try:
        return stage, stage.generate(0).grasps
    except HandoverError:
        return None


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("data", type=Path)
    ap.add_argument("--limit", type=int, default=None)
    a = ap.parse_args()
    print(_uptime())
    ms = {v: [] for v in VARIANTS}
    n_grasps, n_obst, dropped = [], [], {v: 0 for v in VARIANTS}
    straight_blocked = slid = blocked = 0
    for d in dataset_scene_dirs(a.data)[: a.limit]:
        got = _scene(d)
        if got is None:
            continue
        stage, gs = got
        for v, over in VARIANTS.items():
            cfg = replace(GraspingConfig().lift, **over)
            t = []
            for _ in range(3):
                t0 = time.perf_counter()
                chk = check_lift(list(gs), stage.object_points_cam, stage.visible_cam, stage.table, cfg,
                                 hand_obstacles=stage.obstacles_cam)
                t.append((time.perf_counter() - t0) * 1e3)
            ms[v].append(statistics.median(t))
            dropped[v] += 0 if chk.all_hit else len(gs) - len(chk.kept)
        straight_blocked += int(chk.object_contacts[0] > cfg.max_object_points)
        slid += int(any(k > 0 for k in chk.path_index) and not chk.blocked)
        blocked += int(chk.blocked)
        n_grasps.append(len(gs))
        n_obst.append(len(stage.obstacles_cam))
    print(json.dumps({
        "scenes": len(n_grasps),
        **{f"{v}_ms_median": round(statistics.median(ms[v]), 1) for v in VARIANTS},
        **{f"{v}_ms_max": round(max(ms[v]), 1) for v in VARIANTS},
        **{f"{v}_grasps_dropped": dropped[v] for v in VARIANTS},
        "grasps_median": statistics.median(n_grasps), "grasps_total": sum(n_grasps),
        "hand_obstacle_points_median": statistics.median(n_obst),
        "scenes_straight_lift_drags_a_neighbour": straight_blocked, "scenes_with_a_slide": slid,
        "scenes_no_path_frees_the_object": blocked,
    }, indent=1))
    print(_uptime())


if __name__ == "__main__":
    main()
