"""The service's settings: limits, worker count and the pipeline defaults every request starts from.

``llm-handover serve --config FILE`` reads a JSON or TOML file: its ``service`` table sets
:class:`ServiceSettings` fields, every other key is a :class:`~llm_handover.pipeline.PipelineConfig`
override (so a ``run --config`` file serves as it is). Command-line flags win over the file.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Optional

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from llm_handover.errors import ConfigError

#: Environment variable holding the optional bearer token (never read from a file or a flag).
TOKEN_ENV = "LLM_HANDOVER_API_TOKEN"

#: Pipeline settings a request's ``config`` may not change: the reasoner (a server-side choice that may
#: reach a paid API or read a server file), the hold model (a file), writing run folders (stateless).
SERVER_ONLY_PATHS = frozenset({"reasoning.reasoner", "grasping.hold_model", "write_artifacts"})


class ServiceSettings(BaseModel):
    """Every bound of the service. Sizes in bytes or pixels, times in seconds."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    host: str = "127.0.0.1"
    port: int = Field(8080, ge=0, le=65535)
    workers: int = Field(1, ge=1, le=64, description="pipeline worker processes (each warm, one request at a time)")
    max_queue: int = Field(8, ge=0, le=10_000, description="requests waiting for a worker beyond those running; more -> 503")
    max_body_bytes: int = Field(32 * 1024 * 1024, ge=1024, description="request body limit -> 413")
    max_image_side_px: int = Field(4096, ge=16, description="largest image width or height accepted -> 422")
    max_image_pixels: int = Field(4096 * 4096, ge=256, description="largest width x height accepted -> 422")
    deadline_s: float = Field(30.0, gt=0, description="per-request deadline, queue wait included -> 504")
    deadline_grace_s: float = Field(
        0.5, ge=0, le=600, description="a worker still busy this long after its request's deadline is killed "
        "(the pipeline stops itself between stages at the deadline; the grace covers the stage that is running)")
    threads_per_worker: Optional[int] = Field(
        None, ge=1, le=256, description="BLAS/OpenMP threads per worker (default: CPU cores // workers, at least 1)")
    warmup: bool = Field(True, description="run the pipeline once on an embedded generated scene at start")
    warmup_simulate: bool = Field(True, description="the warm-up also loads the simulator's robot and world")
    worker_start_timeout_s: float = Field(300.0, gt=0, description="a worker that is not warm by then is restarted")
    pipeline: dict[str, Any] = Field(default_factory=dict, description="PipelineConfig overrides: every request's defaults")


def threads_per_worker(settings: ServiceSettings) -> int:
    """BLAS/OpenMP threads each worker may use."""
    return settings.threads_per_worker or max(1, (os.cpu_count() or 1) // settings.workers)


#: Words of setting names that point at files on the server (checkpoints, model files): server-only too.
_PATH_WORDS = ("path", "checkpoint", "dir", "file", "model")


def _leaves(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, Mapping):
            out.update(_leaves(v, key))
        else:
            out[key] = v
    return out


def check_pipeline_overrides(overrides: Mapping[str, Any], where: str, request: bool = False, base: Any = None):
    """Validate ``PipelineConfig`` overrides (nested sections or the flat names, as ``run --config`` takes
    them) and return the config they give over ``base`` (default: the defaults). ``request``: the
    overrides come from a request, which may not change :data:`SERVER_ONLY_PATHS` nor any setting that
    names a file (the server's choices)."""
    from llm_handover.pipeline import PipelineConfig

    if not isinstance(overrides, Mapping):
        raise ConfigError(f"{where} must be a JSON object of pipeline settings, got {type(overrides).__name__}")
    base = base if base is not None else PipelineConfig()
    try:
        config = base.with_overrides(dict(overrides)) if overrides else base
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None
    if request and overrides:
        before, after = _leaves(base.to_dict()), _leaves(config.to_dict())
        changed = sorted(k for k in after if after[k] != before.get(k))
        leaf = {k: k.rsplit(".", 1)[-1] for k in changed}
        barred = [k for k in changed if k in SERVER_ONLY_PATHS or set(leaf[k].split("_")) & set(_PATH_WORDS)]
        if barred:
            raise ConfigError(f"{where}: {barred} can only be set by the server (serve --config), not per request")
    return config


def _read_config_file(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(f"{path}: config file not found") from None
    try:
        if path.suffix == ".toml":
            import tomllib

            data = tomllib.loads(text)
        else:
            data = json.loads(text)
    except (ValueError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: not valid {'TOML' if path.suffix == '.toml' else 'JSON'} ({e})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: must hold an object of settings")
    return data


def load_settings(config_file: str | os.PathLike | None = None, **flags: Any) -> ServiceSettings:
    """Settings from an optional config file, then the given flags (``None`` values are ignored)."""
    data: dict[str, Any] = {}
    pipeline: dict[str, Any] = {}
    if config_file is not None:
        path = Path(config_file)
        raw = _read_config_file(path)
        service = raw.pop("service", {}) or {}
        if not isinstance(service, dict):
            raise ConfigError(f"{path}: 'service' must be a table of service settings")
        pipeline = raw.pop("config", None) if "config" in raw and "versions" in raw else raw  # a run's config.json
        check_pipeline_overrides(pipeline, str(path))
        data.update(service)
    data.update({k: v for k, v in flags.items() if v is not None})
    data["pipeline"] = {**pipeline, **dict(data.get("pipeline") or {})}
    try:
        return ServiceSettings(**data)
    except ValidationError as e:
        first = e.errors()[0]
        loc = ".".join(str(x) for x in first["loc"])
        raise ConfigError(f"service setting {loc}: {first['msg']} (got {first.get('input')!r})") from None
