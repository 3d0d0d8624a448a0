"""The handover evaluation judges the human *region* (issue 6: a stapler's upper arm -> its free front
half) and, in pipeline mode, re-selects the next candidate when the pre-execution motion check fails."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pybullet")


def _case(obj: str, task: str, k: int):
    from llm_handover.core.catalog import PAPER_PAIRS
    from llm_handover.evaluation.handover import build_cases

    pair = next(p for p in PAPER_PAIRS if (p.object, p.task) == (obj, task))
    return build_cases([pair], k + 1, None, 0)[k]


def test_region_is_the_front_half_of_the_stapler_arm_and_absent_elsewhere():
    from llm_handover.core.transforms import invert_transform, transform_points
    from llm_handover.datasets import make_scene
    from llm_handover.evaluation.handover import gt_human_region_world
    from llm_handover.simulation import as_sim_object
    from llm_handover.simulation.execute import part_points_object

    st = as_sim_object(make_scene("stapler", instance=0, pose=0, seed=0))
    region = gt_human_region_world(st, "stapler", "upper arm")
    arm = part_points_object(st, "upper arm")
    assert region is not None and 0.3 * len(arm) < len(region) < 0.7 * len(arm)
    x_region = transform_points(invert_transform(st.object2world), region)[:, 0]
    assert x_region.min() >= 0.5 * (arm[:, 0].min() + arm[:, 0].max()) - 1e-9  # the end away from the hinge
    mug = as_sim_object(make_scene("mug", instance=0, pose=0, seed=0))
    assert gt_human_region_world(mug, "mug", "handle") is None


def test_gt_stapler_handover_succeeds_when_judged_on_the_region():
    """Judged on the whole upper arm no base grasp leaves 2 cm (the arm lies 5-8 mm above the base); the
    person's region (the free half) is cleared by a grasp at the hinge end."""
    from llm_handover.evaluation.handover import gt_human_region_world, run_gt_case
    from llm_handover.simulation import PandaKinematics, SimulationConfig, settled_object
    from llm_handover.simulation.execute import gripper_clearance_at

    case = _case("stapler", "staple", 0)
    cfg = SimulationConfig()
    loaded = case.load()
    with PandaKinematics(cfg) as kin:
        rec = run_gt_case(case, loaded, True, cfg, kin, 0)
    assert rec.success, rec.detail
    assert rec.clearance_m >= 0.02 and rec.facing_angle_deg <= 45.0
    # the whole arm would still be blocked by the same kind of grasp: the region is what makes it pass
    obj = settled_object(loaded, cfg)
    from llm_handover.core.transforms import transform_points
    from llm_handover.simulation.execute import part_points_object

    whole = transform_points(obj.object2world, part_points_object(obj, "upper arm"))
    region = gt_human_region_world(obj, "stapler", "upper arm")
    from llm_handover.evaluation.handover import gt_grasp

    with PandaKinematics(cfg) as kin:
        g = gt_grasp(obj, "upper arm", "base", kin, human_points_world=region)
    assert gripper_clearance_at(region, g.pose, g.width) >= 0.025
    assert gripper_clearance_at(whole, g.pose, g.width) < 0.02


def test_pipeline_mode_tries_the_next_candidate_after_a_failed_motion_check(monkeypatch):
    """When the pre-execution motion check of the selector's grasp fails (here forced on the first
    attempt: an approach colliding with the side the camera did not see), pipeline mode executes the
    selector's next choice and records the first one; without fallbacks the failure stands."""
    import dataclasses

    import llm_handover.simulation as sim
    from llm_handover.evaluation.handover import run_pipeline_case
    from llm_handover.simulation import PandaKinematics, SimulationConfig

    real = sim.simulate_handover
    calls = {"n": 0, "centers": []}

    def first_collides(obj, grasp_world, *a, **k):
        calls["n"] += 1
        calls["centers"].append(np.asarray(grasp_world.center))
        res = real(obj, grasp_world, *a, **k)
        if calls["n"] == 1:
            return dataclasses.replace(res, success=False, failure_cause="motion_failure",
                                       message="the approach to the grasp collides: panda_rightfinger (forced)")
        return res

    monkeypatch.setattr(sim, "simulate_handover", first_collides)
    case = _case("hammer", "hammer a nail", 0)
    cfg = SimulationConfig()
    loaded = case.load()
    with PandaKinematics(cfg) as kin:
        first = run_pipeline_case(case, loaded, True, cfg, kin, 0, max_fallbacks=0)
        assert first.cause == "motion_failure" and first.fallbacks == 0 and not first.first_choice
        calls["n"], calls["centers"] = 0, []
        retried = run_pipeline_case(case, loaded, True, cfg, kin, 0)
    assert retried.fallbacks == 1 and calls["n"] == 2
    assert np.linalg.norm(calls["centers"][0] - calls["centers"][1]) > 1e-6  # another candidate ran
    assert retried.first_choice["index"] >= 0 and "collides" in retried.first_choice["motion_failure"]
    assert retried.cause != "motion_failure"
    assert np.isfinite(retried.clearance_m)
