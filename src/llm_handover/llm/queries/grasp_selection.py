"""Grasp selection: pick the index of the best robot grasp among spatially diverse candidates, so that
the human grasp part stays free.  Paper, stage 5 (with the LLM-nG / LLM-nH ablations)."""

from __future__ import annotations

from typing import ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictInt, model_validator

from llm_handover.llm.queries._common import GeometryInfo, GraspCandidate, describe_all
from llm_handover.llm.query import Query, check_index


class GraspSelectionInput(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    object_name: str = Field(min_length=1)
    task: str = Field(min_length=1)
    human_grasp_part: str | None = None  # None: the LLM-nH ablation
    robot_grasp_part: str | None = None
    object: GeometryInfo
    parts: list[GeometryInfo] = Field(default_factory=list)
    candidates: list[GraspCandidate] = Field(min_length=1)
    geometry_detail: Literal["full", "centers"] = "full"  # "centers": the LLM-nG ablation

    @model_validator(mode="after")
    def _indices(self) -> GraspSelectionInput:
        idx = [c.index for c in self.candidates]
        if idx != list(range(len(idx))):
            raise ValueError(f"candidate indices must be 0..{len(idx) - 1} in order, got {idx}")
        return self


class GraspSelectionAnswer(BaseModel):
    model_config = ConfigDict(extra="forbid")

    reasoning: str = Field(min_length=1)
    index: StrictInt  # `true` or "2" is not an index


class GraspSelectionQuery(Query[GraspSelectionInput, GraspSelectionAnswer]):
    kind: ClassVar[str] = "grasp_selection"
    Input = GraspSelectionInput
    Answer = GraspSelectionAnswer
    max_tokens: ClassVar[int] = 300

    def fields(self) -> dict[str, str]:
        i = self.input
        centers = i.geometry_detail == "centers"
        obj = i.object.centers_only() if centers else i.object
        parts = [p.centers_only() for p in i.parts] if centers else list(i.parts)
        human = (
            f"The person will hold the {i.human_grasp_part}; the robot must leave it free."
            if i.human_grasp_part
            else "Choose the grasp that best suits handing the object over for this task."
        )
        robot = f" The preferred robot grasp part is the {i.robot_grasp_part}." if i.robot_grasp_part else ""
        return {
            "object": i.object_name,
            "task": i.task,
            "human_sentence": human + robot,
            "object_geometry": obj.describe(),
            "parts": describe_all(parts),
            "candidates": "\n".join(c.describe() for c in i.candidates),
            "max_index": str(len(i.candidates) - 1),
        }

    def check(self, answer: GraspSelectionAnswer) -> GraspSelectionAnswer:
        check_index(answer.index, len(self.input.candidates), "index")
        return answer
