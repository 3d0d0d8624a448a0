"""The perception stages' configs (stage 2: object segmentation; stage 3(a): part proposals).

A backend's options are the field named after it (``segmentation.depth`` for ``backend = "depth"``); a
backend without such a field takes no options.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from llm_handover.perception.completion import CompletionConfig
from llm_handover.perception.geometric_parts import GeometricConfig
from llm_handover.perception.grounding import GroundingConfig
from llm_handover.perception.learned_parts import LearnedPartsConfig
from llm_handover.perception.object_segmentation import DepthConfig


@dataclass(frozen=True)
class SegmentationConfig:
    """Stage 2: which object segmenter, its options, and the optional mirrored back (perception.completion)."""

    backend: str = "depth"  # object segmenter: depth | gt | langsam
    depth: DepthConfig = field(default_factory=DepthConfig)
    # the object's unseen back mirrored about the symmetry plane the depth image allows, for the antipodal
    # generator's contacts and collisions. Off by default: on seeds 67/71/79/83 (300 handovers) the HSR is
    # 231 either way and the best candidate's (benchmarks/replay_selection.py's oracle) 254 -> 255
    complete_back: bool = False
    completion: CompletionConfig = field(default_factory=CompletionConfig)
    # (u, v) pixel of the object meant when several are on the table (run --target-pixel; docs/clutter.md)
    target_pixel: tuple[int, int] | None = None
    # which of several objects the task names (perception.grounding; docs/clutter.md)
    grounding: GroundingConfig = field(default_factory=GroundingConfig)


@dataclass(frozen=True)
class PartSegmentationConfig:
    """Stage 3(a): which part segmenter and its options."""

    backend: str = "learned"  # learned (falls back to geometric outside the 12 classes) | geometric | gt | gt-degraded | vlpart
    geometric: GeometricConfig = field(default_factory=GeometricConfig)
    learned: LearnedPartsConfig = field(default_factory=LearnedPartsConfig)
