"""Tolerances and thresholds of the 3D part reasoning (stage 3(b)); every number is named and documented."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from llm_handover.errors import ConfigError
from llm_handover.part_reasoning.hidden import HiddenPartConfig


@dataclass(frozen=True)
class PartReasoningConfig:
    """Settings of :func:`llm_handover.part_reasoning.refine_parts`.

    Mask-inside-object tolerance (step 1(i)). A part pixel is *inside within tolerance* when it lies within
    ``spill_tolerance_px`` pixels of the object mask. A mask whose share of pixels beyond that tolerance
    exceeds ``spill_reject_fraction`` is rejected (it is mostly something else: table, background, another
    object); otherwise every pixel outside the object mask is trimmed, so final masks lie inside it. A mask
    with at least ``spill_min_px`` pixels beyond the tolerance is *spilled*: it is grown at its borders
    inside the object too, so where it overlaps a part that did not spill, the shared points go to that
    part (geometry, no reasoner call).

    Overlaps (step 1(ii)). ``overlap = |A & B| / min(|A|, |B|)`` on 3D points. Below
    ``overlap_minor_fraction`` the overlap is boundary noise and geometry gives each shared point to the
    part whose exclusive points are nearest; above it the reasoner judges whether the two parts may
    overlap and, if not, which part the contested mask more likely is.

    Clusters (steps 2 and 3). The unlabelled remainder is opened in 2D (``remainder_open_px``), voxelised
    at ``voxel_m`` and clustered by DBSCAN with ``dbscan_eps_m`` / ``dbscan_min_samples``. Clusters with
    fewer than ``min_cluster_fraction`` of the object's points are noise. In step 3 a cluster is
    *significant* from ``significant_fraction`` of the object's points; smaller ones are ignored and
    reported. ``adjacency_m``: two point sets closer than this touch. A single cluster standing for several
    missing parts is split only if DBSCAN at ``split_eps_factor`` * eps yields one significant
    sub-cluster per missing part; otherwise it gets a merged label ("shaft+tip"). ``max_llm_calls`` caps the
    reasoner calls per scene; with ``offline_fallback`` a call whose model gives no valid answer (after its
    re-prompts) or times out is decided by the embedded offline solver instead, and the report says so. When no cluster is left
    for a missing part, a labelled mask holding at least ``split_min_fraction`` of the object's points (it
    covers most of the object while a part is missing: likely a merge) may be cut where its cross-section
    changes.

    ``tentative_score``: masks whose ``score`` is below this carry only a *tentative* name (the embedded
    ``geometric`` segmenter names its proposals from word cues, score 0.5): they are treated as unlabelled
    segments, so the missing-part step names them jointly from their layout (the tentative name is passed on
    as ``segmenter_label``, a weak prior). 0 trusts every name.
    """

    spill_tolerance_px: int = 3
    spill_reject_fraction: float = 0.5
    spill_min_px: int = 20
    overlap_minor_fraction: float = 0.1
    remainder_open_px: int = 1
    voxel_m: float = 0.002
    dbscan_eps_m: float = 0.006
    dbscan_min_samples: int = 3
    min_cluster_fraction: float = 0.01
    significant_fraction: float = 0.04
    adjacency_m: float = 0.008
    split_eps_factor: float = 0.5
    split_min_fraction: float = 0.6
    max_llm_calls: int = 8
    offline_fallback: bool = True
    tentative_score: float = 0.6

    def __post_init__(self) -> None:
        for name in ("spill_reject_fraction", "overlap_minor_fraction", "min_cluster_fraction",
                     "significant_fraction", "split_eps_factor", "split_min_fraction"):
            v = getattr(self, name)
            if not (0.0 < float(v) <= 1.0):
                raise ConfigError(f"PartReasoningConfig.{name} must be in (0, 1], got {v!r}")
        for name in ("voxel_m", "dbscan_eps_m", "adjacency_m"):
            v = getattr(self, name)
            if not (0.0 < float(v) < 0.5):
                raise ConfigError(f"PartReasoningConfig.{name} is metres and must be in (0, 0.5), got {v!r}")
        for name in ("spill_tolerance_px", "spill_min_px", "remainder_open_px", "dbscan_min_samples", "max_llm_calls"):
            v = getattr(self, name)
            if int(v) != v or v < 0:
                raise ConfigError(f"PartReasoningConfig.{name} must be a non-negative integer, got {v!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class PartReasoningStageConfig:
    """Stage 3(b) as the pipeline runs it: the refinement (``refine``), the two-armed fork and the hidden part."""

    enabled: bool = True
    refine: PartReasoningConfig = field(default_factory=PartReasoningConfig)
    # a two-armed tool's handles extend to where it forks (part_reasoning.arms)
    two_armed_fork: bool = True
    # a human part the camera did not see is placed from its class layout where the view is occluded
    # (part_reasoning.hidden: a mug's handle behind its body); the grasp keeps clear of it and the
    # handover presents it
    hidden_parts: bool = True
    hidden: HiddenPartConfig = field(default_factory=HiddenPartConfig)
