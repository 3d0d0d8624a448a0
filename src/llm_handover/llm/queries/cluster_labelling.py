"""Unlabelled-cluster labelling: does each significant unlabelled cluster belong to an existing part, or
is it a new part?  Paper, stage 3(b) "label unlabelled clusters". All significant clusters of a scene go
in one query (one call), each answered in ``labels``."""

from __future__ import annotations

import json
from typing import ClassVar, Literal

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


class ClusterLabellingInput(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    object_name: str = Field(min_length=1)
    part_names: list[str] = Field(min_length=1)  # the part list of this run
    object: ObjectLayoutInfo
    table: TableInfo | None = None
    labelled_parts: list[LayoutInfo] = Field(min_length=1)
    clusters: list[ClusterInfo] = Field(min_length=1)  # index = position in this list
    new_part_candidates: list[str] = Field(default_factory=list)  # unused part names that a new part may take


class ClusterLabel(BaseModel):
    model_config = ConfigDict(extra="forbid")

    cluster: StrictInt  # `true` is not a cluster index
    decision: Literal["existing", "new"]
    part: str  # the existing part it belongs to, or the new part's name


class ClusterLabellingAnswer(BaseModel):
    model_config = ConfigDict(extra="forbid")

    reasoning: str = Field(min_length=1)
    labels: list[ClusterLabel]  # one per cluster


class ClusterLabellingQuery(Query[ClusterLabellingInput, ClusterLabellingAnswer]):
    kind: ClassVar[str] = "cluster_labelling"
    Input = ClusterLabellingInput
    Answer = ClusterLabellingAnswer
    max_tokens: ClassVar[int] = 600

    def fields(self) -> dict[str, str]:
        i = self.input
        existing = [p.name for p in i.labelled_parts]
        return {
            "object": i.object_name,
            "part_names": ", ".join(i.part_names),
            "object_geometry": i.object.describe()[2:],
            "table": describe_table(i.table),
            "labelled_parts": describe_all(list(i.labelled_parts)),
            "existing_json": json.dumps(existing),
            "clusters": "\n".join(f"- cluster {k}: " + c.describe()[2:] for k, c in enumerate(i.clusters)),
            "max_index": str(len(i.clusters) - 1),
            "n_clusters": str(len(i.clusters)),
            "new_candidates": ", ".join(i.new_part_candidates) or "(any new part name)",
            "new_candidates_json": json.dumps(i.new_part_candidates) if i.new_part_candidates else "a short new name",
        }

    def check(self, answer: ClusterLabellingAnswer) -> ClusterLabellingAnswer:
        existing = [p.name for p in self.input.labelled_parts]
        n = len(self.input.clusters)
        seen: set[int] = set()
        new_names: set[str] = set()
        out = []
        for lab in answer.labels:
            check_index(lab.cluster, n, "labels.cluster")
            if lab.cluster in seen:
                raise ModelRetry(f"cluster {lab.cluster} is labelled twice; give each cluster one label")
            seen.add(lab.cluster)
            if lab.decision == "existing":
                part = check_part_name(lab.part, existing, "labels.part")
            else:
                part = lab.part.strip()
                if not part:
                    raise ModelRetry(f"cluster {lab.cluster}: the new part's name is empty; name it")
                if part.lower() in {e.lower() for e in existing}:
                    raise ModelRetry(f"cluster {lab.cluster}: part {part!r} already exists; answer 'existing' or a new name")
                if self.input.new_part_candidates and part.lower() in {c.lower() for c in self.input.new_part_candidates}:
                    part = check_part_name(part, self.input.new_part_candidates, "labels.part")
                if part in new_names:
                    raise ModelRetry(f"new part {part!r} is given to two clusters; one name per new part")
                new_names.add(part)
            out.append(ClusterLabel(cluster=lab.cluster, decision=lab.decision, part=part))
        missing = sorted(set(range(n)) - seen)
        if missing:
            raise ModelRetry(f"clusters {missing} have no label; label every cluster from 0 to {n - 1}")
        return answer.model_copy(update={"labels": out})
