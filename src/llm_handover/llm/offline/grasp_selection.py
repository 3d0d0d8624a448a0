"""Offline solver for ``grasp_selection`` queries: the embedded reasoner's choice of a robot grasp.

It reasons only from the geometry in the query, the way the prompt asks an LLM to:

* a candidate on the human grasp part (its nearest part) or closer than 2.5 cm to it is out;
* the fingers reach past the grasp centre: half the jaw opening plus a finger's thickness along the
  closing axis, the finger length back along the approach, so the distance to the human part must
  exceed that reach in the direction of the human part (clearance); when the query gives each
  candidate's measured hand clearance, that is used instead and must be at least 2 cm;
* a gripper that comes from the human part's side (approach pointing away from it) puts its body over
  that part, which is worse;
* among the candidates that keep the human part free, prefer more distance from it (up to 6 cm: part
  boundaries seen by a camera are uncertain), finger clearance, a higher generator score, the stated
  robot grasp part, a grasp near the object's centre (its weight twists a grasp held far from it), and,
  when the query gives it, a higher estimated chance that the grasp holds the object (the sim-trained
  hold model of ``llm_handover.grasping.hold``: pads that hang over an end, a weight far off the grasp);
* when no candidate keeps it free, the most clearance among those off the human part that are likely
  to hold (estimated chance >= 0.5, when the query gives it and some candidate reaches it; ties within
  1 mm broken by the same trade-off), and when every
  candidate touches it as seen, one far from its centre (relative to the object's length) that holds.

When the human part is named but was not perceived (no geometry), it is probably small, hidden or
merged where the perceived parts meet: a well-scored grasp near the centre and away from the seams
between the perceived parts is taken. With only centres (the LLM-nG ablation) the nearest part and the distances are estimated from the part
centres; without a human part (LLM-nH) it takes a well-scored grasp near the object's centre.
No answer is keyed to an object or a benchmark case.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from llm_handover.core.geometry import box_distance
from llm_handover.llm.queries.grasp_selection import GraspSelectionAnswer
from llm_handover.llm.reasoner import OfflineContext, register_offline_solver

#: Franka Panda finger dimensions the reach estimate uses (grasping/gripper.py measures them)
FINGER_THICKNESS_M = 0.0264
FINGER_HALF_WIDTH_M = 0.0105
FINGER_LENGTH_M = 0.044
MIN_DISTANCE_M = 0.025
MIN_CLEARANCE_M = 0.005
#: when the query gives each candidate's measured hand clearance: the handover rule's 2 cm
MIN_HAND_CLEARANCE_M = 0.02
SAFE_DISTANCE_M = 0.06
#: hand clearance beyond which more does not count (a camera's part boundary is uncertain by 1-3 cm: a
#: plier's perceived jaws reach 2-3 cm into its handles when its pivot is not seen)
SAFE_CLEARANCE_M = 0.05
#: when no candidate keeps the 2 cm: candidates whose estimated chance to hold is below this are left
#: out while another reaches it (a grasp that falls fails for sure; a perceived clearance under 2 cm
#: often is not: the perceived boundary is uncertain by a centimetre or more)
HOLD_FLOOR = 0.5
#: when no candidate keeps the 2 cm, hand clearances this close to the best one count as equal
CLEARANCE_TIE_M = 0.001
#: how the offline solver trades its cues off (see ``solve``). ``hold`` 3 since session 9 (was 1): with the
#: per-class hold model, replayed on recorded trials (benchmarks/replay_selection.py) of sets its model
#: was not fitted on, HSR +9 of 525 handovers (+3 / +6 on two folds) and +2 of 150 on two later sets
#: (CHANGELOG.md, session 9)
WEIGHTS = {"distance": 0.5, "centre": 0.6, "clearance": 0.3, "score": 0.35, "side": 0.15, "robot_part": 0.1,
           "torque": 0.4, "hold": 3.0}


def _hold(c) -> float:
    """The candidate's estimated chance of holding the object (0 for every candidate when the query does
    not give it, so it does not rank them)."""
    v = getattr(c, "hold_probability", None)
    return 0.0 if v is None else float(np.clip(v, 0.0, 1.0))


def _hold_note(c) -> str:
    """The rationale's mention of the candidate's hold estimate ("" when the query has none)."""
    v = getattr(c, "hold_probability", None)
    return "" if v is None else f", estimated {v:.2f} chance to hold"


def _v(x) -> np.ndarray | None:
    return None if x is None else np.asarray(x, float)


def _box_distance(p: np.ndarray, lo, hi) -> float:
    return float(box_distance(p, lo, hi))


def _reach(c, u: np.ndarray) -> float:
    """How far the fingers extend from the grasp centre in direction ``u``."""
    a, y = _v(c.approach), _v(c.closing)
    if a is None or y is None:
        return 0.5 * float(c.width or 0.08) + FINGER_THICKNESS_M
    x = np.cross(y, a)
    w = float(c.width if c.width is not None else 0.08)
    return (abs(float(y @ u)) * (0.5 * w + FINGER_THICKNESS_M) + abs(float(x @ u)) * FINGER_HALF_WIDTH_M
            + max(0.0, -float(a @ u)) * FINGER_LENGTH_M)


@register_offline_solver("grasp_selection")
def solve(query: Any, ctx: OfflineContext) -> GraspSelectionAnswer:
    i = query.input
    cands = list(i.candidates)
    parts = {p.name: p for p in i.parts}
    human = i.human_grasp_part if i.human_grasp_part in parts else None
    scores = np.array([float(c.score or 0.0) for c in cands])
    s_norm = (scores - scores.min()) / (np.ptp(scores) + 1e-9) if len(cands) > 1 else np.ones(1)

    unseen = human is None and bool(i.human_grasp_part) and i.geometry_detail == "full" and len(parts) >= 2 and all(
        g.bounds_min is not None for g in parts.values())
    if unseen:
        return _solve_unseen(i, cands, parts, scores, s_norm, ctx)
    if human is None:
        oc = np.asarray(i.object.center, float)
        L = float(i.object.length or 0.1)
        d = np.array([np.linalg.norm(np.asarray(c.position) - oc) for c in cands])
        hold = np.array([_hold(c) for c in cands])
        util = 0.6 * s_norm - 0.4 * np.clip(d / max(L, 1e-3), 0, 1) + WEIGHTS["hold"] * hold
        k = int(np.argmax(util))
        why = (f"no human part is given, so candidate {k} is chosen as a secure grasp: generator score "
               f"{scores[k]:.2f}, {d[k]:.3f} m from the object's centre"
               + _hold_note(cands[k]))
        return GraspSelectionAnswer(reasoning=why, index=k)

    hp = parts[human]
    hc = np.asarray(hp.center, float)
    centers_only = i.geometry_detail == "centers" or hp.bounds_min is None
    rows = []
    for c in cands:
        p = np.asarray(c.position, float)
        if centers_only:
            dists = {n: float(np.linalg.norm(p - np.asarray(g.center))) for n, g in parts.items()}
            nearest = min(dists, key=dists.get)
            d_h = dists[human]
        else:
            nearest = c.part
            d_h = (float(c.distance_to_human_part) if c.distance_to_human_part is not None
                   else _box_distance(p, hp.bounds_min, hp.bounds_max))
            if nearest is None:
                nearest = min(parts, key=lambda n: _box_distance(p, parts[n].bounds_min, parts[n].bounds_max))
        u = hc - p
        u = u / (np.linalg.norm(u) + 1e-9)
        if not centers_only and c.hand_clearance_to_human_part is not None:  # measured from the hand model
            clearance = float(c.hand_clearance_to_human_part)
        else:
            clearance = d_h - (0.0 if centers_only else _reach(c, u))
        a = _v(c.approach)
        from_human_side = 0.0 if a is None else max(0.0, -float(a @ u))
        rows.append((nearest, d_h, clearance, from_human_side))
    measured = not centers_only and any(c.hand_clearance_to_human_part is not None for c in cands)
    min_cl = 0.0 if centers_only else (MIN_HAND_CLEARANCE_M if measured else MIN_CLEARANCE_M)
    away = [k for k, (n, d_h, cl, _) in enumerate(rows) if n != human and d_h >= MIN_DISTANCE_M]
    ok = [k for k in away if rows[k][2] >= min_cl]

    L = float(i.object.length or 0.1)
    oc = np.asarray(i.object.center, float)

    def util(k: int) -> float:
        # distance from the human part first (part boundaries seen by a camera are uncertain by a few
        # centimetres, so more distance is safer, up to SAFE_DISTANCE_M), and from the human part's
        # centre relative to the object's length (robust to a mislabelled strip of the part); then
        # finger clearance, score, the approach side and the preferred robot part
        n, d_h, cl, side = rows[k]
        c_h = float(np.linalg.norm(np.asarray(cands[k].position, float) - hc)) / max(L, 1e-3)
        u = (WEIGHTS["distance"] * min(d_h, SAFE_DISTANCE_M) / SAFE_DISTANCE_M
             + WEIGHTS["centre"] * min(c_h, 1.0)
             + WEIGHTS["clearance"] * min(max(cl, 0.0), SAFE_CLEARANCE_M) / SAFE_CLEARANCE_M
             + WEIGHTS["score"] * s_norm[k] - WEIGHTS["side"] * side
             # the object's weight twists a grasp far from its centre (centroid ~ centre of mass)
             - WEIGHTS["torque"] * min(float(np.linalg.norm(np.asarray(cands[k].position, float) - oc)) / max(L, 1e-3), 1.0))
        if i.robot_grasp_part and n == i.robot_grasp_part:
            u += WEIGHTS["robot_part"]
        return u + WEIGHTS["hold"] * _hold(cands[k])

    if ok:
        k = max(ok, key=util)
        n, d_h, cl, _ = rows[k]
        why = (f"the person holds the {human}; {len(ok)} of {len(cands)} candidates keep it free. Candidate {k} "
               f"lies on the {n}, {d_h:.3f} m from the {human}"
               + ("" if centers_only else f" with {cl:.3f} m clearance beyond the fingers")
               + f", generator score {scores[k]:.2f}"
               + _hold_note(cands[k]))
    elif away:
        # off the human part, but the fingers may come close to it: the most room first (it is what
        # fails), then among those within CLEARANCE_TIE_M of it the same trade-off as above
        away = [j for j in away if _hold(cands[j]) >= HOLD_FLOOR] or away
        best = max(rows[j][2] for j in away)
        k = max((j for j in away if rows[j][2] >= best - CLEARANCE_TIE_M), key=util)
        n, d_h, cl, _ = rows[k]
        why = (f"the person holds the {human}; no candidate keeps the fingers clearly off it, so candidate {k} on "
               f"the {n}, {d_h:.3f} m away, leaves the most room ({cl:.3f} m beyond the fingers)"
               + _hold_note(cands[k]))
    else:
        # every candidate touches the human part as seen (it may cover most of the object, or be
        # over-segmented): the candidate farthest from its centre is the least likely to be on it --
        # relative to the object's length, and among those far enough, one that holds the object
        c_h = np.array([float(np.linalg.norm(np.asarray(c.position, float) - hc)) for c in cands])
        far = (c_h + np.array([r[1] for r in rows])) / max(L, 1e-3)
        k = int(np.argmax(far + WEIGHTS["hold"] * np.array([_hold(c) for c in cands])))
        why = (f"no candidate is clearly away from the {human}; candidate {k} is far from its centre "
               f"({c_h[k]:.3f} m) and {rows[k][1]:.3f} m from its surface" + _hold_note(cands[k]))
    ctx.notes["feasible"] = ok
    return GraspSelectionAnswer(reasoning=why, index=int(k))


#: the unseen-human-part case (see ``_solve_unseen``)
UNSEEN_WEIGHTS = {"seam": 0.5, "score": 0.6, "centre": 0.4, "hold": 1.0}
SEAM_CAP_FRACTION = 0.4
SEAM_FLOOR_M = 0.015


def _solve_unseen(i: Any, cands: list, parts: dict, scores: np.ndarray, s_norm: np.ndarray, ctx: OfflineContext):
    """The person's part is named but the camera did not find it among the parts: it is small, hidden
    or merged into a neighbouring part, most likely where the perceived parts meet. So besides a good
    score near the object's centre, prefer a grasp deep inside one perceived part, far from the others'
    bounds: nothing within ``SEAM_FLOOR_M`` (part bounds are that uncertain), full credit from
    ``SEAM_CAP_FRACTION`` of the object's length."""
    oc = np.asarray(i.object.center, float)
    L = float(i.object.length or 0.1)
    rows = []
    for c in cands:
        p = np.asarray(c.position, float)
        box = {n: _box_distance(p, g.bounds_min, g.bounds_max) for n, g in parts.items()}
        own = c.part if c.part in parts else min(box, key=box.get)
        seam = min(v for n, v in box.items() if n != own)
        rows.append((own, seam, float(np.linalg.norm(p - oc))))
    w = UNSEEN_WEIGHTS
    cap = max(SEAM_CAP_FRACTION * L, 2 * SEAM_FLOOR_M)
    seam_credit = np.clip((np.array([r[1] for r in rows]) - SEAM_FLOOR_M) / (cap - SEAM_FLOOR_M), 0.0, 1.0)
    util = [w["score"] * s_norm[k] - w["centre"] * min(rows[k][2] / max(L, 1e-3), 1.0) + w["seam"] * seam_credit[k]
            + w["hold"] * _hold(cands[k]) for k in range(len(cands))]
    k = int(np.argmax(util))
    own, seam, dc = rows[k]
    why = (f"the person holds the {i.human_grasp_part}, which is not among the perceived parts "
           f"({', '.join(parts)}): it is probably small or merged where they meet, so candidate {k} lies on "
           f"the {own}, {seam:.3f} m from the other parts' bounds, generator score {scores[k]:.2f}, "
           f"{dc:.3f} m from the object's centre"
           + _hold_note(cands[k]))
    return GraspSelectionAnswer(reasoning=why, index=k)
