"""The region of the human part a person actually needs.

The issue's rule: "where the human needs only a region of a part, that region is the human part". One
general case is decidable from geometry alone: a **lever that lies over another part along most of its
length** (a stapler's upper arm over its base, a hole punch's handle, a garlic press's lever). Such a
lever turns about a joint at one end, so the person presses its free end, and the hand needs the free
half; the joint half may be held by the robot. Two cues tell the ends apart, the first that is decisive:

1. **overhang**: the part below sticks out beyond the lever's free end (a stapler's anvil in front of its
   head), while at the joint both end together -- decisive when the two ends' overhangs differ by
   ``MIN_OVERHANG_DIFFERENCE_M``; on the 29 stapler views of the test and dev sets whose parts were
   both seen it named the free end right in all 29;
2. **gap**: the joint end is the one where the part below rises to meet the lever (the gap between the
   two is smallest) -- right in about 70 % of those views: a lever's nose that dips toward the part
   below looks like a joint too.

:func:`human_region` finds that case in perceived part clouds and returns the part points with the human
part reduced to its region and the rest under ``"<part> (rest)"`` -- the same layout the evaluation's
ground-truth rule uses (``evaluation.grasp_metric.split_human_region``). Anything else is returned
unchanged: a part beside another (a mug handle, a spray trigger) has no lever region.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np
from scipy.spatial import cKDTree

from llm_handover.core.geometry import plane_basis

#: the lever must span at least this share of the part below it, along its own axis
MIN_COVER = 0.6
#: share of the lever's points that must have points of the other part beside-and-below them
MIN_OVER_SHARE = 0.4
#: horizontal radius and minimum drop for "the other part is below this point", metres
#: points of each part used for the over/below share
MAX_POINTS = 600
BELOW_RADIUS_M = 0.015
MIN_DROP_M = 0.004
#: the two halves' gaps must differ by this much to tell the joint end from the free end, metres
MIN_GAP_DIFFERENCE_M = 0.006
#: the height of the part below, per half, as this percentile (its top edge; the rest is hidden)
GAP_PERCENTILE = 99
#: the overhangs of the part below beyond the lever's two ends must differ by this much, metres
MIN_OVERHANG_DIFFERENCE_M = 0.008


@dataclass(frozen=True)
class RegionDecision:
    """What :func:`human_region` decided, for the run report."""

    applied: bool
    reason: str
    below_part: str | None = None
    gap_free_end_m: float | None = None
    gap_joint_end_m: float | None = None


def _with_free_half(parts: dict[str, np.ndarray], human_part: str, H: np.ndarray, free: np.ndarray) -> dict[str, np.ndarray]:
    """``parts`` with the human part cut to its ``free`` points and the rest under ``"<part> (rest)"``."""
    out = dict(parts)
    out[human_part] = H[free]
    out[f"{human_part} (rest)"] = H[~free]
    return out


def human_region(
    part_points: Mapping[str, np.ndarray], human_part: str, up: np.ndarray
) -> tuple[dict[str, np.ndarray], RegionDecision]:
    """``part_points`` (any frame) with a lever-like human part cut to its free half.

    ``up``: the unit table normal in the points' frame (pointing away from the table).
    """
    out = {k: np.asarray(v, float) for k, v in part_points.items()}
    if human_part not in out or len(out[human_part]) < 20:
        return out, RegionDecision(False, "no human-part points")
    up = np.asarray(up, float)
    up = up / np.linalg.norm(up)
    H = out[human_part]
    hH = H @ up
    # horizontal coordinates in the table plane
    e1, e2 = plane_basis(up)
    flat = lambda P: np.column_stack([P @ e1, P @ e2])  # noqa: E731
    H2 = flat(H)
    c = H2.mean(axis=0)
    _, _, vt = np.linalg.svd(H2 - c, full_matrices=False)
    axis2 = vt[0]
    sH = (H2 - c) @ axis2
    best = None
    for name, B in out.items():
        if name == human_part or len(B) < 20:
            continue
        B2 = flat(B)
        hB = B @ up
        sB = (B2 - c) @ axis2
        lo, hi = max(sH.min(), sB.min()), min(sH.max(), sB.max())
        cover = max(0.0, hi - lo) / max(np.ptp(sB), 1e-6)
        if cover < MIN_COVER:
            continue
        # is B beside-and-below the lever? (the part right under it is hidden from a camera above)
        # per lever point: the lowest point of B within BELOW_RADIUS_M in the table plane (one sparse
        # neighbour list, reduced per lever point)
        # (a share: every k-th point of each is enough, and keeps a standing object's stacked parts cheap)
        kh, kb = max(1, len(H2) // MAX_POINTS), max(1, len(B2) // MAX_POINTS)
        pairs = cKDTree(H2[::kh]).sparse_distance_matrix(cKDTree(B2[::kb]), BELOW_RADIUS_M, output_type="ndarray")
        low = np.full(len(H2[::kh]), np.inf)
        if len(pairs):
            np.minimum.at(low, pairs["i"], hB[::kb][pairs["j"]])
        over = low < hH[::kh] - MIN_DROP_M
        share = float(over.mean())
        if share >= MIN_OVER_SHARE and (best is None or share > best[0]):
            best = (share, name, B, hB, sB)
    if best is None:
        return out, RegionDecision(False, f"the {human_part} does not lie over another part")
    _, below, B, hB, sB = best
    mid = 0.5 * (sH.min() + sH.max())
    over_hi, over_lo = float(sB.max() - sH.max()), float(sH.min() - sB.min())
    if abs(over_hi - over_lo) >= MIN_OVERHANG_DIFFERENCE_M:
        o_free, o_joint = (over_hi, over_lo) if over_hi > over_lo else (over_lo, over_hi)
        return _with_free_half(out, human_part, H, sH >= mid if over_hi > over_lo else sH < mid), RegionDecision(
            True,
            f"the {human_part} lies over the {below}, which sticks out {o_free * 100:.1f} cm beyond one end of it "
            f"and {o_joint * 100:.1f} cm at the other, its joint; the person needs the free half",
            below,
        )
    gaps = []
    for side in (sH < mid, sH >= mid):
        s_lo, s_hi = sH[side].min(), sH[side].max()
        under = (sB >= s_lo) & (sB <= s_hi)
        if not under.any():
            gaps.append(np.inf)
            continue
        gaps.append(float(np.median(hH[side]) - np.percentile(hB[under], GAP_PERCENTILE)))
    if not np.isfinite(gaps).any() or abs(gaps[0] - gaps[1]) < MIN_GAP_DIFFERENCE_M:
        return out, RegionDecision(False, f"the {human_part} lies over the {below} but neither end is its joint",
                                   below, *sorted(g for g in gaps if np.isfinite(g))[::-1][:2])
    g_free, g_joint = (gaps[1], gaps[0]) if gaps[1] > gaps[0] else (gaps[0], gaps[1])
    return _with_free_half(out, human_part, H, sH >= mid if gaps[1] > gaps[0] else sH < mid), RegionDecision(
        True,
        f"the {human_part} lies over the {below} and turns about the end where the {below} rises to it "
        f"(gap {g_joint * 100:.1f} cm vs {g_free * 100:.1f} cm); the person needs its free half",
        below, g_free if np.isfinite(g_free) else None, g_joint,
    )
