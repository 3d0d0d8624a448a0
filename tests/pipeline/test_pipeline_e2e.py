"""One end-to-end run on a generated scene and on a real capture, through the library and the CLI."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from llm_handover.io import load_scene, save_scene
from llm_handover.pipeline import PipelineConfig, run_pipeline

CONTRACT_KEYS = {"reasoning", "parts", "grasp", "handover_pose", "timings_ms", "llm_calls", "artifacts"}


@pytest.fixture(scope="module")
def hammer_scene_dir(tmp_path_factory):
    from llm_handover.datasets import make_scene

    d = tmp_path_factory.mktemp("scene") / "hammer"
    gen = make_scene("hammer", instance=1, pose=0, seed=3)
    save_scene(gen.scene, d)
    return d


def test_run_on_generated_scene(hammer_scene_dir, tmp_path):
    scene = load_scene(hammer_scene_dir)
    res = run_pipeline(scene, "Hand me the hammer, I want to hit a nail", None, PipelineConfig(), run_dir=tmp_path)
    assert res.object_name == "hammer"
    assert res.reasoning.human_grasp_part == "handle" and res.reasoning.robot_grasp_part == "head"
    assert res.grasp.width <= 0.08 and len(res.candidates) >= 2
    # the chosen grasp is nearer the head's ground-truth mask than the handle's
    uv = scene.frame.intrinsics.project(res.grasp.center[None])[0]
    col, row = int(round(uv[0])), int(round(uv[1]))
    gt = scene.part_masks
    dist = {}
    for name in ("head", "handle"):
        rr, cc = np.nonzero(gt[name].data)
        dist[name] = np.min(np.hypot(rr - row, cc - col))
    assert dist["head"] < dist["handle"]
    assert res.handover is not None
    for k in ("overlay_png", "scene3d_html", "config", "result_json"):
        assert (tmp_path / res.artifacts[k].split("/")[-1]).exists()
    doc = json.loads((tmp_path / "result.json").read_text())
    assert CONTRACT_KEYS <= set(doc)
    cfg = json.loads((tmp_path / "config.json").read_text())
    assert cfg["config"]["seed"] == 0 and "llm-handover" in cfg["versions"]
    assert len(cfg["prompt_hashes"]) == 5 and all(len(h) >= 8 for h in cfg["prompt_hashes"].values())
    assert set(doc["timings_ms"]) >= {"object_segmentation", "task_reasoning", "grasp_generation", "total"}
    # clearance refinement: every listed move gained clearance, and the selector saw each candidate's
    # measured hand clearance (the chosen one keeps the 2 cm rule when any candidate does)
    clear = res.hand_clearances
    assert clear is not None and len(clear) == len(res.candidates)
    for m in doc["grasp"]["clearance_refinement"]:
        assert m["clearance_m"] > m["clearance_before_m"] and 0 <= m["index"] < len(res.candidates)
    if max(clear) >= 0.02:
        assert clear[res.selection.index] >= 0.02
    # the hold model's estimate per candidate reaches result.json, one probability each
    hold = doc["grasp"]["hold_probabilities"]
    assert len(hold) == len(res.candidates) and all(0.0 < p < 1.0 for p in hold)


def test_cli_run_json_is_pure_json(hammer_scene_dir, tmp_path):
    p = subprocess.run(
        [sys.executable, "-m", "llm_handover.cli.main", "run", "--scene", str(hammer_scene_dir),
         "--task", "hand me the hammer, I want to hit a nail", "--out", str(tmp_path / "run"), "--json"],
        capture_output=True, text=True, timeout=300,
    )
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert CONTRACT_KEYS <= set(doc)
    assert np.asarray(doc["grasp"]["pose"]).shape == (4, 4)
    assert {"post_handover_task", "object_parts", "human_grasp_part", "robot_grasp_part"} <= set(doc["reasoning"])


@pytest.mark.realdata
def test_run_on_real_capture(real_rgbd, tmp_path):
    scene = load_scene(real_rgbd / "pan_1")
    res = run_pipeline(scene, "hand me the pan, I want to cook", None, PipelineConfig(), run_dir=tmp_path)
    assert res.object_name == "pan"
    assert res.object_mask.iou(scene.object_mask) > 0.8
    assert res.reasoning.human_grasp_part == "handle"
    assert res.grasp.width <= 0.08
    assert (tmp_path / "overlay.png").exists()


@pytest.mark.parametrize("capture", ["mug_1", "mug_2"])
def test_real_standing_mugs_are_planned_upright(real_rgbd, capture):
    # both real mugs stand on the table; on mug_2 the rim is segmented below the body (the inside's floor),
    # which made the parts' rule call it upside down, and the steep view into it sees the inner wall from
    # rim to floor (its points straddle the centroid): the inner floor (an end face) signs the axis
    from llm_handover.core.transforms import angle_between_deg

    scene = load_scene(real_rgbd / capture)
    res = run_pipeline(scene, "hand me the mug, I want to drink", None, PipelineConfig())
    up = res.up_axis_world
    assert up is not None and angle_between_deg(np.asarray(up), [0.0, 0.0, 1.0]) < 10.0
    assert res.to_json()["container_axis"]["sign_cue"].startswith(("inner wall", "end face"))


def test_hidden_mug_handle_is_kept_clear_and_presented():
    """A mug whose handle is entirely behind its body: the pipeline places the handle from its layout,
    reports the hypothesis, keeps the chosen grasp 2 cm from the true handle and turns the hypothesis
    toward the person."""
    from llm_handover.core.transforms import angle_between_deg, transform_points
    from llm_handover.datasets import make_scene
    from llm_handover.grasping.refine import hand_clearance

    gen = make_scene("mug", instance=0, pose=0, seed=0)
    assert gen.meta["part_visibility"]["handle"] == 0
    res = run_pipeline(gen.scene, "hand me the mug, I want to drink", "mug", PipelineConfig(write_artifacts=False))
    hidden = res.hidden_part
    assert hidden is not None and hidden.name == "handle"
    assert any(s.step == "hidden" and s.part == "handle" for s in res.part_report)
    assert res.to_json()["hidden_part"] == hidden.to_dict()
    assert not any(p.name == "handle" for p in res.parts)  # a hypothesis, not a segmented mask
    from llm_handover.pipeline import summary_lines

    assert any(line.startswith("handle: not seen") for line in summary_lines(res))
    cam2world = np.asarray(gen.scene.frame.cam2world)
    handle_world = transform_points(gen.object2world, np.asarray(gen.part_meshes["handle"].vertices))
    handle_cam = transform_points(np.linalg.inv(cam2world), handle_world)
    assert hand_clearance(res.grasp.pose, res.grasp.width, handle_cam) >= 0.02
    # the handover turns the (true) handle toward the person: from the grasp, it lies toward them
    from llm_handover.handover import HandoverConfig

    assert res.handover is not None
    g_world = res.grasp.transformed(cam2world, "world")
    D = res.handover.gripper2world[:3, :3] @ g_world.pose[:3, :3].T
    offset = D @ (handle_world.mean(axis=0) - g_world.center)
    assert angle_between_deg(offset, HandoverConfig().direction) <= 45.0


def test_the_unseen_back_of_a_standing_bottle_is_completed_for_grasping():
    """A standing bottle is mirrored about a vertical plane behind its seen front (perception.completion):
    the generator gets its back, the run records it, and the hold estimate still reads the observed
    points. A knife lying flat gets no plane (the camera sees the table around it)."""
    from llm_handover.datasets import make_scene

    gen = make_scene("bottle", instance=0, pose=0, seed=0)
    on = PipelineConfig(write_artifacts=False, complete_back=True)
    res = run_pipeline(gen.scene, "hand me the bottle, I want to pour", "bottle", on)
    done = res.completion.to_dict()
    assert done["applied"] and done["n_added"] > 0.1 * done["n_observed"]
    assert res.to_json()["grasp"]["completion"] == done
    from llm_handover.pipeline import summary_lines

    assert any(line.startswith("unseen back: mirrored about the plane") for line in summary_lines(res))
    cloud, _ = res.completion_cloud_cam
    assert len(cloud) == done["n_observed"] + done["n_added"]
    # the added points lie behind the seen surface as the camera looks (farther along their view rays)
    from scipy.spatial import cKDTree

    seen = res.object_segmentation.points_cam
    back = cloud[done["n_observed"]:]
    assert np.median(np.linalg.norm(back, axis=1)) > np.median(np.linalg.norm(seen, axis=1))
    assert np.median(cKDTree(seen).query(back)[0]) > 0.005
    knife = make_scene("knife", instance=0, pose=0, seed=0)
    r2 = run_pipeline(knife.scene, "hand me the knife, I want to cut", "knife", on)
    assert not r2.completion.applied and r2.completion_cloud_cam is None
    off = run_pipeline(gen.scene, "hand me the bottle, I want to pour", "bottle", PipelineConfig(write_artifacts=False))
    assert off.completion is None  # off by default
    assert not any(line.startswith("unseen back") for line in summary_lines(off))
    assert any(line.startswith("unseen back: not completed") for line in summary_lines(r2))
