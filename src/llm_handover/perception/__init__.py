"""Stages 2 and 3(a): object segmentation, off-the-shelf part segmentation, 2D x depth fusion into 3D parts.

The public API; the modules' other names are internals. Backends by name: :data:`OBJECT_SEGMENTERS`
(``segment_object``), :data:`PART_SEGMENTERS` (``segment_parts``).
"""

from llm_handover.perception.completion import Completion, CompletionConfig, mirror_completion
from llm_handover.perception.config import PartSegmentationConfig, SegmentationConfig
from llm_handover.perception.geometric_parts import GeometricConfig
from llm_handover.perception.grounding import Grounding, GroundingConfig, locate_target
from llm_handover.perception.instances import InstanceSegmentation, segment_instances
from llm_handover.perception.object_segmentation import (
    OBJECT_SEGMENTERS,
    DepthConfig,
    ObjectSegmentation,
    make_object_segmenter,
    object_from_mask,
    segment_object,
)
from llm_handover.perception.parts import (
    PART_SEGMENTERS,
    make_part_segmenter,
    part_geometries,
    resolve_part_names,
    segment_parts,
)

__all__ = [
    "OBJECT_SEGMENTERS",
    "PART_SEGMENTERS",
    "Completion",
    "CompletionConfig",
    "DepthConfig",
    "GeometricConfig",
    "Grounding",
    "GroundingConfig",
    "InstanceSegmentation",
    "ObjectSegmentation",
    "PartSegmentationConfig",
    "SegmentationConfig",
    "locate_target",
    "make_object_segmenter",
    "make_part_segmenter",
    "mirror_completion",
    "object_from_mask",
    "part_geometries",
    "segment_instances",
    "resolve_part_names",
    "segment_object",
    "segment_parts",
]
