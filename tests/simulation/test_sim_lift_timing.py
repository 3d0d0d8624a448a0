"""The lift is a straight Cartesian line and is time-scaled to the Panda's joint velocity limits.

The hand-made case is the pipeline grasp of scissor_01_p1 (issue 7): one IK of the lift pose alone landed
on another arm branch (joint 2 moved 5.2 rad in the 0.6 s lift, 16 rad/s), the hand swung 0.4 m up and
around and threw the scissors 3 m ("grasp_slip_drop", slip 3253 mm) although both pads held them well
(contact normals 10 and 12 deg off the closing axis).
"""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover.core.types import Grasp, HandoverPlan

pytest.importorskip("pybullet")

# world-frame grasp and handover pose of scissor_01_p1 (pipeline mode, seed 0), gripper frame
GRASP = [[-0.819304, -0.573359, -1.5e-05, -0.080514], [-0.573359, 0.819304, 3.7e-05, -0.015316],
         [-9e-06, 3.9e-05, -1.0, 0.012528], [0.0, 0.0, 0.0, 1.0]]
HANDOVER = [[-0.998285, -0.054426, 0.021555, 0.05], [-0.054569, 0.998491, -0.006111, 0.0],
            [-0.02119, -0.007277, -0.999749, 0.3], [0.0, 0.0, 0.0, 1.0]]
OBJECT2WORLD = [[-0.854741, 0.51589, -0.057237, 0.003265], [-0.51879, -0.852621, 0.062405, 0.035449],
                [-0.016607, 0.083034, 0.996408, 0.00481], [0.0, 0.0, 0.0, 1.0]]


@pytest.fixture(scope="module")
def scissors():
    from llm_handover.datasets.generator import make_scene
    from llm_handover.simulation import SimObject

    g = make_scene("scissor", instance=1, pose=1, seed=0)
    assert np.allclose(np.asarray(g.object2world), OBJECT2WORLD, atol=1e-5)  # the scene of the case
    # as the evaluation loads the scene folder: parts in file order, centre of mass from the hulls
    return SimObject(part_meshes={k: g.part_meshes[k] for k in sorted(g.part_meshes)},
                     object2world=np.asarray(OBJECT2WORLD), object_class="scissor", scene_id="scissor_01_p1")


def test_timed_duration_stretches_to_the_joint_velocity_limits():
    from llm_handover.simulation.execute import MIN_JERK_PEAK, timed_duration
    from llm_handover.simulation.panda import VELOCITY_LIMITS

    qa = np.zeros(7)
    qb = qa.copy()
    qb[2] = 5.0  # the jump of the case
    T = timed_duration([qa, qb], 0.6)
    assert T == pytest.approx(MIN_JERK_PEAK * 5.0 / VELOCITY_LIMITS[2])
    small = qa.copy()
    small[6] = 0.3
    assert timed_duration([qa, small], 1.2) == 1.2  # slow moves keep their nominal time
    # a path through waypoints: each segment takes 1/k of the time
    path = [qa, qb * 0.5, qb]
    assert timed_duration(path, 0.6) == pytest.approx(MIN_JERK_PEAK * 2 * 2.5 / VELOCITY_LIMITS[2])


def test_path_interp_follows_the_waypoints():
    from llm_handover.simulation.execute import _path_interp

    path = [np.zeros(7), np.r_[1.0, np.zeros(6)], np.r_[1.0, 1.0, np.zeros(5)]]
    qs = np.asarray(_path_interp(path, 200))
    assert np.allclose(qs[-1], path[-1])
    # joint 1 only moves once joint 0 has arrived (piecewise-linear in joint space)
    assert np.all(qs[qs[:, 1] > 1e-9, 0] == pytest.approx(1.0))
    assert np.all(np.diff(qs[:, 0]) >= -1e-12)


def test_the_lift_goes_straight_up(scissors):
    from llm_handover.simulation import SimulationConfig, world as W
    from llm_handover.simulation.execute import _path_interp, grasptarget_from_grasp, plan_motion
    from llm_handover.simulation.panda import Panda

    cfg = SimulationConfig()
    grasp = Grasp(pose=np.asarray(GRASP), width=0.010552, score=0.16, frame="world")
    plan = HandoverPlan(grasp=grasp, gripper2world=np.asarray(HANDOVER), human_part="handles", robot_part="blades")
    # the planned lift: the end effector stays on the vertical line through the grasp
    world = W.build_world(cfg)
    try:
        body = W.build_object_body(world.client, scissors.part_meshes, scissors.object2world, cfg, "scissor")
        panda = Panda(world)
        motion = plan_motion(panda, np.asarray(GRASP), np.asarray(HANDOVER), grasp.width,
                             {"table": world.table_id, "object": body.body_id})
        target = grasptarget_from_grasp(np.asarray(GRASP))
        dev = []
        for q in _path_interp(motion["lift"], 60):
            panda.set_arm(q)
            p = panda.ee_pose()[:3, 3]
            dev.append(np.linalg.norm(p[:2] - target[:2, 3]))
        assert max(dev) < 0.01, f"the lift leaves the vertical by {max(dev) * 1000:.0f} mm"
        steps = np.abs(np.diff(np.asarray(motion["lift"]), axis=0)).max()
        assert steps < 1.0, f"a lift waypoint moves a joint by {steps:.2f} rad"  # the case's jump: 5.2
    finally:
        world.close()


def test_the_scissors_stay_in_the_grip(scissors):
    from llm_handover.simulation import SimulationConfig, simulate_handover

    cfg = SimulationConfig()
    grasp = Grasp(pose=np.asarray(GRASP), width=0.010552, score=0.16, frame="world")
    plan = HandoverPlan(grasp=grasp, gripper2world=np.asarray(HANDOVER), human_part="handles", robot_part="blades")
    res = simulate_handover(scissors, grasp, plan, "handles", config=cfg, robot_part="blades",
                            sharp_parts=("blades",))
    assert res.failure_cause != "grasp_slip_drop", res.message
    assert res.held_s == pytest.approx(cfg.hold_s) and res.slip_m < cfg.slip_max_m


def test_a_planned_lift_is_followed_slide_then_up(scissors):
    """The pipeline's lift plan among neighbours (grasping.lift): the hand follows the planned offsets --
    a 3 cm slide rising 12 mm, then up -- not a lift of the simulation's own; a higher carry raises its top."""
    from llm_handover.simulation import SimulationConfig, world as W
    from llm_handover.simulation.execute import _path_interp, grasptarget_from_grasp, plan_motion, planned_lift_offsets
    from llm_handover.simulation.panda import Panda

    cfg = SimulationConfig()
    path = np.array([[0.0, 0.0, 0.0], [0.0, 0.03, 0.012], [0.0, 0.03, 0.15]])
    offs = planned_lift_offsets(path, 0.025)
    assert np.allclose(offs[-1], path[-1]) and np.max(np.linalg.norm(np.diff(np.vstack([path[:1], offs]), axis=0), axis=1)) <= 0.025
    assert planned_lift_offsets(path, 0.025, height_m=0.25)[-1, 2] == pytest.approx(0.25)
    world = W.build_world(cfg)
    try:
        body = W.build_object_body(world.client, scissors.part_meshes, scissors.object2world, cfg, "scissor")
        panda = Panda(world)
        motion = plan_motion(panda, np.asarray(GRASP), np.asarray(HANDOVER), 0.010552,
                             {"table": world.table_id, "object": body.body_id}, lift_path_world=path)
        start = grasptarget_from_grasp(np.asarray(GRASP))[:3, 3]
        ee = []
        for q in _path_interp(motion["lift"], 60):
            panda.set_arm(q)
            ee.append(panda.ee_pose()[:3, 3] - start)
        ee = np.asarray(ee)
        assert np.linalg.norm(ee[-1] - path[-1]) < 0.01  # ends at the planned top
        # early in the lift the hand has slid sideways while still low (the slide comes first)
        low = ee[ee[:, 2] < 0.03]
        assert low[:, 1].max() > 0.02, low
        assert motion["lift_path_world"] is not None
    finally:
        world.close()
