"""The part reasoning's single door to a reasoner: builds the query of a kind, asks, validates, counts.

Every call gets an id (``<kind>#<n>``) that the step report cites in ``decided_by``; ``calls`` keeps the
query and the answer of each call so a run can be audited and replayed.
"""

from __future__ import annotations

import logging
import time
from typing import Any

from llm_handover.errors import LLMAnswerError, LLMTimeoutError, ReasoningError

log = logging.getLogger(__name__)

KINDS = ("part_refinement", "missing_parts", "cluster_labelling")


class Consultant:
    """Asks ``reasoner`` (an LLM-layer :class:`~llm_handover.llm.reasoner.Reasoner`; ``None`` = the embedded
    offline reasoner) the part-reasoning query kinds; validation is the query's own ``check``."""

    def __init__(self, reasoner: Any, max_calls: int, fallback: bool = True):
        self.reasoner = reasoner
        self.reasoner_name = str(getattr(reasoner, "name", "offline")) if reasoner is not None else "offline"
        self.fallback = bool(fallback)
        self._offline: Any = None
        self.max_calls = int(max_calls)
        self.calls: list[dict[str, Any]] = []
        self.llm_ms = 0.0

    @property
    def n_calls(self) -> int:
        return len(self.calls)

    def ask(self, kind: str, payload: dict[str, Any]) -> tuple[dict[str, Any], str]:
        if kind not in KINDS:
            raise ReasoningError(f"unknown part-reasoning query kind {kind!r}; kinds are {KINDS}")
        if self.n_calls >= self.max_calls:
            raise ReasoningError(
                f"part reasoning reached its limit of {self.max_calls} reasoner calls for one scene; "
                "raise PartReasoningConfig.max_llm_calls if the scene really needs more")
        call_id = f"{kind}#{self.n_calls + 1}"
        t0 = time.perf_counter()
        try:
            answer, backend_id = self._ask(kind, payload)
        except (LLMAnswerError, LLMTimeoutError) as e:
            if not self.fallback:
                raise
            # the model gave no valid answer (after its re-prompts): the embedded offline solver decides
            # this call instead, and the report says so
            log.warning("part reasoning: %s failed on %s (%s); using the offline solver", self.reasoner_name, kind, e)
            answer, _ = self._ask(kind, payload, offline=True)
            backend_id = f"offline fallback: {self.reasoner_name} gave no valid answer"
        self.llm_ms += (time.perf_counter() - t0) * 1e3
        if backend_id:
            call_id = f"{call_id} ({backend_id})"
        self.calls.append({"id": call_id, "kind": kind, "query": payload, "answer": answer})
        log.debug("part reasoning call %s -> %s", call_id, answer)
        return answer, call_id

    def _ask(self, kind: str, payload: dict[str, Any], offline: bool = False) -> tuple[dict[str, Any], str]:
        from llm_handover.llm import OfflineReasoner, get_query_class

        if self.reasoner is None:
            self.reasoner = OfflineReasoner()
        if offline and self._offline is None:
            self._offline = OfflineReasoner()
        query = get_query_class(kind)(payload)
        answer = (self._offline if offline else self.reasoner).ask(query)
        value = answer.value.model_dump(mode="json")
        backend = str(getattr(answer, "backend", "") or getattr(self.reasoner, "name", ""))
        return to_internal(kind, payload, value), backend


def to_internal(kind: str, payload: dict[str, Any], value: dict[str, Any]) -> dict[str, Any]:
    """The validated answer in the form the steps use (``reason`` text, cluster ids, extend/new)."""
    reason = str(value.get("reasoning", ""))
    if kind == "part_refinement":
        return {"may_overlap": not bool(value["contradiction"]), "labels": list(value["labels"]), "reason": reason}
    if kind == "missing_parts":
        ids = [c["id"] for c in payload["clusters"]]
        return {"assignments": [{"cluster": ids[a["cluster"]], "part": a["part"]} for a in value["assignments"]],
                "reason": reason}
    if kind == "cluster_labelling":
        ids = [c["id"] for c in payload["clusters"]]
        return {"labels": [{"cluster": ids[x["cluster"]], "decision": "extend" if x["decision"] == "existing" else "new",
                            "part": x["part"]} for x in value["labels"]], "reason": reason}
    raise ReasoningError(f"unknown part-reasoning query kind {kind!r}")
