"""Contact and planning details of the simulated Panda that decide handovers: the per-object grasp
force, the fully open approach when the nominal opening lands on the object, the pad's tilt resistance
(a heavy pan held at its rim stays upright), and the GT-mode grasp rule on a complete surface."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from llm_handover.core.transforms import transform_from
from llm_handover.core.types import Grasp, HandoverPlan

pytest.importorskip("pybullet")


def _top_down(center, closing=(0.0, 1.0, 0.0)) -> np.ndarray:
    z = np.array([0.0, 0.0, -1.0])
    y = np.asarray(closing, float)
    return transform_from(np.column_stack([np.cross(y, z), y, z]), center)


def test_grasp_force_scales_with_mass_within_the_franka_range():
    from llm_handover.simulation import SimulationConfig

    cfg = SimulationConfig()
    assert cfg.grasp_force_n(0.03) == pytest.approx(cfg.finger_force_n)
    assert cfg.grasp_force_n(0.2) == pytest.approx(40.0)  # 200 N/kg
    assert cfg.grasp_force_n(0.4) == pytest.approx(70.0)
    assert cfg.grasp_force_n(5.0) == pytest.approx(70.0)  # datasheet: 70 N continuous
    assert cfg.with_overrides({"max_grasp_force_n": 140.0}).grasp_force_n(5.0) == pytest.approx(140.0)


def _wide_box():
    from llm_handover.simulation import SimObject

    body = trimesh.creation.box([0.05, 0.06, 0.05])
    body.apply_translation([0.0, 0.0, 0.025])
    tag = trimesh.creation.box([0.01, 0.01, 0.01])
    tag.apply_translation([0.0, 0.0, 0.055])
    return SimObject({"body": body, "tag": tag}, np.eye(4), "box", scene_id="wide_box")


@pytest.mark.parametrize("full_open", [True, False])
def test_approach_opens_fully_when_the_object_is_wider_than_the_grasp_assumed(full_open):
    """A 6 cm box grasped as if 3 cm wide (its far side unseen): jaws opened 1 cm beyond 3 cm land on it;
    fully open (8 cm) they clear it, close on the real width and hold."""
    from llm_handover.simulation import SimulationConfig, simulate_handover

    g = Grasp(_top_down([0.0, 0.0, 0.03]), width=0.03, frame="world")
    plan = HandoverPlan(grasp=g, gripper2world=transform_from(g.pose[:3, :3], (0.05, 0.0, 0.40)))
    cfg = SimulationConfig(approach_full_open=full_open)
    r = simulate_handover(_wide_box(), g, plan, "tag", config=cfg, robot_part="body")
    if full_open:
        assert r.failure_cause != "motion_failure", r.message
        assert r.held_s == pytest.approx(2.0)
    else:
        assert r.failure_cause == "motion_failure"
        assert "finger" in r.message and "object" in r.message


def test_planning_error_names_the_colliding_link():
    from llm_handover.errors import MotionPlanningError
    from llm_handover.simulation import SimulationConfig, simulate_handover

    g = Grasp(_top_down([0.0, 0.0, 0.03]), width=0.03, frame="world")
    plan = HandoverPlan(grasp=g, gripper2world=transform_from(g.pose[:3, :3], (0.05, 0.0, 0.40)))
    r = simulate_handover(_wide_box(), g, plan, "tag", config=SimulationConfig(approach_full_open=False),
                          robot_part="body")
    assert r.failure_cause == "motion_failure"
    # the typed error carries the link so the planner knows re-solving the arm cannot help
    from llm_handover.simulation import world as W
    from llm_handover.simulation.panda import Panda

    world = W.build_world(SimulationConfig())
    try:
        body = W.build_object_body(world.client, _wide_box().part_meshes, np.eye(4), SimulationConfig(), "box")
        panda = Panda(world)
        from llm_handover.simulation.execute import grasptarget_from_grasp

        q = panda.ik(grasptarget_from_grasp(g.pose)).q
        with pytest.raises(MotionPlanningError) as ei:
            panda.check_path_free([q], 0.025, {"object": body.body_id}, "approach")
        assert getattr(ei.value, "link", "") in ("panda_leftfinger", "panda_rightfinger")
    finally:
        world.close()


@pytest.fixture(scope="module")
def pan_case():
    from llm_handover.datasets import make_scene
    from llm_handover.evaluation.handover import _plan_for, _sample_parts_world, _sim_checks, gt_grasp
    from llm_handover.simulation import PandaKinematics, SimulationConfig, as_sim_object

    obj = as_sim_object(make_scene("pan", instance=0, pose=0, seed=0))
    cfg = SimulationConfig()
    with PandaKinematics(cfg) as kin:
        g = gt_grasp(obj, "handle", "body", kin)
        P, _, L, names = _sample_parts_world(obj, n_per_part=300)
        centers = {n: P[L == i].mean(axis=0) for i, n in enumerate(names)}
        plan = _plan_for(g, obj, centers, "handle", "body", "pan", True, cfg, kin).plan
    return obj, g, plan, _sim_checks("pan", "handle")


def test_gt_grasp_on_a_complete_surface_lies_off_the_human_part(pan_case):
    from llm_handover.simulation.execute import gripper_clearance_at, part_points_object
    from llm_handover.core.transforms import transform_points

    obj, g, _, _ = pan_case
    handle_world = transform_points(obj.object2world, part_points_object(obj, "handle"))
    assert gripper_clearance_at(handle_world, g.pose, g.width) >= 0.025


def test_heavy_pan_held_at_its_rim_stays_upright_only_with_pad_tilt_resistance(pan_case):
    """A 0.7 kg pan pinched at its rim, presented level: the pads' area contact (rolling friction) keeps
    it within the 15 deg limit (5 deg after the velocity-limited carry); point contacts alone let it pivot
    about 7 deg further in the grip (25-50 deg before the solver levelled containers exactly)."""
    from llm_handover.simulation import SimulationConfig, simulate_handover

    obj, g, plan, checks = pan_case
    tilts = {}
    for rolling in (True, False):
        cfg = SimulationConfig() if rolling else SimulationConfig(finger_rolling_friction=0.0)
        r = simulate_handover(obj, g, plan, "handle", config=cfg, robot_part="body", **checks)
        assert r.mass_kg > 0.5
        tilts[rolling] = next(c.value_deg for c in r.constraints if c.name == "upright")
        if rolling:
            assert r.success, r.message
    assert tilts[True] < 10.0
    assert tilts[False] > tilts[True] + 4.0, tilts


def test_settled_object_is_where_the_hull_body_rests():
    """A dataset pose that tips on the convex-hull body (toothbrush 3 lies on its side): the settled pose
    differs from it, and simulating from the settled pose barely moves."""
    from llm_handover.datasets import make_scene
    from llm_handover.simulation import SimulationConfig, as_sim_object, settled_object
    from llm_handover.simulation import world as W

    obj = as_sim_object(make_scene("toothbrush", instance=3, pose=0, seed=0))
    cfg = SimulationConfig()
    rested = settled_object(obj, cfg)

    def angle(a, b):
        return float(np.degrees(np.arccos(np.clip((np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2, -1, 1))))

    assert angle(rested.object2world, obj.object2world) > 5.0
    world = W.build_world(cfg)
    try:
        body = W.build_object_body(world.client, rested.part_meshes, rested.object2world, cfg, "toothbrush",
                                   com_object=rested.com_object)
        W.settle(world, body, cfg)
        assert angle(W.object_pose(world.client, body), rested.object2world) < 3.0
    finally:
        world.close()


def test_a_grasp_that_closes_on_air_is_a_retryable_grasp_check_failure():
    """The jaws close 4 cm beside a box: no finger touches it and it has not moved, so the failure
    (grasp_slip_drop) is marked retryable -- another candidate can be tried; one on the box holds."""
    from llm_handover.simulation import SimulationConfig, simulate_handover

    cfg = SimulationConfig()
    miss = Grasp(_top_down([0.0, 0.075, 0.03]), width=0.02, frame="world")
    plan = HandoverPlan(grasp=miss, gripper2world=transform_from(miss.pose[:3, :3], (0.05, 0.0, 0.40)))
    r = simulate_handover(_wide_box(), miss, plan, "tag", config=cfg)
    assert r.failure_cause == "grasp_slip_drop" and r.retryable
    assert "does not touch" in r.message and "another grasp can be tried" in r.message
    assert r.to_json()["retryable"] is True
    hit = Grasp(_top_down([0.0, 0.0, 0.03]), width=0.06, frame="world")
    ok = simulate_handover(_wide_box(), hit, HandoverPlan(grasp=hit, gripper2world=transform_from(
        hit.pose[:3, :3], (0.05, 0.0, 0.40))), "tag", config=cfg)
    assert ok.held_s >= 2.0 and not ok.retryable and "retryable" not in ok.to_json()
