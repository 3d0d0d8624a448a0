"""Stage 7 -- simulated execution on a Franka Panda (PyBullet, headless) and the handover success rule.

Nothing heavy happens at import: ``pybullet`` is imported on first use (its banner kept off stdout).

* :func:`simulate_handover` -- pick the object with the chosen grasp, carry it to the handover pose,
  hold it 2 s and judge the handover (:class:`SimulationResult`).
* :func:`run_and_record` -- the same, writing a PNG strip + GIF, returning the ``simulation`` JSON object
  of ``llm-handover run --simulate``.
* :class:`PandaKinematics` -- IK reachability of gripper poses (for the handover-orientation search).
* :mod:`.hsr` -- the success rule and the fixed failure taxonomy (:class:`FailureCause`).
"""

from __future__ import annotations

from typing import Any

from llm_handover.simulation.config import SimulationConfig, handover_location_for_hand
from llm_handover.simulation.hsr import (
    FAILURE_CAUSES,
    ConstraintCheck,
    FailureCause,
    HandoverMeasurements,
    HandoverOutcome,
    attribute_failure,
    failure_breakdown,
    judge_handover,
    success_rate,
)

_LAZY = {
    "simulate_handover": "llm_handover.simulation.execute",
    "SimulationResult": "llm_handover.simulation.execute",
    "SimObject": "llm_handover.simulation.execute",
    "as_sim_object": "llm_handover.simulation.execute",
    "settled_object": "llm_handover.simulation.execute",
    "run_and_record": "llm_handover.simulation.record",
    "recording_artifacts": "llm_handover.simulation.record",
    "sim_object_from_points": "llm_handover.simulation.record",
    "PandaKinematics": "llm_handover.simulation.kinematics",
}

__all__ = [
    "FAILURE_CAUSES",
    "ConstraintCheck",
    "FailureCause",
    "HandoverMeasurements",
    "HandoverOutcome",
    "SimulationConfig",
    "attribute_failure",
    "failure_breakdown",
    "handover_location_for_hand",
    "judge_handover",
    "success_rate",
    "simulate_handover",
    "SimulationResult",
    "SimObject",
    "as_sim_object",
    "settled_object",
    "run_and_record",
    "recording_artifacts",
    "sim_object_from_points",
    "PandaKinematics",
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'llm_handover.simulation' has no attribute {name!r}")
