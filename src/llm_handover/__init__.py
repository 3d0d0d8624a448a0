"""llm-handover: task-oriented robot-to-human handovers from one RGB-D image.

Stages (one subpackage each, see docs/architecture.md): reasoning, perception, part_reasoning,
grasping, selection, handover, simulation; composed by :mod:`llm_handover.pipeline`.

The public API, imported on first use (``import llm_handover`` itself stays cheap)::

    from llm_handover import PipelineConfig, load_scene, run_pipeline

    scene = load_scene("scenes/hammer_0_0")
    result = run_pipeline(scene, "hand me the hammer, I want to hit a nail", config=PipelineConfig())
    print(result.grasp.pose, result.handover.gripper2world)
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_LAZY = {
    "run_pipeline": "llm_handover.pipeline",
    "PipelineConfig": "llm_handover.pipeline",
    "PipelineResult": "llm_handover.pipeline",
    "load_config": "llm_handover.pipeline",
    "load_scene": "llm_handover.io",
}

__all__ = ["PipelineConfig", "PipelineResult", "__version__", "load_config", "load_scene", "run_pipeline"]

if TYPE_CHECKING:
    from llm_handover.io import load_scene
    from llm_handover.pipeline import PipelineConfig, PipelineResult, load_config, run_pipeline


def __getattr__(name: str) -> Any:
    from llm_handover._lazy import lazy_getattr

    return lazy_getattr("llm_handover", _LAZY, globals())(name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
