"""The lift's collision check (grasping.lift): the closed hand and the grasped object swept up."""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover.core.types import Grasp, TablePlane
from llm_handover.errors import InputError
from llm_handover.grasping.lift import LiftCheckConfig, check_lift, hand_lift_hits, object_lift_hits

TABLE = TablePlane(normal=np.array([0.0, 0.0, 1.0]), offset=0.0, frame="cam")
WIDTH = 0.04


def _side_grasp(center=(0.0, 0.0, 0.05)) -> Grasp:
    """Approach along +x, closing along y (gripper x = world -z): a side grasp."""
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    T[:3, 3] = center
    return Grasp(pose=T, width=WIDTH, score=1.0, frame="cam")


def _blob(center, n=30, r=0.004, seed=0):
    return np.asarray(center, float) + np.random.default_rng(seed).uniform(-r, r, (n, 3))


def test_a_grasp_whose_lift_hits_a_neighbour_is_rejected_and_one_that_does_not_is_kept():
    g_hit, g_free = _side_grasp((0.0, 0.0, 0.05)), _side_grasp((0.0, 0.3, 0.05))
    # a neighbour overhanging the first grasp's left finger 8 cm up (above the finger, not in it)
    over = _blob((0.0, WIDTH / 2 + 0.008, 0.13))
    obj = _blob((0.0, 0.0, 0.05), r=0.015) * [1, 0.5, 1]
    hits = hand_lift_hits(np.stack([g_hit.pose, g_free.pose]), [WIDTH, WIDTH], over, [0, 0, 1], 0.15)
    assert hits[0] == len(over) and hits[1] == 0
    # the lift stops at height_m: the same points 20 cm above the finger are not reached
    assert hand_lift_hits(g_hit.pose[None], [WIDTH], over + [0, 0, 0.10], [0, 0, 1], 0.15)[0] == 0
    chk = check_lift([g_hit, g_free], obj, over, TABLE)
    assert chk.kept == (1,) and chk.hand_hits[0] > 0 and not chk.all_hit
    # a neighbour beside the hand (in front of the fingertips, off the lift's path) keeps both
    beside = _blob((0.05, 0.0, 0.12))
    assert check_lift([g_hit, g_free], obj, beside, TABLE).kept == (0, 1)


def test_when_every_grasp_would_hit_all_are_kept_fewest_hits_first():
    g1, g2 = _side_grasp((0.0, 0.0, 0.05)), _side_grasp((0.0, 0.01, 0.05))
    over = np.vstack([_blob((0.0, WIDTH / 2 + 0.008, 0.13)), _blob((0.0, 0.01 + WIDTH / 2 + 0.008, 0.13), n=5, seed=1)])
    chk = check_lift([g1, g2], _blob((0, 0, 0.05)), over, TABLE)
    assert chk.all_hit and set(chk.kept) == {0, 1}
    assert chk.hand_hits[chk.kept[0]] <= chk.hand_hits[chk.kept[1]]


def _lying_box(l=0.10, w=0.04, h=0.02, step=0.004):
    xs, ys = np.meshgrid(np.arange(-l / 2, l / 2 + 1e-9, step), np.arange(-w / 2, w / 2 + 1e-9, step))
    top = np.c_[xs.ravel(), ys.ravel(), np.full(xs.size, h)]
    zs = np.arange(0.0, h, step)
    side = np.array([[x, -w / 2, z] for x in np.arange(-l / 2, l / 2 + 1e-9, step) for z in zs])
    return np.vstack([top, side])


def test_a_neighbour_lying_on_the_object_covers_it_one_touching_its_side_does_not():
    box = _lying_box()
    # a rod across the middle of the box, lying on its top (the box's points under it are hidden)
    rod = np.array([[x, y, 0.026] for x in np.arange(-0.008, 0.009, 0.004) for y in np.arange(-0.04, 0.041, 0.004)])
    box_seen = box[~((np.abs(box[:, 0]) <= 0.01) & (box[:, 2] > 0.015))]
    n_on = object_lift_hits(box_seen, rod, [0, 0, 1])
    assert n_on >= LiftCheckConfig().min_object_hits
    # a second box standing against the first one's end, as tall: touching, not lying on it
    end = np.array([[x, y, z] for x in np.arange(0.052, 0.08, 0.004) for y in np.arange(-0.02, 0.021, 0.004)
                    for z in (0.0, 0.01, 0.02, 0.03)])
    assert object_lift_hits(box, end, [0, 0, 1]) == 0
    g = _side_grasp((0.0, 0.0, 0.01))
    assert check_lift([g], box_seen, rod, TABLE).covered
    assert not check_lift([g], box, end, TABLE).covered


def test_table_points_are_not_obstacles_and_bad_inputs_are_refused():
    g = _side_grasp((0.0, 0.0, 0.05))
    table_pts = np.c_[np.random.default_rng(0).uniform(-0.1, 0.1, (200, 2)), np.zeros(200)]
    chk = check_lift([g], _blob((0, 0, 0.05)), table_pts, TABLE)
    assert chk.kept == (0,) and chk.hand_hits == (0,) and chk.object_hits == 0
    with pytest.raises(InputError, match="table plane"):
        check_lift([g], _blob((0, 0, 0.05)), table_pts, None)
    with pytest.raises(InputError, match="height_m"):
        LiftCheckConfig(height_m=0.0)
