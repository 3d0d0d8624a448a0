"""The clear-side re-sampling of the pipeline's selection step (pipeline.run._clear_side_resample): it
runs only when no diverse candidate keeps the person's part clear and holds, seeds the sampler away
from that part, and keeps the larger pool's subset only when it has such a candidate."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from llm_handover.core.geometry import geometry_in_frame
from llm_handover.core.types import Grasp
from llm_handover.grasping.refine import ClearanceRefinement
from llm_handover.pipeline import PipelineConfig
from llm_handover.pipeline.run import _clear_side_resample, _n_viable
from llm_handover.selection import diverse_subset

HANDLE = np.column_stack([np.linspace(-0.10, 0.0, 60), np.zeros(60), np.zeros(60)])
BLADE = np.column_stack([np.linspace(0.002, 0.15, 90), np.zeros(90), np.zeros(90)])
PARTS = {"handle": HANDLE, "blade": BLADE}


def _grasp(x: float) -> Grasp:
    T = np.eye(4)
    T[0, 3] = x
    return Grasp(pose=T, width=0.01, score=0.5)


def _refine(grasps):  # clearance: the grasp centre's distance from the handle's end, minus a hand's reach
    return ClearanceRefinement(tuple(grasps), (), tuple(max(0.0, g.center[0] - 0.03) for g in grasps))


def _run(pool_x, new_x, holds_of=lambda g: None):
    seen = {}

    def generate(seed, seed_points=None, **opts):
        seen["seeds"] = seed_points
        return SimpleNamespace(grasps=[_grasp(x) for x in new_x])

    pool = [_grasp(x) for x in pool_x]
    diverse = diverse_subset(pool, k=10)
    refined = _refine(diverse.grasps)
    d, r, _ = _clear_side_resample(pool, diverse, refined, PARTS, "handle", HANDLE,
                                   SimpleNamespace(generate=generate, keep=lambda g: g), PipelineConfig(), None, _refine,
                                   geometry_in_frame(np.vstack([HANDLE, BLADE]), "object", None), holds_of)
    return diverse, d, r, seen


def test_no_resampling_when_a_candidate_is_clear_and_holds():
    diverse, d, _, seen = _run([-0.05, 0.01, 0.09], [0.12])
    assert d is diverse and "seeds" not in seen


def test_resampling_seeds_away_from_the_person_and_adopts_a_clearer_candidate():
    diverse, d, r, seen = _run([-0.05, -0.02, 0.02, 0.04], [0.12, 0.14])
    assert d is not diverse and max(r.clearances_m) > 0.08
    assert np.min(seen["seeds"][:, 0]) >= 0.03 - 1e-9  # seeds at least 3 cm from the handle


def test_resampling_that_finds_nothing_better_keeps_the_first_subset():
    diverse, d, _, seen = _run([-0.05, 0.02, 0.045], [0.03])
    assert "seeds" in seen and d is diverse


def test_a_new_subset_that_is_clearer_but_still_short_of_the_bar_is_not_taken():
    diverse, d, r, seen = _run([-0.05, 0.02, 0.035], [0.05])  # 0.5 cm -> 2 cm of clearance, the bar is 2.5 cm
    assert "seeds" in seen and d is diverse


def test_a_clear_candidate_that_will_not_hold_triggers_it():
    holds = lambda grasps: [0.3 if g.center[0] < 0.1 else 0.95 for g in grasps]  # noqa: E731
    diverse, d, r, _ = _run([-0.05, 0.06, 0.09], [0.12], holds_of=holds)
    assert d is not diverse and _n_viable(r.clearances_m, holds(r.candidates), 0.025, 0.8) == 1
