"""Grasping among neighbours (grasping.clutter): the neighbours' unseen volume, seeds on a region, and the
re-sampling on the robot's part."""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover import grasping
from llm_handover.core.types import Grasp, TablePlane
from llm_handover.errors import ConfigError, NoFeasibleGraspError
from llm_handover.grasping import hand_collides
from llm_handover.grasping.analytic import hammer_scene
from llm_handover.grasping.clutter import (
    ClutterGraspConfig,
    neighbour_occupancy,
    off_part_points,
    with_robot_part_grasps,
)
from llm_handover.grasping.lift import check_lift


def _face(z=0.60, half=0.03, step=0.003):
    """A neighbour's visible front: a square patch facing the camera (at the origin, looking along +z)."""
    xs, ys = np.meshgrid(np.arange(-half, half + 1e-9, step), np.arange(-half, half + 1e-9, step))
    return np.c_[xs.ravel(), ys.ravel(), np.full(xs.size, z)]


def _hand_beside(cz: float) -> np.ndarray:
    """A hand approaching along +y beside the patch, closing along x, centred ``cz`` deep."""
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    T[:3, 3] = [0.055, 0.0, cz]
    return T


def test_the_occupancy_extends_the_visible_points_behind_themselves_and_stops_at_the_table():
    face = _face()
    occ = neighbour_occupancy(face, None, ClutterGraspConfig(hidden_depth_m=0.03))
    assert occ[:, 2].min() == pytest.approx(0.60, abs=1e-6) and occ[:, 2].max() == pytest.approx(0.63, abs=2e-3)
    # a hand whose finger sits 2 cm behind the visible surface misses the points, not the occupancy
    T = _hand_beside(0.62)
    assert hand_collides(T, 0.04, face, 0.1) == 0 and hand_collides(T, 0.04, occ, 0.1) > 0
    # off: the points as they are; a table (normal toward the camera) 1 cm behind the face cuts the volume
    assert np.array_equal(neighbour_occupancy(face, None, ClutterGraspConfig(hidden_depth_m=0.0)), face)
    table = TablePlane(normal=np.array([0.0, 0.0, -1.0]), offset=0.61, frame="cam")
    assert neighbour_occupancy(face, table)[:, 2].max() <= 0.61 + 1e-9


def test_seeds_on_a_region_keep_every_grasp_there():
    sc = hammer_scene()
    head = sc.part_points()["head"]
    anywhere = grasping.generate_grasps(sc.points_cam, sc.normals_cam, sc.table_cam, seed=0)
    there = grasping.generate_grasps(sc.points_cam, sc.normals_cam, sc.table_cam, seed=0, seed_points=head)
    from scipy.spatial import cKDTree

    d = lambda gs: cKDTree(head).query(np.array([g.center for g in gs]))[0]  # noqa: E731
    assert d(anywhere).max() > 0.08  # the handle's grasps
    assert len(there) >= 3 and d(there).max() < 0.05
    # no object point near the region: seeds anywhere, as without it
    far = grasping.generate_grasps(sc.points_cam, sc.normals_cam, sc.table_cam, seed=0, seed_points=head + 5.0)
    assert [g.score for g in far] == [g.score for g in anywhere]


def _grasp(x: float) -> Grasp:
    T = np.eye(4)
    T[:3, 3] = [x, 0.0, 0.5]
    return Grasp(pose=T, width=0.03, score=0.5, frame="cam")


def test_the_robot_part_is_sampled_again_only_when_the_pool_has_too_few_grasps_there():
    parts = {"handle": np.array([[-0.1, 0.0, 0.5]]), "head": np.array([[0.1, 0.0, 0.5]])}
    on_head = lambda grasps: np.array([g.center[0] > 0 for g in grasps], bool)  # noqa: E731
    calls = []

    def gen(seeds):
        calls.append(seeds)
        return [_grasp(0.1)] * 2

    pool = [_grasp(-0.1)] * 6 + [_grasp(0.1)] * 2
    out, added = with_robot_part_grasps(pool, on_head, parts, "handle", gen, ClutterGraspConfig(robot_part_min=3))
    assert added == 2 and len(out) == 10 and np.array_equal(calls[0], parts["head"])
    out, added = with_robot_part_grasps(pool, on_head, parts, "handle", gen, ClutterGraspConfig(robot_part_min=2))
    assert added == 0 and len(out) == 8 and len(calls) == 1
    # off, no human part, or a sampler that finds nothing: the pool as it was
    assert with_robot_part_grasps(pool, on_head, parts, "handle", gen, ClutterGraspConfig(robot_part_min=0))[1] == 0
    assert with_robot_part_grasps(pool, None, parts, "handle", gen)[1] == 0

    def none(seeds):
        raise NoFeasibleGraspError("nothing", reason="collision")

    assert with_robot_part_grasps(pool, on_head, parts, "handle", none, ClutterGraspConfig(robot_part_min=9)) == (pool, 0)
    assert len(off_part_points(parts, "handle+head")) == 0 and len(off_part_points(parts, "")) == 0


def test_the_lift_checks_the_hand_against_the_occupancy_and_the_cover_against_the_visible_points():
    table = TablePlane(normal=np.array([0.0, 0.0, 1.0]), offset=0.0, frame="cam")
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    T[:3, 3] = [0.0, 0.0, 0.05]
    g = Grasp(pose=T, width=0.04, score=1.0, frame="cam")
    obj = np.random.default_rng(0).uniform(-0.01, 0.01, (30, 3)) + [0, 0, 0.05]
    beside = np.random.default_rng(1).uniform(-0.004, 0.004, (30, 3)) + [0.2, 0.0, 0.05]
    over_finger = np.random.default_rng(2).uniform(-0.004, 0.004, (30, 3)) + [0.0, 0.028, 0.13]
    assert check_lift([g], obj, beside, table).kept == (0,)
    chk = check_lift([g], obj, beside, table, hand_obstacles=over_finger)
    assert chk.all_hit and chk.hand_hits[0] > 0 and chk.object_hits == 0


def test_bad_clutter_settings_are_config_errors():
    with pytest.raises(ConfigError, match="hidden_step_m"):
        ClutterGraspConfig(hidden_step_m=0.0)
    with pytest.raises(ConfigError, match="robot_part_min"):
        ClutterGraspConfig(robot_part_min=-1)
