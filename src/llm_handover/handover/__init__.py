"""Stage 6 -- the handover pose: the paper's axis rule (:mod:`.pose`) and task-aware orientation
constraints on top of it (:mod:`.constraints`)."""

from llm_handover.handover.config import HandoverStageConfig
from llm_handover.handover.constraints import (
    CONSTRAINTS,
    CONTAINER_CLASSES,
    ContainerAxis,
    HandoverContext,
    perceived_up_axis,
    constrained_handover_pose,
    make_constraints,
)
from llm_handover.handover.pose import HandoverConfig, handover_pose, paper_rotation

__all__ = [
    "CONSTRAINTS",
    "CONTAINER_CLASSES",
    "ContainerAxis",
    "HandoverConfig",
    "HandoverStageConfig",
    "perceived_up_axis",
    "HandoverContext",
    "constrained_handover_pose",
    "handover_pose",
    "make_constraints",
    "paper_rotation",
]
