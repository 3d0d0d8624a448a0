"""``PipelineConfig``: every choice of a run, one frozen config per stage.

``config.json`` of a run folder holds :meth:`PipelineConfig.to_dict` (every field of every stage), and
:meth:`PipelineConfig.from_dict` / :func:`load_config` rebuild it, so ``llm-handover run --config
<run>/config.json`` runs again as that run ran. An override file names only what it changes::

    seed = 3
    [selection]
    selector = "heuristic"
    [grasping.antipodal]
    n_samples = 96

The flat keywords of earlier versions (``PipelineConfig(selector="random", k_diverse=5)``) are still
accepted, and read (``config.selector``), as aliases of the nested fields (:data:`FLAT_ALIASES`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from llm_handover.core.config import config_from_dict, config_to_dict, deep_merge, read_config_file
from llm_handover.errors import ConfigError
from llm_handover.grasping.config import GraspingConfig
from llm_handover.handover.config import HandoverStageConfig
from llm_handover.part_reasoning.config import PartReasoningStageConfig
from llm_handover.perception.config import PartSegmentationConfig, SegmentationConfig
from llm_handover.reasoning.config import ReasoningConfig
from llm_handover.selection.config import SelectionConfig
from llm_handover.simulation.config import SimulationConfig


@dataclass(frozen=True)
class PipelineConfig:
    """Every choice of a run: one config per stage (figure 2's order), the seed, whether to write files."""

    reasoning: ReasoningConfig = field(default_factory=ReasoningConfig)  # stage 1
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)  # stage 2
    parts: PartSegmentationConfig = field(default_factory=PartSegmentationConfig)  # stage 3(a)
    part_reasoning: PartReasoningStageConfig = field(default_factory=PartReasoningStageConfig)  # stage 3(b)
    grasping: GraspingConfig = field(default_factory=GraspingConfig)  # stage 4
    selection: SelectionConfig = field(default_factory=SelectionConfig)  # stage 5
    handover: HandoverStageConfig = field(default_factory=HandoverStageConfig)  # stage 6
    simulation: SimulationConfig = field(default_factory=SimulationConfig)  # stage 7 (--simulate)
    seed: int = 0
    write_artifacts: bool = True
    # the whole run's deadline in seconds (None: LLM_HANDOVER_DEADLINE_S, else none): every model call ends
    # by then (a failed call falls back to the offline reasoner) and no stage starts after it
    deadline_s: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """Every field of every stage, JSON-able (what ``config.json`` holds under ``"config"``)."""
        return config_to_dict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PipelineConfig:
        """The config :meth:`to_dict` wrote, or any part of it over the defaults (flat aliases accepted)."""
        return PipelineConfig().with_overrides(data)

    def with_overrides(self, overrides: Mapping[str, Any]) -> PipelineConfig:
        """This config with ``overrides`` (nested sections, or the flat aliases) laid over it."""
        nested: dict[str, Any] = {}
        for k, v in overrides.items():
            nested = deep_merge(nested, _nested(k, v))
        return config_from_dict(PipelineConfig, deep_merge(self.to_dict(), nested))

    def __getattr__(self, name: str) -> Any:  # only called for names that are not fields: the flat aliases
        path = FLAT_ALIASES.get(name)
        if path is None:
            raise AttributeError(f"PipelineConfig has no field {name!r}")
        v: Any = self
        for part in path.split("."):
            v = getattr(v, part)
        return v


#: the flat keywords of earlier versions -> the nested field they stand for
FLAT_ALIASES: dict[str, str] = {
    "reasoner": "reasoning.reasoner",
    "llm_timeout_s": "reasoning.llm_timeout_s",
    "segmenter": "segmentation.backend",
    "complete_back": "segmentation.complete_back",
    "target_pixel": "segmentation.target_pixel",
    "parts_backend": "parts.backend",
    "two_armed_fork": "part_reasoning.two_armed_fork",
    "hidden_parts": "part_reasoning.hidden_parts",
    "grasp_backend": "grasping.backend",
    "clearance_target_m": "grasping.refine.target_clear_m",
    "relaxed_overlap_m": "grasping.relaxed_overlap_m",
    "hidden_side": "grasping.hidden_side",
    "hold_model": "grasping.hold_model",
    "selector": "selection.selector",
    "k_diverse": "selection.k_diverse",
    "prefer_off_human_part": "selection.prefer_off_human_part",
    "constraints": "handover.constraints",
    "check_reachability": "handover.check_reachability",
}
# "part_reasoning" is both the stage's section and the old flat on/off switch (a bool)
_PART_REASONING_SWITCH = "part_reasoning.enabled"


def _nested(key: str, value: Any) -> dict[str, Any]:
    """``{key: value}`` with a flat alias turned into its nested path."""
    if key == "part_reasoning" and isinstance(value, bool):
        return _nest(_PART_REASONING_SWITCH, value)
    if key in FLAT_ALIASES and not isinstance(value, Mapping):
        return _nest(FLAT_ALIASES[key], value)
    return {key: value}


def _nest(path: str, value: Any) -> dict[str, Any]:
    out: Any = value
    for part in reversed(path.split(".")):
        out = {part: out}
    return out


_dataclass_init = PipelineConfig.__init__


def _init(self: PipelineConfig, *args: Any, **kw: Any) -> None:
    flat = {k: kw.pop(k) for k in list(kw)
            if k in FLAT_ALIASES or (k == "part_reasoning" and isinstance(kw[k], bool))}
    _dataclass_init(self, *args, **kw)
    if flat:
        over: dict[str, Any] = {}
        for k, v in flat.items():
            over = deep_merge(over, _nested(k, v))
        new = config_from_dict(PipelineConfig, deep_merge(config_to_dict(self), over))
        for f in dataclasses.fields(PipelineConfig):
            object.__setattr__(self, f.name, getattr(new, f.name))


PipelineConfig.__init__ = _init  # type: ignore[method-assign]


def load_config(path: str | Path, base: PipelineConfig | None = None) -> PipelineConfig:
    """``base`` (default: the defaults) with the overrides of a TOML / YAML / JSON file. A run folder's
    ``config.json`` (``{"config": ..., "versions": ...}``) gives back that run's config."""
    doc = read_config_file(path)
    if "config" in doc and "versions" in doc:  # a run folder's config.json
        doc = doc["config"]
    try:
        return (base or PipelineConfig()).with_overrides(doc)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None
