"""The record of what the part reasoning did: one :class:`ReasoningStep` per change, and the result."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from llm_handover.core.types import PartGeometry, PartMask
from llm_handover.errors import InputError

#: Step names, in pipeline order.
STEPS = ("refine.input", "refine.spill", "refine.duplicate", "refine.overlap", "missing", "unlabelled", "restore",
         "hidden")

GEOMETRY = "geometry"


@dataclass(frozen=True)
class ReasoningStep:
    """One decision. ``decided_by`` is ``"geometry"`` or the id of the reasoner call that decided it."""

    # the JSON schema of a run forbids other keys here, whichever pydantic writes it (2.14 inherits the
    # parent model's extra="forbid" into stdlib dataclasses, 2.13 does not); a plain dict: no import
    __pydantic_config__ = {"extra": "forbid"}

    step: str
    part: str
    change: str
    why: str
    decided_by: str = GEOMETRY

    def __post_init__(self) -> None:
        if self.step not in STEPS:
            raise InputError(f"ReasoningStep.step must be one of {STEPS}, got {self.step!r}")
        if not self.decided_by:
            raise InputError("ReasoningStep.decided_by must be 'geometry' or a reasoner call id, got ''")

    def to_dict(self) -> dict[str, str]:
        return {"step": self.step, "part": self.part, "change": self.change, "why": self.why,
                "decided_by": self.decided_by}


@dataclass(frozen=True)
class PartReasoningResult:
    """Output of :func:`refine_parts`.

    ``parts``: final image-size masks, each inside the object mask; names from the part list, merged labels
    ("shaft+tip") or new part names. ``geometries``: per final part name, in the world frame when the frame
    has ``cam2world``, else the camera frame; plus ``"object"``. ``unidentified``: part names that could not
    be found. ``report``: every step, in order. ``calls``: one record per reasoner call (id, kind, query,
    answer). ``timings_ms``: "total", "reasoner" (time inside reasoner calls) and "geometry" (the rest).
    """

    parts: list[PartMask]
    geometries: dict[str, PartGeometry]
    unidentified: list[str]
    report: list[ReasoningStep]
    n_llm_calls: int
    calls: list[dict[str, Any]] = field(default_factory=list)
    timings_ms: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "parts", list(self.parts))
        object.__setattr__(self, "unidentified", list(self.unidentified))
        object.__setattr__(self, "report", list(self.report))

    @property
    def part_names(self) -> list[str]:
        return [p.name for p in self.parts]

    def mask_of(self, name: str) -> PartMask:
        for p in self.parts:
            if p.name == name:
                return p
        raise InputError(f"no final part {name!r}; parts are {self.part_names}")

    def steps(self, step: str) -> list[ReasoningStep]:
        return [s for s in self.report if s.step == step]

    def to_dict(self) -> dict[str, Any]:
        return {
            "parts": [{"name": p.name, "area_px": p.mask.area, "source": p.source} for p in self.parts],
            "geometries": {k: g.to_dict() for k, g in self.geometries.items()},
            "unidentified": list(self.unidentified),
            "report": [s.to_dict() for s in self.report],
            "n_llm_calls": self.n_llm_calls,
            "calls": list(self.calls),
            "timings_ms": dict(self.timings_ms),
        }

    def report_markdown(self) -> str:
        lines = ["| step | part | change | why | decided by |", "|---|---|---|---|---|"]
        for s in self.report:
            lines.append(f"| {s.step} | {s.part} | {s.change} | {s.why} | {s.decided_by} |")
        if self.unidentified:
            lines.append("")
            lines.append("Unidentified parts: " + ", ".join(self.unidentified))
        lines.append("")
        lines.append(f"Reasoner calls: {self.n_llm_calls}")
        return "\n".join(lines)
