"""Stage 5 -- grasp selection: FPS to k spatially diverse candidates with the paper's spread check and
bounded regeneration (:func:`diverse_subset`), then a selector by name (:func:`select_grasp`)."""

from llm_handover.selection.diversity import (
    SPREAD_FRACTION,
    DiverseSubset,
    diverse_subset,
    fps_indices,
    max_pair_distance,
    off_part_mask,
    spread_required,
)
from llm_handover.selection.regions import RegionDecision, human_region
from llm_handover.selection.features import CandidateFeatures, candidate_features
from llm_handover.selection.config import SelectionConfig
from llm_handover.selection.selectors import SELECTORS, Selection, build_query, select_grasp

__all__ = [
    "SELECTORS",
    "SPREAD_FRACTION",
    "CandidateFeatures",
    "DiverseSubset",
    "RegionDecision",
    "Selection",
    "SelectionConfig",
    "build_query",
    "candidate_features",
    "diverse_subset",
    "fps_indices",
    "human_region",
    "max_pair_distance",
    "off_part_mask",
    "select_grasp",
    "spread_required",
]
