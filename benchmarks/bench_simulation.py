"""Wall time of one simulated Panda handover (build the cell, IK + approach check, pick, carry, 2 s hold).

Usage: python3 benchmarks/bench_simulation.py [--repeats 5] [--object mug] [--record]
       [--setting "solver_iterations=50" --setting "" ...]   (variants side by side; "" = the defaults)
Prints every run, the median, the split (IK/planning vs physics is inside ``simulate_handover``) and the
machine load (os.getloadavg) before and after: the machine is shared, read timings with the load.
Target (issue 7): <= 3 s per handover on this machine. Object: a generated dataset scene when the
dataset generator is available, else a two-box hammer.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np


def _boxes_case():
    import trimesh

    from llm_handover.core.transforms import transform_from
    from llm_handover.core.types import Grasp, HandoverPlan
    from llm_handover.simulation import SimObject

    handle = trimesh.creation.box([0.20, 0.025, 0.025])
    handle.apply_translation([-0.05, 0.0, 0.0125])
    head = trimesh.creation.box([0.03, 0.09, 0.03])
    head.apply_translation([0.065, 0.0, 0.015])
    obj = SimObject({"handle": handle, "head": head}, np.eye(4), "hammer", scene_id="boxes")
    z, y = np.array([0.0, 0.0, -1.0]), np.array([0.0, 1.0, 0.0])
    g = Grasp(transform_from(np.column_stack([np.cross(y, z), y, z]), [-0.08, 0.0, 0.0125]), 0.025, frame="world")
    return obj, g, HandoverPlan(grasp=g, gripper2world=transform_from(g.pose[:3, :3], [0.05, 0.0, 0.4])), "head", {}


def _dataset_case(object_class: str):
    from llm_handover.datasets import make_scene
    from llm_handover.evaluation.handover import (
        _plan_for,
        _sample_parts_world,
        _sim_checks,
        gt_grasp,
        gt_parts,
        hardware_pairs,
    )
    from llm_handover.simulation import PandaKinematics, SimulationConfig, as_sim_object

    pair = next(p for p in hardware_pairs() if p.object == object_class)
    humans, robots = gt_parts(pair)
    human, robot = humans[0], robots[0]
    obj = as_sim_object(make_scene(object_class, instance=0, pose=0, seed=0))
    cfg = SimulationConfig()
    with PandaKinematics(cfg) as kin:
        g = gt_grasp(obj, human, robot, kin)
        P, _, L, names = _sample_parts_world(obj, n_per_part=300)
        centers = {n: P[L == i].mean(axis=0) for i, n in enumerate(names)}
        plan = _plan_for(g, obj, centers, human, robot, object_class, True, cfg, kin).plan
    return obj, g, plan, human, dict(robot_part=robot, **_sim_checks(object_class, human))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--object", default="mug", help="dataset class to simulate (falls back to a box hammer)")
    ap.add_argument("--record", action="store_true", help="also render the PNG strip + GIF (160x120)")
    ap.add_argument("--setting", action="append", default=None,
                    help="';'-separated SimulationConfig overrides to time side by side (repeat; default: the defaults)")
    args = ap.parse_args()

    from llm_handover.simulation import simulate_handover

    try:
        import llm_handover.datasets  # noqa: F401  (the generator needs trimesh's rendering extras)
    except ImportError as e:
        print(f"dataset generator unavailable ({e}); using the box hammer")
        obj, g, plan, human, kw = _boxes_case()
        what = "box hammer"
    else:  # a broken dataset case is an error, not a silent fallback
        obj, g, plan, human, kw = _dataset_case(args.object)
        what = f"generated {args.object} (dataset scene 0)"
    from llm_handover.simulation import SimulationConfig
    from llm_handover.simulation.config import overrides_from_strings

    settings = args.setting or [""]
    load_before = os.getloadavg()
    rows = []
    # interleaved rounds, so a change of machine load hits every setting alike
    cfgs = [SimulationConfig().with_overrides(overrides_from_strings([x for x in st.split(";") if x])) for st in settings]
    times: list[list[float]] = [[] for _ in settings]
    sims: list[list[float]] = [[] for _ in settings]
    for r in range(args.repeats):
        for k, (st, cfg) in enumerate(zip(settings, cfgs)):
            rec = Path(tempfile.mkdtemp(prefix="bench_sim_")) if args.record else None
            t = time.perf_counter()
            res = simulate_handover(obj, g, plan, human, config=cfg, record=rec, **kw)
            dt = time.perf_counter() - t
            times[k].append(dt)
            sims[k].append(res.sim_time_s)
            print(f"run {r + 1} [{st or 'default'}]: {dt:.2f} s wall for {res.sim_time_s:.1f} s simulated  "
                  f"success={res.success} cause={res.failure_cause} load={os.getloadavg()[0]:.2f}")
    load_after = os.getloadavg()
    print(f"object: {what}; record={args.record}")
    for k, st in enumerate(settings):
        med = statistics.median(times[k])
        rows.append(med)
        print(f"[{st or 'default'}] median wall time of one handover: {med:.2f} s (min {min(times[k]):.2f}, "
              f"max {max(times[k]):.2f}); real-time factor {statistics.median(sims[k]) / med:.1f}x")
    print(f"load before {tuple(round(x, 2) for x in load_before)}, after {tuple(round(x, 2) for x in load_after)}; "
          f"{os.cpu_count()} cores")
    print(f"target <= 3 s (first setting): {'met' if rows[0] <= 3.0 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
