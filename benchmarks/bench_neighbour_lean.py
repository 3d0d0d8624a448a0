"""Which neighbours lean on the target in the simulation: a diagnosis of lift disturbances.

For each cluttered scene folder, the simulation's world as a handover starts it (every object a free
body, the neighbours come to rest, the target held where the camera saw it): per neighbour, its drift
while settling, the contacts with the target at rest (how many, the mean contact normal from the
neighbour toward the target, their heights), and then -- the target taken out of the world -- how far
that neighbour moves and turns in 2 s. A neighbour that moves past the disturbance limits (2 cm / 15 deg)
without the target was resting *on* it: any lift of the target moves it, whatever the path.

    PYTHONPATH=src python3 benchmarks/bench_neighbour_lean.py SCENE_DIR [SCENE_DIR ...]
"""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path

import numpy as np


def lean_report(scene_dir: Path, after_s: float = 2.0) -> dict:
    from llm_handover.core.transforms import rotation_angle_deg
    from llm_handover.simulation import SimulationConfig, as_sim_object
    from llm_handover.simulation import world as W
    from llm_handover.simulation.execute import _Episode, _place_object

    cfg = SimulationConfig()
    obj = as_sim_object(scene_dir)
    world = W.build_world(cfg, with_human=False)
    try:
        ep = _Episode.start(world, obj, cfg, None, None, {}, 0.0)
        _place_object(ep)
        pb, c = W.pybullet(), ep.c
        rest = [W.object_pose(c, b) for b in ep.neighbours]
        rows = []
        for nb, b, T0 in zip(obj.neighbours, ep.neighbours, rest):
            T1 = np.asarray(nb.object2world, float)
            cps = pb.getClosestPoints(ep.body.body_id, b.body_id, distance=0.003, physicsClientId=c)
            row = {"neighbour": f"{nb.instance_id} ({nb.object_class})",
                   "settle_mm": round(float(np.linalg.norm(T0[:3, 3] - T1[:3, 3])) * 1e3, 1),
                   "settle_deg": round(rotation_angle_deg(T0[:3, :3] @ T1[:3, :3].T), 1), "contacts": len(cps)}
            if cps:
                row["normal_to_target"] = np.round(np.mean([p[7] for p in cps], axis=0), 2).tolist()
                row["contact_z_m"] = [round(min(p[5][2] for p in cps), 3), round(max(p[5][2] for p in cps), 3)]
            rows.append(row)
        if ep.hold_id is not None:
            pb.removeConstraint(ep.hold_id, physicsClientId=c)
        pb.resetBasePositionAndOrientation(ep.body.body_id, [5.0, 5.0, 1.0], [0, 0, 0, 1], physicsClientId=c)
        pb.changeDynamics(ep.body.body_id, -1, mass=0, physicsClientId=c)
        world.step(int(after_s / cfg.time_step))
        for row, b, T0 in zip(rows, ep.neighbours, rest):
            T = W.object_pose(c, b)
            row["without_target_mm"] = round(float(np.linalg.norm(T[:3, 3] - T0[:3, 3])) * 1e3, 1)
            row["without_target_deg"] = round(rotation_angle_deg(T[:3, :3] @ T0[:3, :3].T), 1)
            row["leans_on_target"] = (row["without_target_mm"] > cfg.neighbour_max_shift_m * 1e3
                                      or row["without_target_deg"] > cfg.neighbour_max_turn_deg)
        return {"scene": scene_dir.name, "target": obj.object_class, "neighbours": rows}
    finally:
        world.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenes", type=Path, nargs="+")
    a = ap.parse_args()
    print(subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())
    for d in a.scenes:
        print(json.dumps(lean_report(d)), flush=True)


if __name__ == "__main__":
    main()
