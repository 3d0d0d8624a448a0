"""Stage 1's config: which reasoner answers the task-reasoning (and every later) query."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ReasoningConfig:
    # None: the embedded offline default; else a name of llm.REASONER_NAMES ("openai:<model>", ...)
    reasoner: str | None = None
