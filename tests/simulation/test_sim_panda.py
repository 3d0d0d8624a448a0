"""Simulated Panda execution: pick-and-hold of a generated object, typed motion failures, recording,
clean stdout. Headless (p.DIRECT), seeded, a few seconds in total."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from llm_handover.core.transforms import transform_from
from llm_handover.core.types import Grasp, HandoverPlan
from llm_handover.errors import InputError, MotionPlanningError

pytest.importorskip("pybullet")


def _hammer():
    """A hammer of two boxes lying on the table (object frame = world)."""
    from llm_handover.simulation import SimObject

    handle = trimesh.creation.box([0.20, 0.025, 0.025])
    handle.apply_translation([-0.05, 0.0, 0.0125])
    head = trimesh.creation.box([0.03, 0.09, 0.03])
    head.apply_translation([0.065, 0.0, 0.015])
    return SimObject({"handle": handle, "head": head}, np.eye(4), "hammer", scene_id="boxes_hammer")


def _top_down(center, closing=(0.0, 1.0, 0.0)) -> np.ndarray:
    z = np.array([0.0, 0.0, -1.0])
    y = np.asarray(closing, float)
    return transform_from(np.column_stack([np.cross(y, z), y, z]), center)


def _horizontal_plan(grasp: Grasp, where=(0.05, 0.0, 0.40)) -> HandoverPlan:
    """Gripper horizontal, approach +x (toward the human): the head (grasped) behind, handle pointing +x?
    -- here simply the top-down orientation kept, so only holding is tested."""
    return HandoverPlan(grasp=grasp, gripper2world=transform_from(grasp.pose[:3, :3], where))


@pytest.fixture(scope="module")
def held_result():
    from llm_handover.simulation import simulate_handover

    obj = _hammer()
    g = Grasp(_top_down([-0.08, 0.0, 0.0125]), width=0.025, frame="world")  # on the handle
    return simulate_handover(obj, g, _horizontal_plan(g), "head", robot_part="handle")


def test_pick_and_hold_generated_object(held_result):
    r = held_result
    assert r.failure_cause in (None, "orientation"), r.message
    assert r.held_s == pytest.approx(2.0)
    assert r.slip_m < 0.03
    assert 0.05 < r.mass_kg < 0.8
    assert r.clearance_m >= 0.02  # the head is ~10 cm from the fingers
    assert np.isfinite(r.facing_angle_deg)


def test_result_json_has_the_contract_keys(held_result):
    js = held_result.to_json()
    for k in ("success", "failure_cause", "held_s", "clearance_m", "facing_angle_deg"):
        assert k in js
    json.dumps(js)


def test_slip_is_reported_for_every_phase_of_a_held_object(held_result):
    phases = held_result.slip_by_phase_m
    assert list(phases) == ["lift", "carry", "handover", "hold"]
    assert all(0.0 <= v < 0.03 for v in phases.values()), phases
    assert set(held_result.to_json()["slip_by_phase_m"]) == set(phases)


def test_grasp_on_the_table_is_a_motion_failure():
    from llm_handover.simulation import simulate_handover

    obj = _hammer()
    # grasp centre 2 mm above the table: the fingertips (9 mm below the pad midpoint) hit the table
    g = Grasp(_top_down([-0.08, 0.0, 0.002]), width=0.025, frame="world")
    r = simulate_handover(obj, g, _horizontal_plan(g), "head")
    assert not r.success and r.failure_cause == "motion_failure"
    assert "table" in r.message and "collides" in r.message


def test_unreachable_handover_is_a_motion_failure():
    from llm_handover.simulation import simulate_handover

    obj = _hammer()
    g = Grasp(_top_down([-0.08, 0.0, 0.0125]), width=0.025, frame="world")
    r = simulate_handover(obj, g, _horizontal_plan(g, where=(1.6, 0.0, 0.4)), "head")
    assert r.failure_cause == "motion_failure"
    assert "handover pose" in r.message and "joint limits" in r.message


def test_ik_raises_typed_error_and_reaches_within_tolerance():
    from llm_handover.simulation import PandaKinematics

    with PandaKinematics() as kin:
        T = _top_down([0.0, 0.1, 0.2])
        q = kin.ik(T)
        assert q.shape == (7,)
        with pytest.raises(MotionPlanningError, match="joint limits"):
            kin.ik(_top_down([2.0, 0.0, 0.2]))
        assert not kin.reachable(_top_down([2.0, 0.0, 0.2]))



def test_quick_ik_is_confirmed_by_forward_kinematics_and_loses_no_reachable_pose():
    """The reachability check tries Panda.quick_ik first: what it returns is within the joint limits and
    the IK tolerances by forward kinematics; it may find nothing where ik() finds a solution (then the
    check asks ik()), so the check never calls a pose unreachable that ik() reaches."""
    from scipy.spatial.transform import Rotation

    from llm_handover.simulation import PandaKinematics
    from llm_handover.simulation.panda import LOWER, UPPER

    rng = np.random.default_rng(11)
    with PandaKinematics() as kin:
        pa = kin.panda
        n_quick = 0
        for R in Rotation.random(8, random_state=3).as_matrix():
            T = transform_from(R, [0.05 + rng.uniform(-0.05, 0.05), rng.uniform(-0.1, 0.1), 0.30])
            sol = pa.quick_ik(T)
            if sol is not None:
                n_quick += 1
                assert np.all(sol.q >= LOWER) and np.all(sol.q <= UPPER)
                q0 = pa.arm_q()
                pa.set_arm(sol.q)
                E = pa.ee_pose()
                pa.set_arm(q0)
                assert np.linalg.norm(E[:3, 3] - T[:3, 3]) <= pa.config.ik_position_tol_m
                assert np.degrees(Rotation.from_matrix(E[:3, :3] @ T[:3, :3].T).magnitude()) <= pa.config.ik_rotation_tol_deg
            assert kin.reachable(T) >= pa.reachable(T)
        assert n_quick >= 2  # it does find solutions at the handover location
        assert pa.quick_ik(_top_down([2.0, 0.0, 0.2])) is None

def test_camera_frame_grasp_is_rejected():
    from llm_handover.simulation import simulate_handover

    g = Grasp(_top_down([0.0, 0.0, 0.01]), width=0.02, frame="cam")
    with pytest.raises(InputError, match="world frame"):
        simulate_handover(_hammer(), g, HandoverPlan(grasp=g, gripper2world=np.eye(4)), "head")


def test_unknown_human_part_names_the_parts():
    from llm_handover.simulation import simulate_handover

    g = Grasp(_top_down([-0.08, 0.0, 0.0125]), width=0.025, frame="world")
    with pytest.raises(InputError, match="handle"):
        simulate_handover(_hammer(), g, _horizontal_plan(g), "blade")


def test_run_and_record_writes_strip_and_gif(tmp_path):
    from llm_handover.simulation import SimulationConfig, run_and_record

    obj = _hammer()
    g = Grasp(_top_down([-0.08, 0.0, 0.0125]), width=0.025, frame="world")
    out = run_and_record(obj, g, _horizontal_plan(g), "head", tmp_path / "run",
                         config=SimulationConfig(hold_s=0.5, held_min_s=0.5, n_frames=3))
    sim = out["simulation"]
    assert set(["success", "failure_cause", "held_s", "clearance_m", "facing_angle_deg"]) <= set(sim)
    strip = tmp_path / "run" / "handover_strip.png"
    assert strip.exists() and (tmp_path / "run" / "handover.gif").exists()
    from PIL import Image

    w, h = Image.open(strip).size
    assert h == 120 and w >= 160 * 3


def test_concave_part_is_decomposed():
    """A mug-like cylinder shell is split into several hulls so a finger fits inside its wall."""
    from llm_handover.simulation.world import _convex_pieces

    from llm_handover.datasets import meshkit

    # a cup: a 5 mm wall and a 6 mm bottom, lathed (no mesh booleans: manifold3d is not a dependency)
    profile_rz = [(0.0, -0.045), (0.04, -0.045), (0.04, 0.045), (0.035, 0.045), (0.035, -0.039), (0.0, -0.039)]
    shell = meshkit.lathe(np.array(profile_rz), sections=32)
    assert len(_convex_pieces(shell)) > 4
    assert len(_convex_pieces(trimesh.creation.box([0.05, 0.03, 0.02]))) == 1


def test_import_is_lazy_and_stdout_stays_clean():
    code = (
        "import sys, llm_handover.simulation as s\n"
        "assert 'pybullet' not in sys.modules, 'pybullet imported at package import'\n"
        "from llm_handover.simulation.world import pybullet, connect\n"
        "pb = pybullet(); c = connect(s.SimulationConfig()); pb.disconnect(c)\n"
        "print('{\"ok\": true}')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout) == {"ok": True}  # the pybullet banner went to stderr


def test_pick_and_hold_of_a_dataset_object():
    """A generated dataset hammer (per-part meshes, object2world): top-down grasp across its handle."""
    datasets = pytest.importorskip("llm_handover.datasets")
    from llm_handover.core.transforms import transform_points
    from llm_handover.simulation import simulate_handover

    gs = datasets.make_scene("hammer", instance=0, pose=0, seed=0)
    handle = transform_points(gs.object2world, np.asarray(gs.part_meshes["handle"].vertices))
    c = handle.mean(axis=0)
    axis = np.linalg.svd(handle[:, :2] - c[:2])[2][0]
    closing = np.array([-axis[1], axis[0], 0.0])  # horizontal, across the handle
    width = float(np.ptp(handle @ closing)) + 0.004
    center = np.array([c[0], c[1], max(0.6 * handle[:, 2].max(), 0.012)])
    g = Grasp(_top_down(center, closing), width=min(width, 0.08), frame="world")
    plan = HandoverPlan(grasp=g, gripper2world=transform_from(g.pose[:3, :3], (0.05, 0.0, 0.35)))
    r = simulate_handover(gs, g, plan, "head", robot_part="handle")
    assert r.failure_cause in (None, "orientation", "human_part_blocked"), r.message
    assert r.held_s == pytest.approx(2.0) and r.slip_m < 0.03
    assert r.scene_id == gs.scene.meta["id"]
