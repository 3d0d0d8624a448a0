"""Task Reasoning (paper stage 1): from the object and the post-handover task to the functional parts,
the human grasp part and the robot grasp part, with a chain-of-thought task description."""

from __future__ import annotations

import re

import logging
from dataclasses import asdict, dataclass
from typing import Any

from llm_handover.core.catalog import CLASS_PARTS, CLASSES
from llm_handover.core.text import printable
from llm_handover.errors import InputError
from llm_handover.llm import Reasoner, TaskReasoningQuery, ask_with_fallback, make_reasoner

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TaskReasoning:
    """Result of Task Reasoning.

    ``object_parts``: the task-relevant functional parts; ``parts``: every candidate part the reasoner
    chose from; ``parts_source``: "given", "catalog" (one of the 12 classes) or "inferred" (general
    part lexicon for an unknown object).
    """

    object_name: str
    task: str
    post_handover_task: str
    object_parts: tuple[str, ...]
    human_grasp_part: str
    robot_grasp_part: str
    parts: tuple[str, ...]
    parts_source: str
    reasoner: str
    n_calls: int
    latency_s: float
    prompt_hash: str = ""
    attempts: int = 1
    cached: bool = False
    #: False when the reasoner did not understand the task (unknown verb, unreadable language, a task that
    #: does not need the object's use) and answered with the object's default; ``understanding`` says why
    understood: bool = True
    understanding: str = ""
    #: set when the model failed and the embedded offline reasoner answered instead (why), else None
    fallback: str | None = None

    def __post_init__(self) -> None:
        if self.human_grasp_part == self.robot_grasp_part:
            raise InputError(f"human and robot grasp part are both {self.human_grasp_part!r}")
        for p in (self.human_grasp_part, self.robot_grasp_part, *self.object_parts):
            if p not in self.parts:
                raise InputError(f"part {p!r} is not among the candidate parts {list(self.parts)}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["object_parts"] = list(self.object_parts)
        d["parts"] = list(self.parts)
        d["latency_s"] = round(self.latency_s, 4)
        return d


_UTTERANCE_TASK = re.compile(
    r"\b(?:i need to|i want to|i'd like to|i would like to|i have to|so i can|so that i can|to help me|i must|"
    r"i'm going to|i am going to|i will)\s+(.+)$",
    re.IGNORECASE,
)


def task_from_utterance(text: str) -> str:
    """The post-handover task inside a request: 'Hand me the screwdriver, I need to tighten a screw' ->
    'tighten a screw'. A text without such a clause is returned unchanged (stripped)."""
    m = _UTTERANCE_TASK.search(text)
    if m and _states_condition(text[: m.start()]):  # "the handle is hot, I need to ..." : the condition matters
        return text.strip()
    task = m.group(1).strip().rstrip(".!") if m else text.strip()
    # "hammer a nail with it" -> "hammer a nail": the object is named separately
    return re.sub(r"\s+(?:with|using)\s+(?:it|this|that|them)$", "", task, flags=re.IGNORECASE)


def _states_condition(text: str) -> bool:
    from llm_handover.llm import CONDITIONS

    return any(w in CONDITIONS for w in re.findall(r"[a-z]+", text.lower()))


def candidate_parts(object_name: str, parts: list[str] | tuple[str, ...] | None = None) -> tuple[tuple[str, ...], str]:
    """The parts to reason over and where they came from ("given" | "catalog" | "inferred")."""
    if parts is not None:
        clean = [p.strip() for p in parts if p and p.strip()]
        if len(clean) < 2 or len({p.lower() for p in clean}) != len(clean):
            raise InputError(
                f"--parts must list at least two distinct part names, got {list(parts)!r}; e.g. --parts handle,blade"
            )
        return tuple(clean), "given"
    key = object_name.strip().lower()
    if key in CLASS_PARTS:
        return tuple(CLASS_PARTS[key]), "catalog"
    from llm_handover.llm import infer_parts

    return tuple(infer_parts(object_name)), "inferred"


def reason_about_task(
    object_name: str,
    task_text: str,
    parts: list[str] | tuple[str, ...] | None = None,
    reasoner: Reasoner | str | None = None,
) -> TaskReasoning:
    """Run Task Reasoning with ``reasoner`` (a :class:`Reasoner`, a name for
    :func:`~llm_handover.llm.reasoner.make_reasoner`, or None for the offline default)."""
    if not object_name or not object_name.strip():
        raise InputError("object name is empty; give the object, e.g. --object knife")
    if not task_text or not task_text.strip():
        raise InputError("task text is empty; give the post-handover task, e.g. --task 'cut bread'")
    if reasoner is None or isinstance(reasoner, str):
        reasoner = make_reasoner(reasoner)
    cand, source = candidate_parts(object_name, parts)
    query = TaskReasoningQuery(object_name=object_name.strip(), task=task_text.strip(), parts=list(cand))
    before = reasoner.n_calls
    ans, fallback = ask_with_fallback(reasoner, query)  # a failed model: the offline reasoner, and it says so
    v = ans.value
    return TaskReasoning(
        object_name=object_name.strip(),
        task=task_text.strip(),
        post_handover_task=printable(v.post_handover_task),  # model text: no terminal escapes
        object_parts=tuple(v.object_parts),
        human_grasp_part=v.human_grasp_part,
        robot_grasp_part=v.robot_grasp_part,
        parts=cand,
        parts_source=source,
        reasoner=reasoner.name,
        n_calls=reasoner.n_calls - before,
        latency_s=ans.latency_s,
        prompt_hash=ans.prompt_hash,
        attempts=ans.attempts,
        cached=ans.cached,
        understood=bool(ans.meta.get("understood", True)),
        understanding=str(ans.meta.get("understanding", "")),
        fallback=fallback,
    )


_HAND_ME = re.compile(
    r"\b(?:hand|pass|give|bring|get|fetch)\s+(?:me\s+)?(?:the|a|an|that|this|your)\s+([a-z][a-z \-]*?)"
    r"(?=\s*(?:,|\.|;|!|\?|$|\bso\b|\bto\b|\bbecause\b|\bi\b|\bplease\b|\bfor\b|\band\b))",
    re.IGNORECASE,
)


def object_from_task(task: str) -> str:
    """The object a task text asks for: a known class name in it, else the noun after "hand me the".

    Raises :class:`InputError` when neither is found (pass ``--object``).
    """
    low = task.lower()
    aliases = {c: [c, c + "s", c + "es"] for c in CLASSES}
    aliases["scissor"] += ["pair of scissors"]
    aliases["plier"] += ["pair of pliers"]
    aliases["spraying bottle"] += ["spray bottle", "sprayer"]
    aliases["mug"] += ["cup"]
    best = None
    for cls in sorted(CLASSES, key=len, reverse=True):  # "spraying bottle" before "bottle"
        for a in aliases[cls]:
            m = re.search(rf"\b{re.escape(a)}\b", low)
            if m and (best is None or m.start() < best[1]):
                best = (cls, m.start())
        if best and best[0] == cls:
            break
    if best:
        return best[0]
    m = _HAND_ME.search(task)
    if m:
        return m.group(1).strip().lower()
    raise InputError(f"cannot tell which object the task {task!r} asks for; pass --object NAME")


_BEFORE = {  # a word right before the noun ("the left mug", "the bigger mug") -> (kind, value)
    **{w: ("side", "left") for w in ("left", "leftmost", "left-hand")},
    **{w: ("side", "right") for w in ("right", "rightmost", "right-hand")},
    **{w: ("distance", "nearer") for w in ("near", "nearer", "nearest", "closer", "closest", "front")},
    **{w: ("distance", "farther") for w in ("far", "farther", "farthest", "further", "furthest", "back", "rear")},
    **{w: ("size", "bigger") for w in ("big", "bigger", "biggest", "large", "larger", "largest")},
    **{w: ("size", "smaller") for w in ("small", "smaller", "smallest", "little", "tiny")},
    "gray": ("colour", "grey"),
}
_AFTER = (  # words after the noun ("the mug on the left", "the mug nearest to you")
    (r"(?:on|to|at)\s+(?:the|your|my)\s+left|on\s+the\s+left(?:-hand)?\s+side", ("side", "left")),
    (r"(?:on|to|at)\s+(?:the|your|my)\s+right|on\s+the\s+right(?:-hand)?\s+side", ("side", "right")),
    (r"(?:nearest|closest|nearer|closer)\s+(?:to\s+)?(?:you|the\s+camera|the\s+robot)|in\s+(?:the\s+)?front",
     ("distance", "nearer")),
    (r"(?:farthest|furthest|farther|further)\s+(?:away\s+)?(?:from\s+)?(?:you|the\s+camera|the\s+robot)?|"
     r"(?:at|in)\s+the\s+back|behind", ("distance", "farther")),
)


def referring_from_task(task: str, object_name: str) -> "ReferringPhrase | None":
    """The qualifier that says which ``object_name`` the task means, or None: "hand me the mug on the
    left" -> side/left; "the bigger mug" -> size/bigger; "the red mug" -> colour/red. Read from the words
    right before the noun (one or two) and right after it; the object noun itself stays as it is."""
    from llm_handover.core.referring import COLOUR_NAMES, ReferringPhrase

    low = " ".join(task.lower().split())
    noun = object_name.strip().lower()
    names = [noun + "es", noun + "s", noun] + (["cup"] if noun == "mug" else [])
    m = None
    for n in names:
        m = re.search(rf"\b(?:the|that|this|a|an|your)\s+((?:[a-z\-]+\s+){{0,2}}){re.escape(n)}\b", low)
        if m:
            break
    if m is None:
        return None
    for w in reversed(m.group(1).split()):
        if w in _BEFORE:
            k, v = _BEFORE[w]
            return ReferringPhrase(k, v, f"{w} {noun}")
        if w in COLOUR_NAMES:
            return ReferringPhrase("colour", w, f"{w} {noun}")
    rest = low[m.end():m.end() + 60]
    for pattern, (k, v) in _AFTER:
        a = re.match(rf"\s*(?:that\s+is\s+|which\s+is\s+|)({pattern})", rest)
        if a:
            return ReferringPhrase(k, v, f"{noun} {a.group(1)}")
    return None
