"""The golden runs: which scenes, which task, which configuration, and what is compared.

Shared by ``test_golden.py`` (compares) and ``record.py`` (records). Every backend and tuned choice is
pinned here explicitly, so a change of a *default* elsewhere does not move the golden values; a change of
behaviour under these pinned choices does, and must be re-recorded on purpose (see ``record.py``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[2]
SHARED_EXT = Path(os.environ.get("LLM_HANDOVER_SHARED_EXT", REPO.parent / "shared" / "ext"))
VALUES = HERE / "values.json"
MASKS = HERE / "masks.npz"

#: the stated tolerances (a pure refactor reproduces the values to float rounding)
TOL_TRANSLATION_M = 1e-3  # grasp centre / handover position
TOL_ROTATION_DEG = 1.0  # grasp / handover orientation
TOL_WIDTH_M = 1e-3  # gripper opening
MIN_MASK_IOU = 0.99  # every perceived part mask and the object mask

#: the generated scenes: one per class (12 distinct objects) with the paper's task for it, plus the
#: unconventional screwdriver-as-hammer pair; the seed is fixed so the scenes are the same on every run
GEN_SEED = 7
GENERATED: tuple[tuple[str, int, int, str], ...] = (
    ("bottle", 0, 0, "hand me the bottle, I want to pour"),
    ("hammer", 1, 0, "hand me the hammer, I want to hammer a nail"),
    ("knife", 0, 1, "hand me the knife, I want to cut"),
    ("mug", 1, 0, "hand me the mug, I want to drink"),
    ("pan", 0, 0, "hand me the pan, I want to cook"),
    ("plier", 0, 1, "hand me the plier, I want to pinch"),
    ("scissor", 1, 0, "hand me the scissors, I want to cut"),
    ("screwdriver", 0, 0, "hand me the screwdriver, I want to screw"),
    ("screwdriver", 1, 1, "hand me the screwdriver, I want to hammer"),
    ("spoon", 0, 2, "hand me the spoon, I want to stir"),
    ("spraying bottle", 0, 0, "hand me the spraying bottle, I want to spray"),
    ("stapler", 1, 0, "hand me the stapler, I want to staple"),
    ("toothbrush", 0, 1, "hand me the toothbrush, I want to brush teeth"),
)
#: the real RealSense captures (skipped when ../shared/ext is absent)
REAL: tuple[tuple[str, str], ...] = (
    ("mug_1", "hand me the mug, I want to drink"),
    ("mug_2", "hand me the mug, I want to drink"),
)


@dataclass(frozen=True)
class Case:
    key: str
    task: str
    object_name: str | None
    real: bool


def cases() -> list[Case]:
    out = [Case(f"gen/{c.replace(' ', '_')}/{i}/{p}", t, c, False) for c, i, p, t in GENERATED]
    out += [Case(f"real/{name}", t, None, True) for name, t in REAL]
    return out


def golden_config():
    """The pinned configuration: every backend and every choice set explicitly (not left to the defaults)."""
    from llm_handover.grasping import GraspingConfig
    from llm_handover.handover import HandoverStageConfig
    from llm_handover.part_reasoning import PartReasoningStageConfig
    from llm_handover.perception import PartSegmentationConfig, SegmentationConfig
    from llm_handover.pipeline import PipelineConfig
    from llm_handover.reasoning import ReasoningConfig
    from llm_handover.selection import SelectionConfig

    return PipelineConfig(
        reasoning=ReasoningConfig(reasoner="offline"),
        segmentation=SegmentationConfig(backend="depth", complete_back=False),
        parts=PartSegmentationConfig(backend="geometric"),
        part_reasoning=PartReasoningStageConfig(enabled=True, two_armed_fork=True, hidden_parts=True),
        grasping=GraspingConfig(backend="antipodal", relaxed_overlap_m=0.002, hidden_side=True, hold_model="shipped"),
        selection=SelectionConfig(selector="llm", k_diverse=10, prefer_off_human_part=True),
        handover=HandoverStageConfig(constraints=True, check_reachability=True),
        seed=0, write_artifacts=False,
    )


def load_case_scene(case: Case):
    """The scene of a case (generated in memory, or loaded from ../shared/ext); None when absent."""
    if case.real:
        d = SHARED_EXT / "real_rgbd" / case.key.split("/", 1)[1]
        if not d.is_dir():
            return None
        from llm_handover.io import load_scene

        return load_scene(d)
    from llm_handover.datasets import make_scene

    _, cls, inst, pose = case.key.split("/")
    return make_scene(cls.replace("_", " "), instance=int(inst), pose=int(pose), seed=GEN_SEED).scene


def run_case(case: Case, scene) -> tuple[dict, dict[str, np.ndarray]]:
    """Run the pinned pipeline on one case: (the compared values, the masks by name)."""
    from llm_handover.pipeline import run_pipeline

    res = run_pipeline(scene, case.task, case.object_name, golden_config())
    values = {
        "object": res.object_name,
        "human_grasp_part": res.reasoning.human_grasp_part,
        "robot_grasp_part": res.reasoning.robot_grasp_part,
        "part_names": [p.name for p in res.parts],
        "grasp_pose": np.asarray(res.grasp.pose, float).round(6).tolist(),
        "grasp_width_m": round(float(res.grasp.width), 6),
        "handover_pose": None if res.handover is None else np.asarray(res.handover.gripper2world,
                                                                       float).round(6).tolist(),
    }
    masks = {"object": np.asarray(res.object_mask.data, bool)}
    for i, p in enumerate(res.parts):
        masks[f"part{i}"] = np.asarray(p.mask.data, bool)
    return values, masks


def pack_masks(key: str, masks: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {f"{key}|{n}|{m.shape[0]}x{m.shape[1]}": np.packbits(m.ravel()) for n, m in masks.items()}


def unpack_masks(store, key: str) -> dict[str, np.ndarray]:
    out = {}
    for k in store.files:
        ck, name, shape = k.split("|")
        if ck != key:
            continue
        h, w = (int(v) for v in shape.split("x"))
        out[name] = np.unpackbits(store[k])[: h * w].reshape(h, w).astype(bool)
    return out


def rotation_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    r = np.asarray(a, float)[:3, :3].T @ np.asarray(b, float)[:3, :3]
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))))
