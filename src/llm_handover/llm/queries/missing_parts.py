"""Missing-part assignment: assign unlabelled point clusters to the parts that were not segmented.
Paper, stage 3(b) "detect missing parts" (ambiguous or several DBSCAN clusters)."""

from __future__ import annotations

import json
from typing import ClassVar

from pydantic import BaseModel, ConfigDict, Field, StrictInt

from llm_handover.llm.queries._common import describe_all
from llm_handover.llm.queries.part_refinement import (
    ClusterInfo,
    LayoutInfo,
    ObjectLayoutInfo,
    TableInfo,
    describe_table,
)
from llm_handover.llm.query import ModelRetry, Query, check_index, check_part_name


class MissingPartsInput(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    object_name: str = Field(min_length=1)
    part_names: list[str] = Field(min_length=1)  # every part of the object
    object: ObjectLayoutInfo
    table: TableInfo | None = None
    labelled_parts: list[LayoutInfo] = Field(default_factory=list)
    missing_parts: list[str] = Field(min_length=1)
    clusters: list[ClusterInfo] = Field(min_length=1)  # index = position in this list
    #: set when the clusters are the two pieces of one labelled mask cut where its cross-section changes:
    #: that mask's label; one piece keeps it, the other may be a missing part
    split_of: str | None = None


class ClusterAssignment(BaseModel):
    model_config = ConfigDict(extra="forbid")

    cluster: StrictInt  # `true` is not a cluster index
    part: str  # a missing part name, or "a+b" for a cluster that covers two missing parts


class MissingPartsAnswer(BaseModel):
    model_config = ConfigDict(extra="forbid")

    reasoning: str = Field(min_length=1)
    assignments: list[ClusterAssignment]  # clusters left out stay unlabelled


class MissingPartsQuery(Query[MissingPartsInput, MissingPartsAnswer]):
    kind: ClassVar[str] = "missing_parts"
    Input = MissingPartsInput
    Answer = MissingPartsAnswer
    max_tokens: ClassVar[int] = 600

    def fields(self) -> dict[str, str]:
        i = self.input
        clusters = "\n".join(f"- cluster {k}: " + c.describe()[2:] for k, c in enumerate(i.clusters))
        return {
            "object": i.object_name,
            "part_names": ", ".join(i.part_names),
            "object_geometry": i.object.describe()[2:],
            "table": describe_table(i.table),
            "labelled_parts": describe_all(list(i.labelled_parts)),
            "missing_parts": ", ".join(i.missing_parts),
            "missing_parts_json": json.dumps(i.missing_parts),
            "clusters": clusters,
            "n_clusters": str(len(i.clusters)),
            "max_index": str(len(i.clusters) - 1),
            "split_note": (f'The clusters are the two pieces of the mask labelled "{i.split_of}", cut where its '
                           f'cross-section changes: one piece keeps "{i.split_of}", the other may be a missing part.'
                           if i.split_of else ""),
        }

    def check(self, answer: MissingPartsAnswer) -> MissingPartsAnswer:
        n = len(self.input.clusters)
        seen: set[int] = set()
        used: set[str] = set()
        out = []
        for a in answer.assignments:
            check_index(a.cluster, n, "assignments.cluster")
            if a.cluster in seen:
                raise ModelRetry(f"cluster {a.cluster} is assigned twice; give each cluster at most one part")
            seen.add(a.cluster)
            if not a.part.strip():
                continue
            names = [check_part_name(p, self.input.missing_parts, "assignments.part") for p in a.part.split("+")]
            if used & set(names):
                raise ModelRetry(f"part(s) {sorted(used & set(names))} are assigned to more than one cluster")
            used |= set(names)
            out.append(ClusterAssignment(cluster=a.cluster, part="+".join(names)))
        if self.input.split_of and self.input.split_of not in used:
            raise ModelRetry(f'one of the two pieces must keep the label "{self.input.split_of}"')
        return answer.model_copy(update={"assignments": out})
