"""Stage 3(b): reasoning over 3D part clouds — refine masks, detect missing parts, label unlabelled
clusters (docs/part_reasoning.md); a two-armed tool's fork and a hidden part placed from its layout."""

from llm_handover.part_reasoning.api import refine_parts
from llm_handover.part_reasoning.arms import ArmsDecision, extend_arms
from llm_handover.part_reasoning.config import PartReasoningConfig, PartReasoningStageConfig
from llm_handover.part_reasoning.hidden import HiddenPart, HiddenPartConfig, hypothesize_hidden_part, needs_body_axis
from llm_handover.part_reasoning.report import PartReasoningResult, ReasoningStep

__all__ = ["ArmsDecision", "HiddenPart", "HiddenPartConfig", "PartReasoningConfig", "PartReasoningResult",
           "PartReasoningStageConfig", "ReasoningStep", "extend_arms", "hypothesize_hidden_part", "needs_body_axis",
           "refine_parts"]
