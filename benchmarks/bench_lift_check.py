"""Cost of the lift's collision check (grasping.lift.check_lift) per handover on a cluttered set.

Per scene: the pipeline's stage 2 (perception.locate_target), the antipodal grasps on the target, then
check_lift on every generated grasp against the other objects' points (what the pipeline runs once per
grasp set: the first set and each regeneration), timed 5 times; medians over the scenes, with the
number of grasps and obstacle points, how many grasps the hand sweep drops, and the load.

    PYTHONPATH=src python3 benchmarks/bench_lift_check.py DATA_DIR [--limit N]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import time
from pathlib import Path

import numpy as np

from llm_handover.errors import HandoverError
from llm_handover.grasping import generate_grasps
from llm_handover.grasping.lift import check_lift
from llm_handover.io.scene import dataset_scene_dirs, load_scene
from llm_handover.perception.grounding import locate_target


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("data", type=Path)
    ap.add_argument("--limit", type=int, default=None)
    a = ap.parse_args()
    print(subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())
    ms, n_grasps, n_obst, dropped, covered = [], [], [], 0, 0
    for d in dataset_scene_dirs(a.data)[: a.limit]:
        sc = load_scene(d)
        try:
            objseg, g = locate_target(sc.frame, sc.meta["object"])
            gs = generate_grasps(objseg.points_cam, objseg.normals_cam, objseg.table,
                                 scene_points_cam=objseg.scene_points_cam).grasps
        except HandoverError:
            continue
        if g.n_instances <= 1:
            continue
        t = []
        for _ in range(5):
            t0 = time.perf_counter()
            chk = check_lift(list(gs), objseg.points_cam, objseg.scene_points_cam, objseg.table)
            t.append((time.perf_counter() - t0) * 1e3)
        ms.append(statistics.median(t))
        n_grasps.append(len(gs))
        n_obst.append(len(objseg.scene_points_cam))
        dropped += 0 if chk.all_hit else len(gs) - len(chk.kept)
        covered += int(chk.covered)
    print(json.dumps({
        "scenes": len(ms), "check_lift_ms_median": round(statistics.median(ms), 2),
        "check_lift_ms_max": round(max(ms), 2), "grasps_median": statistics.median(n_grasps),
        "obstacle_points_median": statistics.median(n_obst), "grasps_dropped_total": dropped,
        "grasps_total": int(np.sum(n_grasps)), "scenes_covered": covered,
    }, indent=1))
    print(subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())


if __name__ == "__main__":
    main()
