"""grasping.refine: sliding a grasp within its contacts away from the part the person holds."""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover.core.types import Grasp, TablePlane
from llm_handover.grasping.refine import RefineConfig, hand_clearance, slide_clear

from _shapes import bar_surface


def _bar(x0, x1, half_w, z0, z1, step=0.001):
    """Surface samples of an axis-aligned box x in [x0, x1], y in +-half_w, z in [z0, z1]."""
    return bar_surface(x0, x1, half_w, z0, z1, step)[0]


@pytest.fixture()
def brush():
    """A toothbrush-like object on a table (world frame, z up): a 15 cm handle ending at x = 0 and a
    26 mm head beyond it, 12 mm wide and 12 mm tall. A top-down grasp across the head's middle."""
    handle = _bar(-0.15, 0.0, 0.004, 0.0, 0.005)
    head = _bar(0.0005, 0.026, 0.006, 0.0, 0.012)
    R = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # x along the object, y across, z down
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [0.013, 0.0, 0.006]
    g = Grasp(pose=T, width=0.012, score=0.5, frame="world")
    table = TablePlane(np.array([0.0, 0.0, 1.0]), 0.0, "world")
    return handle, head, g, table


def test_hand_clearance_is_zero_inside_and_the_gap_outside(brush):
    handle, head, g, _ = brush
    # the centre is between the pads, half the opening from each
    assert hand_clearance(g.pose, g.width, g.center[None]) == pytest.approx(0.5 * g.width, abs=1e-6)
    pad_point = g.center + g.pose[:3, 1] * (0.5 * g.width + 0.003)  # inside a pad
    assert hand_clearance(g.pose, g.width, pad_point[None]) == pytest.approx(0.0)
    far = g.center + np.array([0.0, 0.0, -0.05])  # 5 cm under the pads' lower edge region
    assert hand_clearance(g.pose, g.width, far[None]) > 0.03
    assert hand_clearance(g.pose, g.width, np.zeros((0, 3))) == float("inf")


def test_slide_clear_moves_the_pads_over_the_head_end(brush):
    handle, head, g, table = brush
    obj = np.vstack([handle, head])
    before = hand_clearance(g.pose, g.width, handle)
    assert before < 0.01
    r = slide_clear(g, obj, handle, RefineConfig(target_clear_m=0.02), table=table)
    assert r.moved and r.clearance_m >= 0.02 - 1e-6
    assert hand_clearance(r.grasp.pose, r.grasp.width, handle) == pytest.approx(r.clearance_m, abs=1e-3)
    # it slid along +x (away from the handle) and still holds the head: contacts on both pads
    assert r.shift_m[0] > 0.005 and r.n_contacts >= 3
    local = (head - r.grasp.center) @ r.grasp.pose[:3, :3]
    between = (np.abs(local[:, 0]) <= 0.0088) & (np.abs(local[:, 2]) <= 0.0094)
    assert between.sum() > 10
    assert 0.004 < r.grasp.width <= 0.08


def test_slide_clear_keeps_a_grasp_whose_pads_no_point_of_the_cloud_can_reach(brush):
    """A grasp made on another cloud (the mirrored back of perception.completion) with none of this
    cloud's points between its pads at any shift: kept as it is, not an empty-array error."""
    handle, head, g, table = brush
    r = slide_clear(g, handle + np.array([-0.3, 0.0, 0.0]), handle, RefineConfig(target_clear_m=0.5), table=table)
    assert not r.moved and r.grasp is g


def test_slide_clear_keeps_a_grasp_that_is_already_clear(brush):
    handle, head, g, table = brush
    r = slide_clear(g, np.vstack([handle, head]), handle, RefineConfig(target_clear_m=0.002), table=table)
    assert not r.moved and r.grasp is g


def test_slide_clear_does_not_move_into_an_obstacle(brush):
    """A wall right beyond the head's end blocks the overhanging pads: the grasp cannot reach the
    target and keeps the best collision-free shift (or none)."""
    handle, head, g, table = brush
    wall = _bar(0.0275, 0.0285, 0.03, 0.0, 0.03)
    free = slide_clear(g, np.vstack([handle, head]), handle, RefineConfig(target_clear_m=0.02), table=table)
    blocked = slide_clear(g, np.vstack([handle, head]), handle, RefineConfig(target_clear_m=0.02), table=table,
                          scene_points=wall)
    assert blocked.clearance_m < free.clearance_m
    local = (wall - blocked.grasp.center) @ blocked.grasp.pose[:3, :3]
    in_pad = (np.abs(local[:, 0]) <= 0.0088) & (np.abs(local[:, 2]) <= 0.0094) & (
        np.abs(local[:, 1]) >= 0.5 * blocked.grasp.width)
    assert not in_pad.any()


def test_slide_clear_without_avoided_points_is_the_identity(brush):
    handle, head, g, table = brush
    r = slide_clear(g, np.vstack([handle, head]), np.zeros((0, 3)), table=table)
    assert r.grasp is g and not r.moved


def test_vectorised_clearance_matches_the_box_model():
    from llm_handover.grasping.refine import _clearance_many, hand_clearance_local

    rng = np.random.default_rng(3)
    pts = rng.uniform(-0.12, 0.12, size=(400, 3))
    shifts = rng.uniform(-0.02, 0.02, size=(30, 3))
    widths = rng.uniform(0.0, 0.08, size=30)
    many = _clearance_many(pts, shifts, widths, __import__("llm_handover.grasping.gripper", fromlist=["PANDA"]).PANDA)
    ref = [hand_clearance_local(pts - s, w).min() for s, w in zip(shifts, widths)]
    assert np.allclose(many, ref, atol=2e-6)  # float32


def test_no_move_without_a_millimetre_of_clearance_gained(brush):
    """A grasp whose every valid shift keeps the hand as close to the avoided points stays put."""
    handle, head, g, table = brush
    inside = np.vstack([handle, head])  # the avoided points are the whole object: nothing clears it
    r = slide_clear(g, np.vstack([handle, head]), inside, RefineConfig(target_clear_m=0.02), table=table)
    assert not r.moved and r.grasp is g


def test_the_pipeline_allows_a_shorter_patch_only_when_nothing_reaches_the_rule():
    """A head barely longer than a pad: with the default 4 mm contact patch the pads stay well under 2 cm
    from the handle; the pipeline's second pass with a 3 mm patch slides them further. A longer head,
    whose candidate reaches the rule, is left to the default refinement."""
    from llm_handover.grasping.refine import RefineConfig, refine_for_clearance
    from llm_handover.simulation.config import SimulationConfig

    HANDOVER_CLEARANCE_M = SimulationConfig.clearance_min_m  # the success rule's 2 cm

    handle = _bar(-0.15, 0.0, 0.004, 0.0, 0.005)
    T = np.eye(4)
    T[:3, :3] = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    T[:3, 3] = [0.013, 0.0, 0.006]
    g = Grasp(pose=T, width=0.012, score=0.5)
    table = TablePlane(np.array([0.0, 0.0, 1.0]), 0.0)

    def run(head_end: float, relaxed: float):
        head = _bar(0.0005, head_end, 0.006, 0.0, 0.012)
        r = refine_for_clearance([g], np.vstack([handle, head]), handle, RefineConfig(), relaxed_overlap_m=relaxed,
                                 success_clearance_m=HANDOVER_CLEARANCE_M, table=table)
        return r.candidates, [m.to_dict() for m in r.moves], r.clearances_m

    _, moved, strict = run(0.0225, 0.0)
    assert strict[0] < HANDOVER_CLEARANCE_M - 0.003 and "relaxed_overlap_m" not in moved[0]
    out, moved, relaxed = run(0.0225, 0.003)
    assert relaxed[0] > strict[0] + 0.002 and moved[0]["relaxed_overlap_m"] == 0.003
    assert hand_clearance(out[0].pose, out[0].width, handle) == pytest.approx(relaxed[0], abs=1e-6)
    _, moved, clear = run(0.0265, 0.003)  # reaches the rule: no second pass
    assert clear[0] >= HANDOVER_CLEARANCE_M and all("relaxed_overlap_m" not in m for m in moved)


def test_clearance_many_equals_the_per_box_distance():
    """The batched clearance (boxes of every variant at once) is exactly the per-grasp box model."""
    from llm_handover.grasping.gripper import PANDA
    from llm_handover.grasping.refine import _clearance_many, _hand_boxes_many, hand_clearance_local

    rng = np.random.default_rng(7)
    P = rng.normal(0.0, 0.04, (400, 3))
    shifts = rng.uniform(-0.02, 0.02, (30, 3))
    widths = rng.uniform(0.0, 0.08, 30)
    lo, hi = _hand_boxes_many(widths, PANDA)
    for v in (0, 13, 29):
        boxes = PANDA.hand_boxes(float(widths[v]))
        assert np.array_equal(lo[v], [b[0] for b in boxes]) and np.array_equal(hi[v], [b[1] for b in boxes])
    got = _clearance_many(P, shifts, widths, PANDA)
    want = [hand_clearance_local(P - s, w).min() for s, w in zip(shifts, widths)]
    assert np.allclose(got, want, atol=1e-6)  # float32 inside


def test_clear_side_points_keeps_the_far_points_or_the_farthest_quarter():
    """The re-sampling seeds lie at least the given distance from the person's part; a part shorter than
    that (a toothbrush head) still gives its farthest quarter, nothing given nothing."""
    from llm_handover.grasping.refine import clear_side_points

    handle = np.column_stack([np.linspace(-0.10, 0.0, 50), np.zeros(50), np.zeros(50)])
    blade = np.column_stack([np.linspace(0.005, 0.15, 100), np.zeros(100), np.zeros(100)])
    far = clear_side_points(blade, handle, 0.03)
    assert len(far) and far[:, 0].min() >= 0.03 - 1e-9 and np.isclose(far[:, 0].max(), 0.15)
    head = blade[blade[:, 0] < 0.02]  # nothing 3 cm away: the farthest quarter
    q = clear_side_points(head, handle, 0.03)
    assert 0 < len(q) <= len(head) // 4 + 1 and q[:, 0].min() >= np.percentile(head[:, 0], 75) - 1e-9
    assert clear_side_points(blade[:0], handle, 0.03).shape == (0, 3)
