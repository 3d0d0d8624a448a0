"""FPS diversity, the paper's spread check and its bounded regeneration."""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover.core.types import Grasp
from llm_handover.errors import InputError, NoFeasibleGraspError
from llm_handover.selection import diverse_subset, fps_indices, max_pair_distance, spread_required


def _grasp(p, score=0.5) -> Grasp:
    T = np.eye(4)
    T[:3, 3] = p
    return Grasp(pose=T, width=0.03, score=score)


def test_fps_picks_the_extremes_first():
    pts = np.array([[0, 0, 0], [0.01, 0, 0], [0.1, 0, 0], [0.05, 0.0, 0], [0.1, 0.1, 0]], float)
    idx = fps_indices(pts, 3, start=0)
    assert idx[0] == 0 and idx[1] == 4 and set(idx[:3]) == {0, 4, 2}
    assert len(fps_indices(pts, 10)) == 5


def test_subset_starts_at_the_best_grasp_and_spreads():
    rng = np.random.default_rng(0)
    gs = [_grasp(rng.uniform(-0.1, 0.1, 3), score=float(s)) for s in rng.uniform(0, 1, 50)]
    d = diverse_subset(gs, k=10, dominant_side_m=0.2)
    assert len(d.grasps) == 10 and d.regenerations == 0 and d.satisfied
    assert d.grasps[0].score == max(g.score for g in gs)
    assert d.required_m == pytest.approx(spread_required(0.2)) == pytest.approx(0.2 / 3)
    assert d.max_pair_distance_m == pytest.approx(max_pair_distance([g.center for g in d.grasps]))
    assert len(set(d.indices)) == 10


def test_clustered_candidates_trigger_one_regeneration():
    cluster = [_grasp([0.001 * i, 0, 0]) for i in range(20)]
    calls = []

    def regenerate(attempt):
        calls.append(attempt)
        return [_grasp([0.15, 0.0, 0.0]), _grasp([-0.05, 0.0, 0.0])]

    d = diverse_subset(cluster, k=10, dominant_side_m=0.3, regenerate=regenerate)
    assert calls == [1] and d.regenerations == 1 and d.satisfied
    assert d.max_pair_distance_m >= 0.1 and d.pool_size == 22


def test_regeneration_is_bounded_and_reported():
    cluster = [_grasp([0.001 * i, 0, 0]) for i in range(5)]
    calls = []

    def regenerate(attempt):
        calls.append(attempt)
        if attempt == 2:
            raise NoFeasibleGraspError("nothing this time", reason="collision")
        return [_grasp([0.002, 0.001 * attempt, 0])]

    d = diverse_subset(cluster, k=10, dominant_side_m=0.3, regenerate=regenerate, max_regenerations=3)
    assert calls == [1, 2, 3] and d.regenerations == 3 and not d.satisfied
    assert len(d.grasps) == 7  # fewer than k candidates exist: all are returned
    # without a callback: no regeneration, reported unsatisfied
    d2 = diverse_subset(cluster, k=3, min_separation_m=0.1)
    assert d2.regenerations == 0 and not d2.satisfied and len(d2.grasps) == 3


def test_bad_arguments():
    with pytest.raises(NoFeasibleGraspError):
        diverse_subset([], k=10, dominant_side_m=0.1)
    with pytest.raises(InputError):
        diverse_subset([_grasp([0, 0, 0])], k=0)
    with pytest.raises(InputError):
        diverse_subset([_grasp([0, 0, 0])], k=3, min_separation_m=-1.0)


def test_fps_continues_from_chosen_indices():
    pts = np.array([[0, 0, 0], [0.01, 0, 0], [0.1, 0, 0], [0.05, 0.0, 0], [0.1, 0.1, 0]], float)
    idx = fps_indices(pts, 3, chosen=[1, 3])
    assert list(idx[:2]) == [1, 3] and idx[2] == 4  # the point farthest from both chosen ones
    assert list(fps_indices(pts, 1, chosen=[2, 3])) == [2]


def test_preferred_grasps_get_a_share_of_the_candidates():
    """A handle of 40 grasps along 20 cm and a 3 cm head of 6: plain FPS gives the head one or two of
    ten; with the head preferred it gets half, and the spread check still holds."""
    rng = np.random.default_rng(1)
    handle = [_grasp([x, 0, 0], score=0.9) for x in np.linspace(0.0, 0.20, 40)]
    head = [_grasp([0.22 + 0.005 * i, rng.uniform(-0.005, 0.005), 0], score=0.3) for i in range(6)]
    pool = handle + head
    on_head = lambda gs: np.array([g.center[0] > 0.21 for g in gs])
    plain = diverse_subset(pool, k=10, dominant_side_m=0.25)
    pref = diverse_subset(pool, k=10, dominant_side_m=0.25, preferred=on_head)
    assert sum(on_head(plain.grasps)) <= 2
    assert sum(on_head(pref.grasps)) == 5 and len(set(pref.indices)) == 10 and pref.satisfied
    # fewer preferred grasps than the share: all of them
    few = diverse_subset(handle + head[:2], k=10, dominant_side_m=0.25, preferred=on_head)
    assert sum(on_head(few.grasps)) == 2


def test_off_part_mask_marks_grasps_nearest_another_part():
    from llm_handover.selection import off_part_mask

    parts = {"handle": np.array([[x, 0, 0] for x in np.linspace(0, 0.2, 20)]),
             "head": np.array([[0.22, y, 0] for y in np.linspace(-0.02, 0.02, 5)])}
    m = off_part_mask(parts, "handle")
    assert list(m([_grasp([0.05, 0, 0.01]), _grasp([0.225, 0.01, 0.01])])) == [False, True]
    assert list(off_part_mask(parts, "handle+head")([_grasp([0.225, 0, 0])])) == [False]
    assert off_part_mask(parts, "blade") is None and off_part_mask({}, "handle") is None
