"""Stage 1: Task Reasoning -- from the task text to the post-handover task and the human / robot parts."""

from llm_handover.reasoning.config import ReasoningConfig
from llm_handover.reasoning.task import (
    TaskReasoning,
    candidate_parts,
    object_from_task,
    reason_about_task,
    referring_from_task,
    task_from_utterance,
)

__all__ = ["ReasoningConfig", "TaskReasoning", "candidate_parts", "object_from_task", "reason_about_task", "referring_from_task",
           "task_from_utterance"]
