"""``hold_object_until_grasp``: the object stays where it was placed (seen) until the fingers close,
instead of settling onto its simulated hulls first."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pybullet")


def test_a_rolling_knife_stays_put_until_grasped_and_is_then_held():
    from llm_handover.datasets import make_scene
    from llm_handover.evaluation.handover import gt_grasp
    from llm_handover.handover import HandoverConfig, handover_pose
    from llm_handover.simulation import PandaKinematics, SimulationConfig, as_sim_object, simulate_handover

    # seed-7 knife 2, pose 2: its hull body rolls about 14 deg from the rendered pose when let settle
    obj = as_sim_object(make_scene("knife", instance=2, pose=2, seed=7))
    cfg = SimulationConfig()
    with PandaKinematics(cfg) as kin:
        g = gt_grasp(obj, "blade", "handle", kin)  # planned on the placed (seen) pose
    plan = handover_pose(g, g.center + np.array([0.1, 0, 0]), g.center, HandoverConfig())
    free = simulate_handover(obj, g, plan, "blade", config=cfg, robot_part="handle")
    held = simulate_handover(obj, g, plan, "blade", config=cfg.with_overrides({"hold_object_until_grasp": True}),
                             robot_part="handle")
    assert free.settle_rotation_deg > 5.0
    assert held.settle_rotation_deg < 0.5
    assert held.held_s >= 2.0 and held.failure_cause != "motion_failure"
