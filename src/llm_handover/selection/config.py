"""Stage 5's config: the diverse subset and the selector."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SelectionConfig:
    selector: str = "llm"  # llm | llm-nG | llm-nH | heuristic | planner | random
    k_diverse: int = 10  # diverse candidates given to the selector
    # up to half the diverse candidates are sampled among the grasps off the perceived human part first
    prefer_off_human_part: bool = True
