"""Golden test: the pipeline's outputs under a pinned configuration stay what was recorded.

13 generated scenes (12 classes, fixed seed) and 2 real captures (skipped when ``../shared/ext`` is
absent) are run with every backend pinned (``golden/cases.py``); the chosen grasp, the handover pose and
every part mask are compared with ``golden/values.json`` / ``golden/masks.npz`` within the tolerances
stated in ``cases.py`` (1 mm, 1 degree, mask IoU 0.99). An intentional behaviour change re-records with
``PYTHONPATH=$PWD/src python tests/pipeline/golden/record.py`` and a commit message saying why.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

_spec = importlib.util.spec_from_file_location("golden_cases", Path(__file__).parent / "golden" / "cases.py")
C = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = C  # dataclasses look their module up
_spec.loader.exec_module(C)

VALUES = json.loads(C.VALUES.read_text())
MASKS = np.load(C.MASKS)


def _assert_pose(name: str, got, want) -> None:
    got, want = np.asarray(got, float), np.asarray(want, float)
    d = float(np.linalg.norm(got[:3, 3] - want[:3, 3]))
    a = C.rotation_angle_deg(got, want)
    assert d <= C.TOL_TRANSLATION_M, f"{name}: moved {d * 1e3:.2f} mm (tolerance {C.TOL_TRANSLATION_M * 1e3} mm)"
    assert a <= C.TOL_ROTATION_DEG, f"{name}: turned {a:.2f} deg (tolerance {C.TOL_ROTATION_DEG} deg)"


def test_golden_covers_enough_objects():
    gen = [k for k in VALUES if k.startswith("gen/")]
    assert len({VALUES[k]["object"] for k in gen}) >= 8
    assert {c.key for c in C.cases()} >= set(VALUES)


@pytest.mark.parametrize("case", C.cases(), ids=lambda c: c.key)
def test_golden(case):
    scene = C.load_case_scene(case)
    if scene is None:
        pytest.skip(f"{C.SHARED_EXT / 'real_rgbd'} is absent")
    want = VALUES[case.key]
    got, masks = C.run_case(case, scene)
    for k in ("object", "human_grasp_part", "robot_grasp_part", "part_names"):
        assert got[k] == want[k], f"{case.key}: {k} {got[k]!r} != recorded {want[k]!r}"
    _assert_pose(f"{case.key} grasp", got["grasp_pose"], want["grasp_pose"])
    assert abs(got["grasp_width_m"] - want["grasp_width_m"]) <= C.TOL_WIDTH_M
    assert (got["handover_pose"] is None) == (want["handover_pose"] is None)
    if want["handover_pose"] is not None:
        _assert_pose(f"{case.key} handover", got["handover_pose"], want["handover_pose"])
    recorded = C.unpack_masks(MASKS, case.key)
    assert set(masks) == set(recorded)
    for name, m in masks.items():
        r = recorded[name]
        union = np.logical_or(m, r).sum()
        iou = 1.0 if union == 0 else np.logical_and(m, r).sum() / union
        assert iou >= C.MIN_MASK_IOU, f"{case.key} {name}: mask IoU {iou:.3f} < {C.MIN_MASK_IOU}"
