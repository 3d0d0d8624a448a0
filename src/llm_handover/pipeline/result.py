"""``PipelineResult``, every field typed, and its one JSON serializer (the ``run --json`` contract).

:func:`result_document` turns a result into a :class:`RunDocument`, the pydantic type of DESIGN.md's
``llm-handover run --json`` object; ``result_json`` dumps it; ``RunDocument.model_json_schema()`` is the
JSON Schema published as ``docs/run_result.schema.json`` (``python -m llm_handover.pipeline.schema``
writes it again; a test checks that the published one is current).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Mapping

import numpy as np
from pydantic import BaseModel, ConfigDict

from llm_handover.core.types import Grasp, HandoverPlan, Mask, PartGeometry, PartMask
from llm_handover.grasping.refine import ClearanceMove
from llm_handover.handover.constraints import ContainerAxis
from llm_handover.part_reasoning.arms import ArmsDecision
from llm_handover.part_reasoning.hidden import HiddenPart
from llm_handover.part_reasoning.report import ReasoningStep
from llm_handover.perception.completion import Completion
from llm_handover.grasping.lift import LiftCheck
from llm_handover.perception.grounding import Grounding
from llm_handover.perception.object_segmentation import ObjectSegmentation
from llm_handover.pipeline.checks import ObjectCheck
from llm_handover.pipeline.config import PipelineConfig
from llm_handover.reasoning.task import TaskReasoning
from llm_handover.selection.regions import RegionDecision
from llm_handover.selection.selectors import Selection

if TYPE_CHECKING:  # the simulation loads on first use
    from llm_handover.simulation import SimulationResult


@dataclass(frozen=True)
class Reselection:
    """A chosen candidate the motion (or grasp) check rejected before the one executed."""

    index: int
    motion_failure: str


@dataclass(frozen=True)
class SimulationReport:
    """The simulated execution of the run's grasp and handover (``--simulate``)."""

    result: SimulationResult
    reselections: tuple[Reselection, ...] = ()

    def to_json(self) -> dict[str, object]:
        return {**self.result.to_json(),
                "reselections": [{"index": r.index, "motion_failure": r.motion_failure} for r in self.reselections]}


@dataclass(frozen=True)
class PipelineResult:
    """Everything a run produced. Poses are in the camera frame unless a name says otherwise."""

    object_name: str
    task: str
    reasoning: TaskReasoning
    object_segmentation: ObjectSegmentation  # stage 2 (its points, normals, table, scene points)
    parts: tuple[PartMask, ...]
    geometries: Mapping[str, PartGeometry]  # world frame when cam2world is known
    part_report: tuple[ReasoningStep, ...]
    part_points_cam: Mapping[str, np.ndarray]  # per part, as the grasp and its clearance saw them
    human_part: str  # the human grasp part resolved onto the perceived labels
    candidates: tuple[Grasp, ...]  # diverse subset given to the selector, grasp2cam
    n_generated: int
    regenerations: int
    selection: Selection
    grasp: Grasp  # chosen, grasp2cam
    handover: HandoverPlan | None
    config: PipelineConfig
    cam2world: np.ndarray | None
    timings_ms: Mapping[str, float]
    llm_calls: int
    clearance_refinement: tuple[ClearanceMove, ...] = ()
    hand_clearances: tuple[float, ...] | None = None  # per candidate, from the (extruded) human part
    hold_probabilities: tuple[float, ...] | None = None  # per candidate (None: the hold model is off)
    completion: Completion | None = None  # the mirrored back (--complete-back), or why there was none
    container_axis: ContainerAxis | None = None  # a mug's up axis from its body's normals, when used
    up_axis_world: tuple[float, float, float] | None = None  # the up axis the handover planned with
    human_region: RegionDecision | None = None
    hidden_part: HiddenPart | None = None  # a human part the camera did not see, placed from its layout
    arms: ArmsDecision | None = None
    grounding: Grounding | None = None  # which object on the table is the target, how chosen, how sure
    lift_check: LiftCheck | None = None  # several objects: the lift's collision check (grasping.lift)
    #: several objects: per candidate, the lift path the check planned ((P, 3) offsets of the grasp centre
    #: from where the fingers closed, camera frame; the first 0, the last the top), None for a candidate
    #: that lifts straight up; None: no lift plan (one object)
    lift_paths_cam: tuple[np.ndarray | None, ...] | None = None
    artifacts: Mapping[str, str] = field(default_factory=dict)
    simulation: SimulationReport | None = None
    # the segmented object's size against its class's range (pipeline.checks.check_object_plausible)
    object_check: ObjectCheck | None = None

    @property
    def object_mask(self) -> Mask:
        return self.object_segmentation.mask

    @property
    def lift_path_cam(self) -> np.ndarray | None:
        """The chosen grasp's planned lift path (camera frame; see ``lift_paths_cam``), None: straight up."""
        if self.lift_paths_cam is None:
            return None
        return self.lift_paths_cam[int(self.selection.index)]

    def lift_path_world(self) -> np.ndarray | None:
        """:attr:`lift_path_cam` in the world frame (rotated by ``cam2world``), None without either."""
        path = self.lift_path_cam
        if path is None or self.cam2world is None:
            return None
        return np.asarray(path, float) @ np.asarray(self.cam2world, float)[:3, :3].T

    @property
    def completion_cloud_cam(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The cloud the grasps were generated on when the back was completed (points, normals)."""
        c = self.completion
        return None if c is None or not c.applied else (c.points_cam, c.normals_cam)

    def to_json(self) -> dict[str, object]:
        """The JSON object of the CLI contract (DESIGN.md, ``llm-handover run --json``)."""
        return result_json(self)


# ------------------------------------------------------------------------------------------------ JSON
class _Doc(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ReasoningDoc(_Doc):
    post_handover_task: str
    object_parts: list[str]
    human_grasp_part: str
    robot_grasp_part: str
    understood: bool = True  # False: the reasoner did not understand the task and answered with the default
    understanding: str = ""  # why not
    fallback: str | None = None  # the model failed and the embedded offline reasoner answered (why)


class ObjectCheckDoc(_Doc):
    known_class: bool  # false: only the size of a handheld object was checked
    size_m: float | None  # the segmented object's largest extent
    expected_size_m: list[float]
    note: str


class GeometryDoc(_Doc):
    name: str
    center: list[float]
    bounds_min: list[float]
    bounds_max: list[float]
    axis: list[float]
    length: float
    n_points: int
    frame: str


class CompletionDoc(_Doc):
    applied: bool
    n_observed: int
    n_added: int
    plane_normal_cam: list[float] | None
    plane_point_cam: list[float] | None
    violation: float | None
    reason: str


class GraspDoc(_Doc):
    pose: list[list[float]]
    frame: str
    width: float
    score: float
    part: str | None
    index: int
    n_candidates: int
    n_generated: int
    selector: str
    fallback: str | None = None  # the model failed and the embedded offline selector chose (why)
    clearance_refinement: list[ClearanceMove]  # the stage's own type: its fields are the JSON's
    completion: CompletionDoc | None  # the mirrored back the generator used, or why there was none
    hold_probabilities: list[float] | None  # the hold model's estimate per candidate, in candidate order
    lift_check: dict[str, object] | None = None  # several objects: the lift's collision check (grasping.lift)
    # several objects: the planned lift of the chosen grasp, offsets (m) of the grasp centre from where the
    # fingers closed, the first 0 (camera and world frame); None: straight up the table normal
    lift_path_cam: list[list[float]] | None = None
    lift_path_world: list[list[float]] | None = None


class ContainerAxisDoc(_Doc):
    up_world: list[float]
    wall_fraction: float
    sign_cue: str


class HiddenPartDoc(_Doc):
    name: str
    direction_cam: list[float]
    axis_cam: list[float]
    center_cam: list[float]
    radius_m: float
    height_m: float
    sector_deg: float
    n_region_points: int
    presented: bool
    reason: str


class ConstraintCheckDoc(BaseModel):
    model_config = ConfigDict(extra="allow")


class SimulationDoc(_Doc):
    success: bool
    failure_cause: str | None
    held_s: float
    clearance_m: float | None
    facing_angle_deg: float | None
    constraints: list[ConstraintCheckDoc]
    message: str
    retryable: bool | None = None
    slip_by_phase_m: dict[str, float] | None = None
    frames: str | None = None
    # a cluttered scene's other objects: n, max shift / turn, per phase, what touched them, the carry check
    neighbours: dict[str, object] | None = None
    reselections: list[dict[str, int | str]]


class RunDocument(_Doc):
    """``llm-handover run --json``: one object per run (DESIGN.md)."""

    object: str
    task: str
    reasoning: ReasoningDoc
    parts: list[GeometryDoc]
    object_geometry: GeometryDoc | None
    grasp: GraspDoc
    handover_pose: list[list[float]] | None  # gripper2world
    handover_constraints: list[str]
    container_axis: ContainerAxisDoc | None  # a mug's up axis from its body's normals (else from the parts)
    part_report: list[ReasoningStep]
    human_region: str | None
    hidden_part: HiddenPartDoc | None  # its "parts" entry is this hypothesis
    arms: str | None
    # which object on the table is the target, how it was chosen and how sure (perception.grounding)
    grounding: dict[str, object] | None = None
    timings_ms: dict[str, float]
    llm_calls: int
    artifacts: dict[str, str]
    object_check: ObjectCheckDoc | None = None
    simulation: SimulationDoc | None = None


def _rounded(path: np.ndarray | None) -> list[list[float]] | None:
    return None if path is None else np.round(np.asarray(path, float), 5).tolist()


def result_document(r: PipelineResult) -> RunDocument:
    """The typed ``run --json`` document of a result."""
    reasoning, sel = r.reasoning, r.selection
    return RunDocument(
        object=r.object_name, task=r.task,
        reasoning=ReasoningDoc(post_handover_task=reasoning.post_handover_task,
                               object_parts=list(reasoning.object_parts),
                               human_grasp_part=reasoning.human_grasp_part,
                               robot_grasp_part=reasoning.robot_grasp_part,
                               understood=reasoning.understood, understanding=reasoning.understanding,
                               fallback=getattr(reasoning, "fallback", None)),
        parts=[GeometryDoc(**g.to_dict()) for name, g in r.geometries.items() if name != "object"],
        object_geometry=GeometryDoc(**r.geometries["object"].to_dict()) if "object" in r.geometries else None,
        grasp=GraspDoc(
            pose=np.asarray(r.grasp.pose).tolist(), frame="grasp2cam", width=r.grasp.width, score=r.grasp.score,
            part=sel.part, index=sel.index, n_candidates=len(r.candidates), n_generated=r.n_generated,
            selector=sel.selector, fallback=(sel.details or {}).get("fallback"), clearance_refinement=list(r.clearance_refinement),
            completion=None if r.completion is None else CompletionDoc(**r.completion.to_dict()),
            hold_probabilities=(None if r.hold_probabilities is None
                                else [round(float(v), 3) for v in r.hold_probabilities]),
            lift_check=None if r.lift_check is None else r.lift_check.to_dict(),
            lift_path_cam=_rounded(r.lift_path_cam), lift_path_world=_rounded(r.lift_path_world())),
        handover_pose=None if r.handover is None else np.asarray(r.handover.gripper2world).tolist(),
        handover_constraints=[] if r.handover is None else list(r.handover.constraints),
        container_axis=None if r.container_axis is None else ContainerAxisDoc(**r.container_axis.to_dict()),
        part_report=list(r.part_report),
        human_region=None if r.human_region is None else r.human_region.reason,
        hidden_part=None if r.hidden_part is None else HiddenPartDoc(**r.hidden_part.to_dict()),
        arms=None if r.arms is None or not r.arms.applied else r.arms.reason,
        grounding=None if r.grounding is None else r.grounding.to_dict(),
        timings_ms={k: round(v, 2) for k, v in r.timings_ms.items()},
        llm_calls=r.llm_calls, artifacts=dict(r.artifacts),
        object_check=None if r.object_check is None else ObjectCheckDoc(**r.object_check.to_dict()),
        simulation=None if r.simulation is None else SimulationDoc(**r.simulation.to_json()),
    )


def result_json(r: PipelineResult) -> dict[str, object]:
    """The ``run --json`` object (``simulation`` only after a simulated execution)."""
    doc = result_document(r).model_dump(mode="json", exclude={"simulation"} if r.simulation is None else None)
    if r.simulation is not None:  # the simulation's optional keys appear only when set, as it writes them
        doc["simulation"] = r.simulation.to_json()
    return doc


def run_result_schema() -> dict[str, object]:
    """The JSON Schema of ``llm-handover run --json`` (from :class:`RunDocument`)."""
    return RunDocument.model_json_schema()

