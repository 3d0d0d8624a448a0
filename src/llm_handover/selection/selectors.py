"""Grasp selectors, by name (:data:`SELECTORS`).

* ``llm`` -- the paper's: the reasoner gets the object and part geometry (centre, bounds, axis,
  length), the candidates (position, approach and closing directions, width, score, nearest part,
  distance to the human part) and the human grasp part, and returns an index;
* ``llm-nG`` -- ablation: only part/object centres and the candidates' poses (no bounds, axes,
  lengths, nearest parts or distances);
* ``llm-nH`` -- ablation: full geometry but no human grasp part;
* ``heuristic`` -- rerank to avoid the human part: the candidate whose centre is farthest from the
  human part's centre (ties: generator score);
* ``planner`` -- the generator's best score;
* ``random`` -- uniform, seeded.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from llm_handover.core.registry import Registry
from llm_handover.core.types import Grasp, PartGeometry
from llm_handover.errors import InputError, NoFeasibleGraspError
from llm_handover.selection.features import CandidateFeatures, candidate_features

log = logging.getLogger(__name__)

@dataclass(frozen=True)
class SelectorInputs:
    """What a selector sees: the candidates, their features, the perceived parts and the task."""

    candidates: Sequence[Grasp]
    features: Sequence[CandidateFeatures]
    parts: Mapping[str, PartGeometry]
    part_points: Mapping[str, np.ndarray] | None
    object_geometry: PartGeometry
    human_part: str | None  # as named by task reasoning
    known_human: str | None  # the human part when it has geometry, else None
    reasoner: Any
    seed: int
    object_name: str
    task: str
    robot_part: str | None
    hand_clearances: Sequence[float] | None
    hold_probabilities: Sequence[float] | None


#: selector(inputs) -> (index, reason, llm calls, details); registered by name
#: a selection's details: the reasoner's backend and prompt hash (llm selectors), the chosen candidate's
#: distance to each part
Details = dict[str, "str | dict[str, float]"]
SelectorFn = Callable[[SelectorInputs], "tuple[int, str, int, Details]"]
SELECTORS: Registry[SelectorFn] = Registry("grasp selector")


@SELECTORS.register("planner")
def _planner(x: SelectorInputs) -> tuple[int, str, int, Details]:
    i = int(np.argmax([g.score for g in x.candidates]))
    return i, f"highest generator score {x.candidates[i].score:.3f}", 0, {}


@SELECTORS.register("random")
def _random(x: SelectorInputs) -> tuple[int, str, int, Details]:
    i = int(np.random.default_rng(x.seed).integers(len(x.candidates)))
    return i, f"uniform random choice (seed {x.seed})", 0, {}


@SELECTORS.register("heuristic")
def _heuristic(x: SelectorInputs) -> tuple[int, str, int, Details]:
    cands, known_human = x.candidates, x.known_human
    if known_human is None:
        return int(np.argmax([g.score for g in cands])), "no human part known: highest generator score", 0, {}
    hc = (x.parts[known_human].center if known_human in x.parts
          else np.asarray(x.part_points[known_human], float).mean(0))
    d = np.array([np.linalg.norm(g.center - hc) for g in cands])
    s = np.array([g.score for g in cands])
    i = int(np.lexsort((-s, -np.round(d, 3)))[0])
    return i, f"farthest from the {known_human} centre ({d[i]:.3f} m)", 0, {}


def _llm_selector(variant: str) -> SelectorFn:
    """The paper's selector (``llm``) and its ablations (``llm-nG``: centres only, ``llm-nH``: no human part)."""

    def select(x: SelectorInputs) -> tuple[int, str, int, Details]:
        reasoner = x.reasoner
        if reasoner is None:
            from llm_handover.llm import make_reasoner

            reasoner = make_reasoner(None)
        cands = x.candidates
        detail = "centers" if variant == "llm-nG" else "full"
        # a human part named but not perceived is still named: the reasoner knows the person's part is
        # unseen (small, hidden or merged into a neighbour) rather than unknown
        hp = None if variant == "llm-nH" else (x.known_human or x.human_part)
        if x.hand_clearances is not None and len(x.hand_clearances) != len(cands):
            raise InputError(f"hand_clearances has {len(x.hand_clearances)} values for {len(cands)} candidates")
        if x.hold_probabilities is not None and len(x.hold_probabilities) != len(cands):
            raise InputError(f"hold_probabilities has {len(x.hold_probabilities)} values for {len(cands)} candidates")
        q = build_query(x.features, x.parts, x.object_geometry, hp, x.object_name, x.task,
                        robot_part=None if variant == "llm-nH" else x.robot_part, detail=detail,
                        hand_clearances=x.hand_clearances if x.known_human else None,
                        hold_probabilities=x.hold_probabilities)
        from llm_handover.llm import ask_with_fallback

        before = int(getattr(reasoner, "n_calls", 0))
        ans, fallback = ask_with_fallback(reasoner, q)  # a failed model: the offline selector, and it says so
        calls = int(getattr(reasoner, "n_calls", 0)) - before
        details = {"backend": getattr(ans, "backend", ""), "prompt_hash": getattr(ans, "prompt_hash", "")}
        if fallback:
            details["fallback"] = fallback
        from llm_handover.core.text import printable

        return int(ans.value.index), printable(ans.value.reasoning), calls, details  # model text: no escapes

    return select


for _variant in ("llm", "llm-nG", "llm-nH"):
    SELECTORS.register(_variant, _llm_selector(_variant))


@dataclass(frozen=True)
class Selection:
    """The chosen grasp: ``index`` into the candidates, ``part`` its nearest part, ``reason`` why,
    ``n_llm_calls`` model calls made (0 for the offline reasoner and the non-LLM selectors)."""

    grasp: Grasp
    index: int
    part: str | None
    selector: str
    reason: str
    n_llm_calls: int = 0
    details: Mapping[str, str | Mapping[str, float]] = field(default_factory=dict)


def _r(v, d=3):
    return tuple(round(float(x), d) for x in v)


def build_query(
    feats: Sequence[CandidateFeatures],
    parts: Mapping[str, PartGeometry],
    object_geometry: PartGeometry,
    human_part: str | None,
    object_name: str,
    task: str,
    robot_part: str | None = None,
    detail: str = "full",
    hand_clearances: Sequence[float] | None = None,
    hold_probabilities: Sequence[float] | None = None,
):
    """The ``grasp_selection`` query for these candidates (``detail``: "full" or "centers")."""
    from llm_handover.llm import GeometryInfo, GraspCandidate, GraspSelectionQuery

    full = detail == "full"
    cands = []
    for f in feats:
        cands.append(GraspCandidate(
            index=f.index,
            position=_r(f.center),
            approach=_r(f.approach, 2),
            closing=_r(f.closing, 2),
            width=round(f.width, 3),
            score=round(f.score, 3),
            part=f.nearest_part if full else None,
            distance_to_human_part=(round(f.distances[human_part], 3)
                                    if full and human_part and human_part in f.distances else None),
            hand_clearance_to_human_part=(round(float(hand_clearances[f.index]), 3)
                                          if full and human_part and hand_clearances is not None
                                          and np.isfinite(hand_clearances[f.index]) else None),
            hold_probability=(round(float(hold_probabilities[f.index]), 2)
                              if full and hold_probabilities is not None else None),
        ))
    part_infos = [GeometryInfo.from_part(g, name=n) for n, g in parts.items() if n != "object"]
    return GraspSelectionQuery(
        object_name=object_name or "object",
        task=task or "use it",
        human_grasp_part=human_part,
        robot_grasp_part=robot_part,
        object=GeometryInfo.from_part(object_geometry, name="object"),
        parts=part_infos,
        candidates=cands,
        geometry_detail="full" if full else "centers",
    )


def select_grasp(
    candidates: Sequence[Grasp],
    parts: Mapping[str, PartGeometry],
    part_points: Mapping[str, np.ndarray] | None,
    object_geometry: PartGeometry,
    human_part: str | None,
    selector: str = "llm",
    reasoner: Any = None,
    seed: int = 0,
    object_name: str = "",
    task: str = "",
    robot_part: str | None = None,
    hand_clearances: Sequence[float] | None = None,
    hold_probabilities: Sequence[float] | None = None,
) -> Selection:
    """Choose one of ``candidates`` (all in the frame of ``parts``/``part_points``).

    ``human_part``: the part the person will hold (None: unknown; the LLM-nH ablation ignores it).
    ``hand_clearances``: per candidate, the distance from the Panda hand closed on the object to the
    human part's points (the grasping stage's box model; the caller computes it), shown to the ``llm``
    selector.
    ``hold_probabilities``: per candidate, the estimate that it holds the object through lift, carry and
    hold (:func:`llm_handover.grasping.hold.hold_probabilities`), shown to the ``llm`` selector.
    ``reasoner``: for the ``llm*`` selectors (default: the embedded offline reasoner).
    """
    select = SELECTORS.get(selector)
    cands = list(candidates)
    if not cands:
        raise NoFeasibleGraspError("no grasp candidates to select from", reason="no_candidates")
    for g in cands:
        if not isinstance(g, Grasp):
            raise InputError(f"candidates must be Grasp values, got {type(g).__name__}")
    feats = candidate_features(cands, parts, part_points)
    known_human = human_part if human_part and (human_part in (part_points or {}) or human_part in parts) else None
    if human_part and not known_human:
        log.warning("human part %r has no geometry among %s; selecting without it", human_part, sorted(parts))
    i, reason, calls, details = select(SelectorInputs(
        cands, feats, parts, part_points, object_geometry, human_part, known_human, reasoner, seed, object_name,
        task, robot_part, hand_clearances, hold_probabilities))
    f = feats[i]
    details.setdefault("distances", {k: round(v, 4) for k, v in f.distances.items()})
    return Selection(grasp=cands[i], index=i, part=f.nearest_part, selector=selector, reason=reason,
                     n_llm_calls=calls, details=details)
