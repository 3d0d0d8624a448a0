"""Stage 6's config: the handover pose rule, its task-aware constraints and the reachability check."""

from __future__ import annotations

from dataclasses import dataclass, field

from llm_handover.handover.pose import HandoverConfig


@dataclass(frozen=True)
class HandoverStageConfig:
    constraints: bool = True  # task-aware handover orientation constraints (else the paper's rule only)
    check_reachability: bool = True  # handover orientations must have a Panda IK solution (PyBullet)
    pose: HandoverConfig = field(default_factory=HandoverConfig)
