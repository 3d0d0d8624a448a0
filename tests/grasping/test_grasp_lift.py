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


def _wall(x0: float, h: float = 0.06, step: float = 0.004) -> np.ndarray:
    """A neighbour's face standing at x = x0 (y in [-3, 3] cm, up to ``h``): a wall beside the box."""
    return np.array([[x0, y, z] for y in np.arange(-0.03, 0.031, step) for z in np.arange(0.01, h, step)])


def test_the_held_object_beside_a_touching_neighbour_slides_away_before_it_rises():
    from llm_handover.grasping.lift import candidate_paths, hand_path_hits, object_path_contacts

    box = _lying_box()  # x in [-5, 5] cm, 2 cm high
    wall = _wall(0.053)  # a taller neighbour 3 mm from the box's end
    up = np.array([0.0, 0.0, 1.0])
    cfg = LiftCheckConfig()
    straight, *slides = candidate_paths(up, 0.15, cfg, away=np.array([-1.0, 0.0, 0.0]))
    assert np.allclose(straight[-1], [0, 0, 0.15])
    # lifted straight up the box slides along the wall (drags it); the first slide goes away from it
    assert object_path_contacts(box, wall, straight, up, cfg) > cfg.max_object_points
    assert slides[0][1, 0] < -0.019 and object_path_contacts(box, wall, slides[0], up, cfg) == 0
    toward = next(p for p in slides if p[1, 0] > 0.019)
    assert object_path_contacts(box, wall, toward, up, cfg) > cfg.max_object_points
    # the lift check gives a grasp that path; without the wall the lift stays straight (None)
    g = _side_grasp((0.0, 0.0, 0.01))
    chk = check_lift([g], box, wall, TABLE)
    path = chk.path_of(0)
    assert chk.kept == (0,) and not chk.blocked and path is not None and path[1, 0] < -0.015
    assert chk.object_contacts[0] > cfg.max_object_points and chk.object_contacts[-1] == 0
    assert check_lift([g], box, _blob((0.3, 0.3, 0.05)), TABLE).path_of(0) is None
    # the hand along a path: a slide into a point hits it, the straight lift does not
    pt = _blob((0.0, -0.05, 0.12), n=5, r=0.001)
    T = g.pose[None]
    assert hand_path_hits(T, [WIDTH], pt, straight)[0] == hand_lift_hits(T, [WIDTH], pt, up, 0.15)[0] == 0
    assert hand_path_hits(T, [WIDTH], pt, np.array([[0, 0, 0], [0, 0, 0.12], [0, -0.06, 0.12]]))[0] == len(pt)


def test_an_object_walled_in_on_every_side_is_blocked_and_keeps_its_grasps():
    box = _lying_box()
    ring = np.vstack([_wall(0.053), _wall(-0.053), _wall(0.053)[:, [1, 0, 2]] * [1.0, 0.8, 1.0],
                      _wall(-0.053)[:, [1, 0, 2]] * [1.0, 0.8, 1.0]])
    ring = np.vstack([ring, np.array([[x, y, z] for x in np.arange(-0.06, 0.061, 0.004) for y in (-0.025, 0.025)
                                      for z in np.arange(0.01, 0.06, 0.004)])])
    chk = check_lift([_side_grasp((0.0, 0.0, 0.01))], box, ring, TABLE, LiftCheckConfig(slide_m=(0.02,), n_directions=4))
    assert chk.blocked and chk.kept == (0,) and len(chk.paths) == 5
    assert chk.path_index[0] == 0 and chk.path_of(0) is None  # no slide frees it: straight up, not into a wall
