"""The robot-grasp success metric on hand-made cases."""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover.core.types import Grasp
from llm_handover.errors import InputError
from llm_handover.evaluation.grasp_metric import grasp_success, split_human_region


def _grid(lo, hi, step=0.003):
    axes = [np.arange(a, b + 1e-9, step) for a, b in zip(lo, hi)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


def _grasp(center, width=0.03, closing=(0.0, 1.0, 0.0), approach=(0.0, 0.0, -1.0)) -> Grasp:
    y = np.asarray(closing, float)
    z = np.asarray(approach, float)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([np.cross(y, z), y, z])
    T[:3, 3] = center
    return Grasp(pose=T, width=width)


@pytest.fixture(scope="module")
def parts():
    # handle: a bar along x in [-0.10, 0.0]; head: a block in [0.0, 0.04] x [-0.04, 0.04]
    return {"handle": _grid([-0.10, -0.01, -0.01], [0.0, 0.01, 0.01]),
            "head": _grid([0.0, -0.04, -0.012], [0.04, 0.04, 0.012])}


def test_grasp_on_the_far_part_succeeds(parts):
    ok, why = grasp_success(_grasp([0.03, 0.0, 0.0], width=0.03, closing=(1, 0, 0)), parts, "handle")
    assert ok and why == "ok"


def test_grasp_on_the_human_part_fails(parts):
    ok, why = grasp_success(_grasp([-0.05, 0.0, 0.0]), parts, "handle")
    assert not ok and why.startswith("too_close")


def test_grasp_in_the_air_is_off_the_object(parts):
    ok, why = grasp_success(_grasp([0.2, 0.2, 0.0]), parts, "handle")
    assert not ok and why.startswith("off_object")


def test_fingers_reaching_over_the_human_part_fail(parts):
    # centre on the head 2.5 cm from the handle, closing along x with wide jaws: one finger lands on it
    g = _grasp([0.025, 0.0, 0.0], width=0.05, closing=(1, 0, 0))
    ok, why = grasp_success(g, parts, "handle")
    assert not ok and why.startswith("fingers_on_human_part")
    # the same centre closing across y keeps the fingers off the handle
    ok2, _ = grasp_success(_grasp([0.025, 0.0, 0.0], width=0.08, closing=(0, 1, 0)), parts, "handle")
    assert ok2


def test_nearer_to_the_human_part_than_to_another_fails():
    # a grasp in a gap: 2.5 cm from the human part, 3 cm from the other part, holding a thin rib of the
    # other part between its pads
    human = _grid([-0.06, -0.02, -0.005], [-0.025, 0.02, 0.005])
    other = _grid([0.03, -0.05, -0.005], [0.05, 0.05, 0.005])
    rib = _grid([-0.002, 0.034, -0.004], [0.002, 0.036, 0.004])  # of the other part, 3.5 cm to the side
    parts = {"human": human, "other": np.vstack([other, rib])}
    g = _grasp([0.0, 0.0, 0.0], width=0.075, closing=(0, 1, 0))
    ok, why = grasp_success(g, parts, "human")
    assert not ok and why.startswith("nearer_human_part"), why


def test_distance_threshold_is_the_two_centimetre_rule(parts):
    g = _grasp([0.018, 0.0, 0.0], width=0.03, closing=(0, 1, 0))  # 1.8 cm from the handle's end face
    assert grasp_success(g, parts, "handle")[1].startswith("too_close")
    assert grasp_success(g, parts, "handle", min_distance_m=0.015)[0]


def test_human_region_points_override(parts):
    g = _grasp([-0.09, 0.0, 0.0])  # on the handle's far end
    assert not grasp_success(g, parts, "handle")[0]
    region = parts["handle"][parts["handle"][:, 0] > -0.05]  # the person needs only the half near the head
    ok, why = grasp_success(g, {"handle rest": parts["handle"][parts["handle"][:, 0] <= -0.05], **parts},
                            "handle", human_points=region)
    # the grasp centre is on the handle's rest, 4 cm from the region
    assert ok, why


def test_split_human_region_uses_the_object_frame():
    arm = _grid([0.0, -0.01, 0.02], [0.14, 0.01, 0.03])
    T = np.eye(4)
    out = split_human_region("stapler", "upper arm", {"upper arm": arm, "base": arm - [0, 0, 0.02]}, T)
    mid = 0.5 * (arm[:, 0].min() + arm[:, 0].max())
    assert out["upper arm"][:, 0].min() >= mid - 1e-9
    assert out["upper arm (rest)"][:, 0].max() < mid
    assert len(out["upper arm"]) + len(out["upper arm (rest)"]) == len(arm)
    same = split_human_region("hammer", "handle", {"handle": arm}, T)
    assert same["handle"] is arm


def test_bad_inputs(parts):
    with pytest.raises(InputError, match="blade"):
        grasp_success(_grasp([0, 0, 0]), parts, "blade")
    with pytest.raises(InputError):
        grasp_success("not a grasp", parts, "handle")


def test_with_neighbours_a_grasp_whose_hand_would_hit_one_fails(parts):
    # the top-down grasp on the head (approach -z, closing x): fingers at x = 0.03 +- 0.015 ... + pads
    g = _grasp([0.03, 0.0, 0.0], width=0.03, closing=(1, 0, 0))
    up = np.array([0.0, 0.0, 1.0])
    # another object standing right beside the far finger, in the way of the opening hand
    beside = _grid([0.052, -0.005, -0.01], [0.06, 0.005, 0.03])
    ok, why = grasp_success(g, parts, "handle", obstacle_points=beside, up=up)
    assert not ok and why.startswith("hits_neighbour") and "approach" in why
    # a side grasp (approach along +y) under an object overhanging its fingers 10 cm up: the approach
    # passes below it, the lift does not
    side = _grasp([0.03, -0.02, 0.0], width=0.03, closing=(1, 0, 0), approach=(0, 1, 0))
    over = _grid([0.0, -0.025, 0.10], [0.06, -0.015, 0.105])
    ok, why = grasp_success(side, parts, "handle", obstacle_points=over, up=up)
    assert not ok and "lift" in why
    assert grasp_success(side, parts, "handle", obstacle_points=over + [0, 0, 0.2], up=up) == (True, "ok")
    # an object 15 cm away leaves it a success, as without neighbours
    far = beside + [0.15, 0.0, 0.0]
    assert grasp_success(g, parts, "handle", obstacle_points=far, up=up) == (True, "ok")
