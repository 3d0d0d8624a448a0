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


def test_only_an_object_that_settles_far_from_where_it_was_seen_is_held_there():
    """``hold_if_settle_deg``: the object settles as usual; only when its hull body comes to rest more
    than that far from the seen pose is it put back and held until the fingers close."""
    from llm_handover.datasets import make_scene
    from llm_handover.evaluation.handover import gt_grasp
    from llm_handover.handover import HandoverConfig, handover_pose
    from llm_handover.simulation import PandaKinematics, SimulationConfig, as_sim_object, simulate_handover

    # seed-7 spoon 1, pose 1 rests tilted on its bowl and handle end; its hull body rolls about 35 deg
    # flat, which turns a grasp planned on the seen pose into the table
    obj = as_sim_object(make_scene("spoon", instance=1, pose=1, seed=7))
    cfg = SimulationConfig()
    with PandaKinematics(cfg) as kin:
        g = gt_grasp(obj, "handle", "bowl", kin)
    plan = handover_pose(g, g.center + np.array([0.1, 0, 0]), g.center, HandoverConfig())
    runs = {deg: simulate_handover(obj, g, plan, "handle", config=cfg.with_overrides({"hold_if_settle_deg": deg}),
                                   robot_part="bowl") for deg in (0.0, 20.0, 40.0)}
    for r in runs.values():  # the settling is measured (and reported) in every case
        assert r.settle_rotation_deg > 20.0
    free, held, above = runs[0.0], runs[20.0], runs[40.0]
    assert free.failure_cause == "motion_failure"
    assert held.failure_cause != "motion_failure" and held.held_s >= 2.0
    # below the limit nothing changes: the same run as with the option off
    assert (above.success, above.failure_cause, above.message) == (free.success, free.failure_cause, free.message)
