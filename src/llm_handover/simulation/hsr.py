"""The handover success rule (HSR) and its fixed failure taxonomy.

A handover succeeds when, at the handover pose,

1. the object is still held after ``held_min_s`` (2 s) and has not slipped more than ``slip_max_m``;
2. the human part is at least ``clearance_min_m`` (2 cm) clear of the gripper (hand and fingers);
3. the human part faces the human: the angle between gripper->human-part and gripper->human's hand is
   at most ``facing_max_deg`` (45 deg);
4. every orientation constraint that applies holds (upright within 15 deg, sharp parts pointing away).

Every failure gets exactly one cause, the first that applies in pipeline order: the upstream causes
(task reasoning, part segmentation, no diverse grasps) are decided by the evaluation, which knows the
ground truth; the simulation decides the rest in the order motion, slip/drop, blocked, orientation.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from enum import Enum
from typing import Iterable, Sequence

from llm_handover.simulation.config import SimulationConfig


class FailureCause(str, Enum):
    """Why a handover failed (fixed taxonomy, in pipeline order)."""

    TASK_REASONING = "task_reasoning"
    #: several objects on the table and the wrong one (or none) taken for the named one
    OBJECT_GROUNDING = "object_grounding"
    PART_SEGMENTATION = "part_segmentation"
    NO_DIVERSE_GRASPS = "no_diverse_grasps"
    #: several objects on the table and another one lies on the target: the pipeline refuses the grasp
    #: (lifting would carry that object along; errors.TargetCoveredError), nothing is executed
    TARGET_COVERED = "target_covered"
    MOTION_FAILURE = "motion_failure"
    #: another object of the scene was knocked over or dragged along (moved more than
    #: ``neighbour_max_shift_m`` or turned more than ``neighbour_max_turn_deg``)
    NEIGHBOUR_DISTURBED = "neighbour_disturbed"
    GRASP_SLIP_DROP = "grasp_slip_drop"
    HUMAN_PART_BLOCKED = "human_part_blocked"
    ORIENTATION = "orientation"


FAILURE_CAUSES: tuple[str, ...] = tuple(c.value for c in FailureCause)


@dataclass(frozen=True)
class ConstraintCheck:
    """One orientation check at the handover pose: ``value_deg`` against ``limit_deg``."""

    name: str
    satisfied: bool
    value_deg: float
    limit_deg: float

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "satisfied": bool(self.satisfied),
            "value_deg": round(float(self.value_deg), 2),
            "limit_deg": float(self.limit_deg),
        }


@dataclass(frozen=True)
class HandoverMeasurements:
    """What the simulation measured. ``reached``: the motion existed and was executed."""

    reached: bool
    held_s: float
    slip_m: float
    clearance_m: float
    facing_angle_deg: float
    constraints: tuple[ConstraintCheck, ...] = field(default_factory=tuple)
    #: the largest move (m) and turn (deg) of any other object of the scene, from rest to the end
    neighbour_shift_m: float = 0.0
    neighbour_turn_deg: float = 0.0
    #: the robot or the held object touched a neighbour during the motion (with
    #: ``neighbour_needs_contact`` an untouched neighbour's move is the simulation's drift, not a failure)
    neighbour_touched: bool = True


def judge_handover(m: HandoverMeasurements, config: SimulationConfig | None = None) -> tuple[bool, FailureCause | None]:
    """Apply the success rule; returns ``(success, cause)`` with ``cause`` None on success."""
    cfg = config or SimulationConfig()
    if not m.reached:
        return False, FailureCause.MOTION_FAILURE
    moved = m.neighbour_shift_m > cfg.neighbour_max_shift_m or m.neighbour_turn_deg > cfg.neighbour_max_turn_deg
    if moved and (m.neighbour_touched or not cfg.neighbour_needs_contact):
        return False, FailureCause.NEIGHBOUR_DISTURBED
    if m.held_s + 1e-9 < cfg.held_min_s or m.slip_m > cfg.slip_max_m:
        return False, FailureCause.GRASP_SLIP_DROP
    if m.clearance_m < cfg.clearance_min_m:
        return False, FailureCause.HUMAN_PART_BLOCKED
    if m.facing_angle_deg > cfg.facing_max_deg or not all(c.satisfied for c in m.constraints):
        return False, FailureCause.ORIENTATION
    return True, None


def attribute_failure(
    upstream: FailureCause | None, simulated: FailureCause | None
) -> FailureCause | None:
    """The single cause of a handover: an upstream (pipeline) cause wins over what the simulation saw."""
    return upstream if upstream is not None else simulated


@dataclass(frozen=True)
class HandoverOutcome:
    """One handover of an evaluation: its group/task, scene id, success and cause."""

    scene_id: str
    object: str
    task: str
    group: str
    success: bool
    cause: FailureCause | None = None
    detail: str = ""


def success_rate(outcomes: Sequence[HandoverOutcome]) -> float:
    return sum(o.success for o in outcomes) / len(outcomes) if outcomes else float("nan")


def failure_breakdown(outcomes: Iterable[HandoverOutcome]) -> dict[str, int]:
    """Count of failures per cause, every cause of the taxonomy present (zeros included)."""
    c = Counter(o.cause.value for o in outcomes if not o.success and o.cause is not None)
    return {name: int(c.get(name, 0)) for name in FAILURE_CAUSES}
