"""Send a scene folder to a running ``llm-handover serve`` and print the chosen grasp.

    llm-handover serve &                                   # http://127.0.0.1:8080
    python examples/handover_client.py ../shared/ext/real_rgbd/mug_2 \
        "Give me the mug, I would like to drink some water." --object mug

The bearer token, when the server has one, is read from LLM_HANDOVER_API_TOKEN.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from llm_handover.client import HandoverClient, ServiceRequestError


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", help="scene folder: color.png, depth.png|depth.npy, intrinsics.json[, camera_pose.json]")
    ap.add_argument("task", help='e.g. "hand me the hammer, I want to hit a nail"')
    ap.add_argument("--object", default=None)
    ap.add_argument("--url", default="http://127.0.0.1:8080")
    ap.add_argument("--simulate", action="store_true")
    args = ap.parse_args(argv)
    with HandoverClient(args.url) as client:
        try:
            r = client.handover_scene(args.scene, args.task, args.object, simulate=args.simulate)
        except ServiceRequestError as e:
            print(f"error: {e}", file=sys.stderr)
            return e.exit_code
    g = r.grasp
    print(f"{r.object}: human holds the {r.reasoning.human_grasp_part}, robot grasps the {r.reasoning.robot_grasp_part}")
    print(f"grasp (candidate {g.index} of {g.n_candidates}, on {g.part}), width {g.width * 100:.1f} cm, grasp2cam:")
    print(np.array2string(np.asarray(g.pose), precision=4, suppress_small=True))
    if r.handover_pose is not None:
        print("handover pose (gripper2world):")
        print(np.array2string(np.asarray(r.handover_pose), precision=4, suppress_small=True))
    if r.simulation is not None:
        print(f"simulation: {'success' if r.simulation.success else 'failed: ' + str(r.simulation.failure_cause)}")
    print(f"server time {r.timings_ms.get('total', 0):.0f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
