"""The success rule's clearance: distance to the Panda hand and finger meshes, not their bounding boxes."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pybullet")


def _points_beside_the_fingertips(width: float) -> np.ndarray:
    # gripper frame: +z approach, +y closing; the fingertip pads end 9.4 mm ahead of the pad centre
    h = width / 2
    return np.array([
        [0.0, 0.0, 0.030],            # ahead of the pad centre, between the fingertips' inner edges
        [0.0, -(h + 0.025), 0.0],     # beside the left pad (the tip is 14.4 mm thick there)
        [0.0, -(h + 0.025), -0.035],  # beside the finger root (26.4 mm thick)
    ])


def test_clearance_is_measured_on_the_tapered_finger_not_its_box():
    from llm_handover.simulation.execute import gripper_box_clearance, gripper_clearance_at

    w = 0.02
    G = np.eye(4)
    ahead, beside_tip, beside_root = _points_beside_the_fingertips(w)
    assert gripper_clearance_at(ahead[None], G, w) == pytest.approx(np.hypot(0.030 - 0.0094, w / 2), abs=1.5e-3)
    # beside the tip: 25 mm from the pad plane minus the 14.4 mm pad, vs 26.4 mm of bounding box
    assert gripper_clearance_at(beside_tip[None], G, w) == pytest.approx(0.025 - 0.0144, abs=1.5e-3)
    # beside the root the finger is as thick as its box: the point is inside it (< 2 mm from its surface)
    assert gripper_clearance_at(beside_root[None], G, w) < 0.003

    # the box model is a lower bound, far too low beside the tip
    hand = G.copy()
    hand[:3, 3] = [0.0, 0.0, -0.1028]
    fingers = []
    for s in (1.0, -1.0):
        F = hand.copy()
        F[:3, 3] = hand[:3, 3] + np.array([0.0, s * w / 2, 0.0584])
        fingers.append(F)
    box = gripper_box_clearance(beside_tip[None], hand, fingers)
    assert box < 0.0 < gripper_clearance_at(beside_tip[None], G, w) - 0.009


def test_the_pipelines_hand_model_never_claims_more_clearance_than_the_meshes():
    from llm_handover.grasping.refine import hand_clearance
    from llm_handover.simulation.execute import gripper_clearance_at

    rng = np.random.default_rng(3)
    pts = rng.uniform([-0.06, -0.12, -0.15], [0.06, 0.12, 0.05], size=(300, 3))
    G = np.eye(4)
    for w in (0.004, 0.04, 0.075):
        for p in pts:
            assert hand_clearance(G, w, p[None]) <= gripper_clearance_at(p[None], G, w) + 1e-3


def test_no_points_are_infinitely_clear():
    from llm_handover.simulation.execute import gripper_clearance_at

    assert gripper_clearance_at(np.zeros((0, 3)), np.eye(4), 0.02) == float("inf")
