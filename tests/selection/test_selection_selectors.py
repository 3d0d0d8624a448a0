"""Each selector's contract on a hand-made two-part object, and the llm selector's prompt path."""

from __future__ import annotations

import json

import numpy as np
import pytest

from llm_handover.core.geometry import geometry_from_points
from llm_handover.core.types import Grasp
from llm_handover.errors import ConfigError, NoFeasibleGraspError
from llm_handover.evaluation.grasp_metric import grasp_success
from llm_handover.llm import FunctionModel, LLMReasoner, make_reasoner
from llm_handover.selection import SELECTORS, build_query, candidate_features, select_grasp


def _box_points(lo, hi, step=0.004):
    axes = [np.arange(a, b + 1e-9, step) for a, b in zip(lo, hi)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    on = np.zeros(len(g), bool)
    for k in range(3):
        on |= np.isclose(g[:, k], lo[k]) | np.isclose(g[:, k], hi[k], atol=step / 2)
    return g[on]


@pytest.fixture(scope="module")
def hammer():
    """Handle along x in [-0.12, 0.06], head at x in [0.06, 0.10] (camera-frame stand-in, metres)."""
    handle = _box_points([-0.12, -0.012, -0.012], [0.06, 0.012, 0.012])
    head = _box_points([0.06, -0.05, -0.015], [0.10, 0.05, 0.015])
    pts = {"handle": handle, "head": head}
    parts = {n: geometry_from_points(p, n) for n, p in pts.items()}
    obj = geometry_from_points(np.vstack([handle, head]), "object")

    def g(x, y=0.0, score=0.5):  # top-down grasps closing across y
        T = np.eye(4)
        T[:3, :3] = np.diag([1.0, -1.0, -1.0])
        T[:3, 3] = [x, y, 0.0]
        return Grasp(pose=T, width=0.026, score=score)

    # 0..3 on the handle (the best scores), 4 on the head next to the handle, 5 on the far head
    cands = [g(-0.10, score=0.9), g(-0.05, score=0.95), g(0.0, score=0.8), g(0.04, score=0.85),
             g(0.08, 0.02, 0.4), g(0.09, 0.035, 0.3)]
    return cands, parts, pts, obj


def test_features_name_the_nearest_part(hammer):
    cands, parts, pts, _ = hammer
    f = candidate_features(cands, parts, pts)
    assert [x.nearest_part for x in f] == ["handle"] * 4 + ["head", "head"]
    assert f[5].distances["handle"] > 0.03 and f[0].distances["handle"] < 0.02


@pytest.mark.parametrize("selector", SELECTORS)
def test_every_selector_returns_a_candidate(selector, hammer):
    cands, parts, pts, obj = hammer
    s = select_grasp(cands, parts, pts, obj, "handle", selector=selector, seed=1, object_name="hammer",
                     task="hammer a nail")
    assert 0 <= s.index < len(cands) and s.grasp is cands[s.index]
    assert s.selector == selector and s.reason
    assert s.part in ("handle", "head")
    assert s.n_llm_calls == 0  # the offline reasoner makes no model call


def test_baselines(hammer):
    cands, parts, pts, obj = hammer
    assert select_grasp(cands, parts, pts, obj, "handle", selector="planner").index == 1
    hc = parts["handle"].center
    far = int(np.argmax([np.linalg.norm(g.center - hc) for g in cands]))
    assert select_grasp(cands, parts, pts, obj, "handle", selector="heuristic").index == far
    r1 = select_grasp(cands, parts, pts, obj, "handle", selector="random", seed=7).index
    r2 = select_grasp(cands, parts, pts, obj, "handle", selector="random", seed=7).index
    assert r1 == r2


def test_llm_keeps_the_human_part_free(hammer):
    cands, parts, pts, obj = hammer
    s = select_grasp(cands, parts, pts, obj, "handle", selector="llm", object_name="hammer", task="hammer a nail")
    assert s.index == 5 and s.part == "head"
    assert grasp_success(s.grasp, pts, "handle")[0]
    # swapping the human part moves the choice onto the handle
    s2 = select_grasp(cands, parts, pts, obj, "head", selector="llm", object_name="hammer", task="use it")
    assert s2.part == "handle"


def test_ablation_queries_carry_less(hammer):
    cands, parts, pts, obj = hammer
    f = candidate_features(cands, parts, pts)
    full = build_query(f, parts, obj, "handle", "hammer", "hammer a nail").render()
    ng = build_query(f, parts, obj, "handle", "hammer", "hammer a nail", detail="centers").render()
    nh = build_query(f, parts, obj, None, "hammer", "hammer a nail").render()
    assert "bounds_min" in full and "distance_to_human_part" in full
    assert "bounds_min" not in ng and "distance_to_human_part" not in ng and "part=" not in ng
    assert "will hold the handle" in full and "will hold the" not in nh


def test_llm_selector_uses_the_model_answer_and_reprompts(hammer, tmp_path):
    cands, parts, pts, obj = hammer
    answers = iter(['{"reasoning": "x", "index": 99}', '{"reasoning": "far end of the head", "index": 4}'])
    model = FunctionModel(lambda req: next(answers), name="scripted")
    r = LLMReasoner(model, run_dir=tmp_path, cache=False, retries=0)
    s = select_grasp(cands, parts, pts, obj, "handle", selector="llm", reasoner=r, object_name="hammer",
                     task="hammer a nail")
    assert s.index == 4 and s.reason == "far end of the head"
    assert s.n_llm_calls == 2 and len(model.requests) == 2
    assert "out of range" in json.dumps([m.content for m in model.requests[1].messages])


def test_bad_selector_and_empty_candidates(hammer):
    cands, parts, pts, obj = hammer
    with pytest.raises(ConfigError, match="heuristic"):
        select_grasp(cands, parts, pts, obj, "handle", selector="best")
    with pytest.raises(NoFeasibleGraspError):
        select_grasp([], parts, pts, obj, "handle", selector="planner")


def test_unknown_human_part_falls_back(hammer):
    cands, parts, pts, obj = hammer
    s = select_grasp(cands, parts, pts, obj, "blade", selector="heuristic")
    assert s.index == 1 and "no human part" in s.reason
    s = select_grasp(cands, parts, pts, obj, None, selector="llm", reasoner=make_reasoner(None),
                     object_name="hammer", task="hammer a nail")
    assert 0 <= s.index < len(cands)


def test_unseen_human_part_keeps_away_from_where_the_parts_meet(hammer):
    """The person's part is named but was not perceived (a small trigger merged into its neighbours):
    the reasoner avoids the seam between the perceived parts, where such a part most likely is."""
    _, parts, pts, obj = hammer

    def g(x, score):
        T = np.eye(4)
        T[:3, :3] = np.diag([1.0, -1.0, -1.0])
        T[:3, 3] = [x, 0.0, 0.0]
        return Grasp(pose=T, width=0.026, score=score)

    # 0: best score, on the handle 1 cm from the head; 1: deep in the handle; 2: on the head
    cands = [g(0.05, 0.9), g(-0.06, 0.7), g(0.09, 0.3)]
    kw = dict(object_name="spray bottle", task="spray", reasoner=make_reasoner(None))
    s = select_grasp(cands, parts, pts, obj, "trigger", selector="llm", **kw)
    assert s.index == 1 and "not among the perceived parts" in s.reason
    f = candidate_features(cands, parts, pts)
    assert "will hold the trigger" in build_query(f, parts, obj, "trigger", "spray bottle", "spray").render()
    # with no human part at all (the LLM-nH ablation) the seam is not a concern: best score near the centre
    assert select_grasp(cands, parts, pts, obj, None, selector="llm", **kw).index == 0
    assert select_grasp(cands, parts, pts, obj, "trigger", selector="llm-nH", **kw).index == 0


def test_measured_hand_clearance_reaches_the_query_and_decides(hammer):
    """With each candidate's measured hand clearance, the offline selector keeps the 2 cm rule: the
    far-head candidate (5) keeps the handle free as measured; said to touch it, no candidate keeps the
    handle free any more (4 is within 2.5 cm of the handle's surface); a wrong-length list is an input
    error."""
    from llm_handover.errors import InputError
    from llm_handover.grasping.refine import hand_clearance

    cands, parts, pts, obj = hammer
    measured = [hand_clearance(g.pose, g.width, pts["handle"]) for g in cands]
    f = candidate_features(cands, parts, pts)
    q = build_query(f, parts, obj, "handle", "hammer", "hammer a nail", hand_clearances=measured).render()
    assert "hand_clearance_to_human_part" in q
    assert "hand_clearance_to_human_part" not in build_query(f, parts, obj, "handle", "hammer", "x").render()
    assert 0.01 < measured[5] < 0.03 and measured[0] < 0.002  # the far-head hand, the on-handle hand
    said = list(measured)
    said[5] = 0.03
    base = select_grasp(cands, parts, pts, obj, "handle", object_name="hammer", task="hammer a nail",
                        hand_clearances=said)
    assert base.index == 5 and "keep it free" in base.reason
    said[5] = 0.004  # the far-head hand said to touch the handle
    s = select_grasp(cands, parts, pts, obj, "handle", object_name="hammer", task="hammer a nail",
                     hand_clearances=said)
    assert "no candidate keeps the fingers clearly off it" in s.reason
    with pytest.raises(InputError):
        select_grasp(cands, parts, pts, obj, "handle", hand_clearances=measured[:2])


def test_hold_probabilities_reach_the_query_and_break_near_ties(hammer):
    """Each candidate's estimated chance to hold reaches the query; the offline selector prefers, among
    the candidates that keep the handle free, one likely to hold over a slightly better-placed one the
    hold model expects to drop; a wrong-length list is an input error."""
    from llm_handover.errors import InputError

    cands, parts, pts, obj = hammer
    mirror = cands[5].pose.copy()
    mirror[1, 3] = -0.03  # the far head's other half, a little nearer the middle
    cands = list(cands) + [Grasp(pose=mirror, width=cands[5].width, score=0.25)]
    kw = dict(object_name="hammer", task="hammer a nail")
    f = candidate_features(cands, parts, pts)
    q = build_query(f, parts, obj, "handle", "hammer", "x", hold_probabilities=[0.5] * len(cands)).render()
    assert "hold_probability=0.5" in q
    assert "hold_probability" not in build_query(f, parts, obj, "handle", "hammer", "x").render()
    base = select_grasp(cands, parts, pts, obj, "handle", **kw).index
    assert base in (5, 6)
    # equal estimates change nothing
    assert select_grasp(cands, parts, pts, obj, "handle", hold_probabilities=[0.7] * len(cands), **kw).index == base
    hold = [0.9] * len(cands)
    hold[base] = 0.1  # the usual choice is expected to drop the hammer
    s = select_grasp(cands, parts, pts, obj, "handle", hold_probabilities=hold, **kw)
    assert s.index == 11 - base and "0.90 chance to hold" in s.reason
    with pytest.raises(InputError):
        select_grasp(cands, parts, pts, obj, "handle", hold_probabilities=[0.5], **kw)


def test_when_every_candidate_touches_the_human_part_a_far_one_that_holds_is_taken(hammer):
    """Only handle grasps to choose from (the head's were not generated): the offline selector takes
    one far from the handle's centre, and among the far ones the hold estimate decides."""
    cands, parts, pts, obj = hammer
    on_handle = list(cands[:4])  # x = -0.10, -0.05, 0.0, 0.04 on a handle centred near x = -0.03
    kw = dict(object_name="hammer", task="hammer a nail")
    s = select_grasp(on_handle, parts, pts, obj, "handle", **kw)
    assert "no candidate is clearly away from the handle" in s.reason
    base = s.index
    assert base in (0, 3)  # an end of the handle
    hold = [0.9] * 4
    hold[base] = 0.05  # that end is expected to drop the hammer
    s = select_grasp(on_handle, parts, pts, obj, "handle", hold_probabilities=hold, **kw)
    assert s.index == 3 - base and "0.90 chance to hold" in s.reason


def test_when_no_candidate_keeps_the_2cm_one_likely_to_hold_is_preferred(hammer):
    """No candidate keeps the measured 2 cm: the one with the most room is taken -- unless the hold
    model expects it to drop the object and another candidate off the handle is likely to hold (a grasp
    that falls fails for sure; a perceived clearance of 1 cm often is not one)."""
    cands, parts, pts, obj = hammer
    mirror = cands[5].pose.copy()
    mirror[1, 3] = -0.035  # the far head's other half
    cands = list(cands) + [Grasp(pose=mirror, width=cands[5].width, score=0.3)]
    kw = dict(object_name="hammer", task="hammer a nail")
    said = [0.0, 0.0, 0.0, 0.0, 0.002, 0.015, 0.010]  # 5 has the most room, none has 2 cm
    s = select_grasp(cands, parts, pts, obj, "handle", hand_clearances=said, **kw)
    assert s.index == 5 and "leaves the most room" in s.reason
    hold = [0.9, 0.9, 0.9, 0.9, 0.9, 0.3, 0.8]
    s = select_grasp(cands, parts, pts, obj, "handle", hand_clearances=said, hold_probabilities=hold, **kw)
    assert s.index == 6 and "0.80 chance to hold" in s.reason
    # when no candidate off the handle is likely to hold, the room decides again
    hold = [0.9, 0.9, 0.9, 0.9, 0.9, 0.3, 0.2]
    assert select_grasp(cands, parts, pts, obj, "handle", hand_clearances=said, hold_probabilities=hold, **kw).index == 5
