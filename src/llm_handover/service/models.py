"""Typed request and response models of the HTTP API (the OpenAPI schema is generated from them).

:class:`HandoverResult` is the ``llm-handover run --json`` object: the service answers with the pipeline's
one serializer (``PipelineResult.to_json()``, i.e. :class:`llm_handover.pipeline.RunDocument`, whose JSON
Schema is ``docs/run_result.schema.json``). These light models (no pipeline import, for the HTTP process
and the client) name a subset of its fields with the same names and types; a test checks the names against
``RunDocument`` and validates real answers with ``RunDocument`` itself. Extra fields are allowed, so a
pipeline that reports more stays compatible.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

Matrix4 = list[list[float]]
Vector3 = list[float]


class _Open(BaseModel):
    model_config = ConfigDict(extra="allow")


class ErrorDetail(BaseModel):
    type: str = Field(description="the error's class, e.g. SceneIOError, ObjectNotFoundError, PayloadTooLarge")
    message: str = Field(description="one line, the same as the CLI's `error: ...` line for the same input")
    candidates: list[dict[str, Any]] | None = Field(
        None, description="AmbiguousTargetError: the objects it could be, best first: instances, pixel_uv "
                          "(send it back as target_pixel), score, looks_like")


class ErrorBody(BaseModel):
    error: ErrorDetail


class Reasoning(_Open):
    post_handover_task: str
    object_parts: list[str]
    human_grasp_part: str
    robot_grasp_part: str
    understood: bool = True
    understanding: str = ""
    fallback: str | None = None


class PartGeometryOut(_Open):
    name: str
    center: Vector3
    bounds_min: Vector3
    bounds_max: Vector3
    axis: Vector3
    length: float = Field(description="metres, along `axis`")
    n_points: int
    frame: str = Field(description="'world' when the request had a camera_pose, else 'cam'")


class GraspOut(_Open):
    pose: Matrix4 = Field(description="4x4 grasp2cam (gripper frame: +z approach, +y closing, origin between the pads)")
    frame: str = "grasp2cam"
    width: float = Field(description="jaw opening, metres (Panda <= 0.08)")
    score: float
    part: str | None = None
    index: int | None = None
    n_candidates: int
    n_generated: int | None = None
    selector: str | None = None


class SimulationOut(_Open):
    success: bool
    failure_cause: str | None = None
    held_s: float | None = None
    clearance_m: float | None = None
    facing_angle_deg: float | None = None


class HandoverResult(_Open):
    """The answer of ``POST /v1/handover``: the ``llm-handover run --json`` object."""

    object: str
    task: str
    reasoning: Reasoning
    parts: list[PartGeometryOut]
    object_geometry: PartGeometryOut | None = None
    grasp: GraspOut
    handover_pose: Matrix4 | None = Field(None, description="4x4 gripper2world, null without a camera_pose")
    handover_constraints: list[str] = []
    container_axis: dict[str, Any] | None = None
    part_report: list[Any] = []
    human_region: str | None = None
    hidden_part: dict[str, Any] | None = None
    arms: str | None = None
    timings_ms: dict[str, float]
    llm_calls: int
    artifacts: dict[str, str] = Field({}, description="always empty: the service writes no run folder")
    object_check: dict[str, Any] | None = None
    simulation: SimulationOut | None = Field(None, description="only with simulate=true")


class ReasonRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    object: str = Field(min_length=1, max_length=200, description="object name, e.g. screwdriver")
    task: str = Field(min_length=1, max_length=2000, description="the request or the post-handover task")
    parts: list[str] | None = Field(None, max_length=64, description="candidate parts (default: the class's)")


class ReasonResult(_Open):
    """The answer of ``POST /v1/reason``: the ``llm-handover reason --json`` object."""

    object_name: str
    task: str
    post_handover_task: str
    object_parts: list[str]
    human_grasp_part: str
    robot_grasp_part: str
    parts: list[str]
    parts_source: str
    reasoner: str
    n_calls: int
    latency_s: float


class Masks(BaseModel):
    encoding: Literal["png_base64"] = Field(
        description="each mask is a PNG (8-bit, 0/255, the image's size), base64-encoded")
    object: str
    parts: dict[str, str]


class PerceiveResult(_Open):
    """The answer of ``POST /v1/perceive``: the ``llm-handover perceive --json`` object plus the masks."""

    object: str
    part_names: list[str]
    object_segmentation: dict[str, Any]
    parts_stage_a: list[dict[str, Any]]
    parts: list[PartGeometryOut]
    object_geometry: PartGeometryOut
    timings_ms: dict[str, float]
    masks: Masks


class Health(BaseModel):
    status: Literal["ok"]


class Ready(BaseModel):
    status: Literal["ready", "starting", "failed"]
    workers: int
    workers_ready: int
    restarts: int
    error: str | None = None


class Info(BaseModel):
    version: str
    versions: dict[str, str]
    backends: dict[str, str | None]
    pipeline_config: dict[str, Any]
    prompt_hashes: dict[str, str]
    model_hashes: dict[str, str] = Field(description="sha256 (16 hex) of the packaged model/knowledge files")
    warmup_ms: dict[str, float]
    limits: dict[str, Any]
    workers: int
