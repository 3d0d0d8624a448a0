"""Stage 1's config: which reasoner answers the task-reasoning (and every later) query."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ReasoningConfig:
    # None: the embedded offline default; else a name of llm.REASONER_NAMES ("openai:<model>", ...)
    reasoner: str | None = None
    # one model call's budget in seconds, retries included (None: LLM_HANDOVER_LLM_TIMEOUT_S, else 60)
    llm_timeout_s: float | None = None
