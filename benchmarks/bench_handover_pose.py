"""CPU time of the handover-pose stage (stage 6) and what its reachability check costs, side by side.

For every freshly generated scene (the service benchmark's six classes, ``--seeds``) the warm pipeline
runs once; the handover stage's inputs are kept and the stage (:func:`llm_handover.pipeline.run.plan_handover`)
is re-run with each reachability variant, in one process, alternating:

* ``full-ik``: every candidate checked by :meth:`Panda.ik` (PyBullet's IK, then bounded least-squares
  restarts) -- the check before this benchmark was written;
* ``quick+ik``: :meth:`PandaKinematics.reachable` -- :meth:`Panda.quick_ik` first, :meth:`Panda.ik` only
  when it finds nothing (the default).

Printed per variant: median / mean / max main-thread CPU of the stage (``time.thread_time``, which other
processes' load does not inflate much), IK checks per handover, reachable plans, and how far the chosen
handover orientation moved from ``full-ik``'s (degrees) -- with the machine load.

    PYTHONPATH=$PWD/src python3 benchmarks/bench_handover_pose.py --seeds 4101,4102 --repeats 3
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="4101,4102", help="comma-separated scene seeds (use fresh ones)")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs of the stage per scene and variant")
    args = ap.parse_args(argv)

    import numpy as np

    from llm_handover.cli.demo import _DEFAULT_TASKS
    from llm_handover.core.transforms import rotation_angle_deg
    from llm_handover.datasets import make_scene
    from llm_handover.llm import make_reasoner
    from llm_handover.pipeline import PipelineConfig, run_pipeline
    from llm_handover.pipeline import run as R

    classes = ("hammer", "mug", "knife", "screwdriver", "spoon", "bottle")
    cfg, reasoner = PipelineConfig(write_artifacts=False), make_reasoner(None)
    captured: list[tuple] = []
    plan_handover = R.plan_handover

    def capture(*a, **k):
        captured.append((a, k))
        return plan_handover(*a, **k)

    R.plan_handover = capture
    scenes = []
    for seed in (int(s) for s in args.seeds.split(",") if s.strip()):
        for i, cls in enumerate(classes):
            frame = make_scene(cls, instance=i % 5, pose=i % 3, seed=seed).scene.frame
            n = len(captured)
            try:
                run_pipeline(frame, _DEFAULT_TASKS[cls], cls, cfg, reasoner=reasoner)
            except Exception as e:  # noqa: BLE001 - a scene the pipeline rejects has no handover stage
                print(f"# {cls}/{seed}: {type(e).__name__}: {' '.join(str(e).split())[:100]}")
            if len(captured) > n:
                scenes.append((f"{cls}/{seed}", captured[-1]))
    R.plan_handover = plan_handover
    kin = R._KINEMATICS
    quick = kin.reachable
    calls = {"n": 0}

    def counted(f):
        def g(T):
            calls["n"] += 1
            return f(T)
        return g

    variants = {"full-ik": counted(kin.panda.reachable), "quick+ik": counted(quick)}
    rows = {v: {"cpu": [], "checks": [], "reachable": 0, "moved": []} for v in variants}
    print(f"# {len(scenes)} handovers; {os.popen('uptime').read().strip()}")
    for name, (a, k) in scenes:
        poses, checks = {}, {}
        for _ in range(args.repeats):
            for v, f in variants.items():
                kin.reachable = f
                calls["n"] = 0
                t0 = time.thread_time()
                plan = R.plan_handover(*a, **k)
                rows[v]["cpu"].append((time.thread_time() - t0) * 1e3)
                poses[v], checks[v] = np.asarray(plan.gripper2world), calls["n"]
        kin.reachable = quick
        for v in variants:
            moved = rotation_angle_deg(poses["full-ik"][:3, :3].T @ poses[v][:3, :3])
            rows[v]["moved"].append(moved)
            rows[v]["checks"].append(checks[v])
            rows[v]["reachable"] += int(kin.panda.reachable(poses[v]))  # the chosen pose, by the full check
            if moved > 0.01:
                print(f"# {name}: {v} chose an orientation {moved:.1f} deg from full-ik's "
                      f"({checks['full-ik']} vs {checks[v]} IK checks)")
    print("\n| variant | handovers | stage CPU median ms | mean ms | max ms | IK checks mean | chosen pose reachable | "
          "moved > 0.01 deg from full-ik | max deg |")
    print("|---|---|---|---|---|---|---|---|---|")
    for v, r in rows.items():
        cpu = r["cpu"]
        print(f"| {v} | {len(scenes)} | {statistics.median(cpu):.1f} | {statistics.mean(cpu):.1f} | {max(cpu):.1f} | "
              f"{statistics.mean(r['checks']):.2f} | {r['reachable']}/{len(scenes)} | {sum(m > 0.01 for m in r['moved'])} | {max(r['moved']):.2f} |")
    print(f"\n# end: {os.popen('uptime').read().strip()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
