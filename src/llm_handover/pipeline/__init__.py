"""The end-to-end pipeline (the paper's figure 2): :func:`run_pipeline` composes the stages with one
:class:`PipelineConfig` (a frozen config per stage) into a typed :class:`PipelineResult`.

Modules: :mod:`.config` (the config, ``--config`` files), :mod:`.run` (the composition), :mod:`.result`
(the result and its one JSON serializer / schema), :mod:`.run_folder` (result.json, config.json,
overlay, HTML), :mod:`.execute` (simulated execution with re-selection), :mod:`.summary` (the text summary).
"""

from llm_handover.core.catalog import resolve_part
from llm_handover.pipeline.config import FLAT_ALIASES, PipelineConfig, load_config
from llm_handover.pipeline.execute import (
    execute_with_reselection,
    next_selection,
    reselection_reason,
    simulate_once,
    simulate_result,
    with_selection,
)
from llm_handover.pipeline.result import (
    PipelineResult,
    Reselection,
    RunDocument,
    SimulationReport,
    result_document,
    result_json,
    run_result_schema,
)
from llm_handover.pipeline.run import perceived_up_axis, plan_handover, run_pipeline
from llm_handover.pipeline.run_folder import write_run_folder
from llm_handover.pipeline.summary import summary_lines
from llm_handover.reasoning import object_from_task

__all__ = [
    "FLAT_ALIASES",
    "PipelineConfig",
    "PipelineResult",
    "Reselection",
    "RunDocument",
    "SimulationReport",
    "execute_with_reselection",
    "load_config",
    "next_selection",
    "object_from_task",
    "perceived_up_axis",
    "plan_handover",
    "reselection_reason",
    "resolve_part",
    "result_document",
    "result_json",
    "run_pipeline",
    "run_result_schema",
    "simulate_once",
    "simulate_result",
    "summary_lines",
    "with_selection",
    "write_run_folder",
]
