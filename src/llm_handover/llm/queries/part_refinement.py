"""Part refinement (semantic contradictions): two masks overlap, or several masks carry one label — may
they, and if not, which part is each mask more likely?  Paper, stage 3(b) "refine".

Also holds the layout-rich input pieces the three part-reasoning kinds share (``LayoutInfo``,
``MaskInfo``, ``ClusterInfo``, ``ObjectLayoutInfo``, ``TableInfo``): ``GeometryInfo`` plus where the
point set lies on the object (``axial_*``: position along the object's dominant axis, 0..1 from the end
at the axis' negative side), its cross-section ``width``, its share of the object's points and its
height above the table.
"""

from __future__ import annotations

import json
from typing import ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictBool

from llm_handover.llm.queries._common import GeometryInfo, describe_all
from llm_handover.llm.query import ModelRetry, Query, check_part_name


class LayoutInfo(GeometryInfo):
    """A part or cluster: geometry plus its place on the object."""

    width: float | None = None  # second principal extent (cross-section), metres
    thickness: float | None = None  # third principal extent, metres (flat parts: thickness << width)
    fraction_of_object: float | None = Field(default=None, ge=0.0, le=1.0)
    axial_min: float | None = None
    axial_max: float | None = None
    axial_center: float | None = None
    height_center: float | None = None  # above the table, metres
    height_max: float | None = None


class MaskInfo(LayoutInfo):
    id: str
    label: str


class Touch(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    part: str
    distance: float = Field(ge=0.0)


class ClusterInfo(LayoutInfo):
    id: str
    touches: list[Touch] = Field(default_factory=list)  # labelled parts within the adjacency distance
    touches_clusters: list[int] = Field(default_factory=list)  # other clusters of the same query it touches
    #: the tentative name the base segmenter gave the mask most of this cluster comes from (a prior, not a fact)
    segmenter_label: str | None = None


class ObjectLayoutInfo(GeometryInfo):
    width: float | None = None
    height_min: float | None = None
    height_max: float | None = None


class TableInfo(BaseModel):
    """The table setting: its up normal and offset in ``frame``, and how the object lies on it."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    normal: tuple[float, float, float]
    offset: float
    frame: str
    object_axis_to_up_cos: float = Field(ge=0.0, le=1.0)
    object_pose: Literal["upright", "tilted", "lying"]

    def describe(self) -> str:
        return (f"table normal (up) {list(self.normal)} in the {self.frame} frame; the object's dominant axis is "
                f"{self.object_pose} (|cos| to up = {self.object_axis_to_up_cos})")


def describe_table(t: TableInfo | None) -> str:
    return t.describe() if t is not None else "unknown (no table plane and no camera pose)"


class PartRefinementInput(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    object_name: str = Field(min_length=1)
    part_names: list[str] = Field(min_length=1)  # allowed labels
    object: ObjectLayoutInfo
    table: TableInfo | None = None
    question: Literal["overlap", "duplicate"]
    #: overlap: [contested mask (the one lying more inside the other), other mask];
    #: duplicate: every mask carrying the same label
    masks: list[MaskInfo] = Field(min_length=2)
    parts: list[LayoutInfo] = Field(default_factory=list)  # the other labelled parts
    missing_parts: list[str] = Field(default_factory=list)  # part names no mask carries
    overlap_fraction: float | None = Field(default=None, ge=0.0, le=1.0)  # share of the contested mask in the other


class PartRefinementAnswer(BaseModel):
    model_config = ConfigDict(extra="forbid")

    reasoning: str = Field(min_length=1)
    contradiction: StrictBool  # overlap: the two parts cannot overlap; duplicate: the label cannot hold for all
    labels: list[str]  # per mask, in order: the part it most likely is ("" = none of the parts)


class PartRefinementQuery(Query[PartRefinementInput, PartRefinementAnswer]):
    kind: ClassVar[str] = "part_refinement"
    Input = PartRefinementInput
    Answer = PartRefinementAnswer
    max_tokens: ClassVar[int] = 600

    def fields(self) -> dict[str, str]:
        i = self.input
        if i.question == "overlap":
            c, o = i.masks[0], i.masks[1]
            question = (f'Mask "{c.id}" labelled "{c.label}" overlaps mask "{o.id}" labelled "{o.label}": '
                        f"{(i.overlap_fraction or 0):.0%} of {c.id}'s points are also in {o.id}. Some part pairs may "
                        "overlap (a rim is a region of a body); distinct rigid parts cannot (a pan's handle never "
                        f"overlaps its cooking surface). If they cannot, say which part the mask {c.id} more likely is.")
        else:
            question = (f'{len(i.masks)} separate masks all carry the label "{i.masks[0].label}". Decide which mask '
                        "is that part and what each other mask more likely is (a missing part, or \"\" for none).")
        return {
            "object": i.object_name,
            "part_names": ", ".join(i.part_names),
            "labels_json": json.dumps([*i.part_names, ""]),
            "question": question,
            "object_geometry": i.object.describe()[2:],
            "table": describe_table(i.table),
            "masks": describe_all(list(i.masks)),
            "parts": describe_all(list(i.parts)),
            "missing_parts": ", ".join(i.missing_parts) or "(none)",
            "n_masks": str(len(i.masks)),
        }

    def json_schema(self) -> dict:
        n = len(self.input.masks)
        return {
            "type": "object",
            "properties": {
                "reasoning": {"type": "string", "minLength": 1},
                "contradiction": {"type": "boolean"},
                "labels": {"type": "array", "items": {"type": "string", "enum": [*self.input.part_names, ""]},
                           "minItems": n, "maxItems": n},
            },
            "required": ["reasoning", "contradiction", "labels"],
            "additionalProperties": False,
        }

    def check(self, answer: PartRefinementAnswer) -> PartRefinementAnswer:
        i = self.input
        if len(answer.labels) != len(i.masks):
            raise ModelRetry(f"labels must have {len(i.masks)} entries, one per mask in order; got {len(answer.labels)}")
        allowed = list(i.part_names)
        labels = []
        for k, lab in enumerate(answer.labels):
            if not lab.strip():
                labels.append("")
                continue
            names = [check_part_name(p, allowed, f"labels[{k}]") for p in lab.split("+")]
            labels.append("+".join(names))
        if i.question == "overlap":
            labels[1] = i.masks[1].label  # only the contested mask is in question
            if not answer.contradiction:
                labels[0] = i.masks[0].label
        else:
            shared = i.masks[0].label
            others = [x for x in labels if x and x != shared]
            if len(set(others)) != len(others):
                raise ModelRetry(f"labels {labels} give one part to several masks; each part at most once")
        return answer.model_copy(update={"labels": labels})
