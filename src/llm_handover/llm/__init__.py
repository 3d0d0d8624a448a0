"""The LLM layer: chat-model backends (:mod:`.chat`), typed queries with package prompts
(:mod:`.query`, :mod:`.queries`, ``prompts/``), reasoners with re-prompting, caching and transcripts
(:mod:`.reasoner`) and the offline solvers that answer without any model (:mod:`.offline`).

See docs/llm_layer.md.
"""

from llm_handover._lazy import lazy_getattr
from llm_handover.llm.chat import (
    ChatMessage,
    ChatModel,
    ChatRequest,
    ChatResponse,
    FunctionModel,
    ScriptedModel,
    allow_model_requests,
    model_requests_allowed,
)
from llm_handover.llm.query import ModelRetry, Query, get_query_class, prompt_hash, query_kinds
from llm_handover.llm.reasoner import (
    Answer,
    LLMReasoner,
    OfflineContext,
    OfflineReasoner,
    REASONER_NAMES,
    REASONERS,
    Reasoner,
    ask_with_fallback,
    make_reasoner,
    register_offline_solver,
)

__all__ = [
    "CONDITIONS",
    "GRIP",
    "Answer",
    "GeometryInfo",
    "GraspCandidate",
    "GraspSelectionQuery",
    "TaskReasoningQuery",
    "expected_axial",
    "infer_parts",
    "ChatMessage",
    "ChatModel",
    "ChatRequest",
    "ChatResponse",
    "FunctionModel",
    "LLMReasoner",
    "ModelRetry",
    "prompt_hash",
    "query_kinds",
    "OfflineContext",
    "OfflineReasoner",
    "Query",
    "REASONERS",
    "REASONER_NAMES",
    "Reasoner",
    "ScriptedModel",
    "ask_with_fallback",
    "allow_model_requests",
    "get_query_class",
    "make_reasoner",
    "model_requests_allowed",
    "register_offline_solver",
]

# query types and offline knowledge the stages use, imported on first use (the offline solvers register
# themselves when their modules load)
_LAZY = {
    "GeometryInfo": "llm_handover.llm.queries._common",
    "GraspCandidate": "llm_handover.llm.queries._common",
    "GraspSelectionQuery": "llm_handover.llm.queries.grasp_selection",
    "TaskReasoningQuery": "llm_handover.llm.queries.task_reasoning",
    "infer_parts": "llm_handover.llm.offline.affordance",
    "GRIP": "llm_handover.llm.offline.part_refinement",
    "expected_axial": "llm_handover.llm.offline.part_refinement",
    "CONDITIONS": "llm_handover.llm.offline.task_structure",
}


__getattr__ = lazy_getattr("llm_handover.llm", _LAZY, globals())
