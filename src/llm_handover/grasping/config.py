"""Stage 4's config: the grasp generator, the clearance refinement and the hold estimates."""

from __future__ import annotations

from dataclasses import dataclass, field

from llm_handover.errors import ConfigError
from llm_handover.grasping.antipodal import AntipodalConfig
from llm_handover.grasping.clutter import ClutterGraspConfig
from llm_handover.grasping.lift import LiftCheckConfig
from llm_handover.grasping.refine import RefineConfig


@dataclass(frozen=True)
class VNEdgeGraspOptions:
    """Options of the ``vn-edgegrasp`` backend. ``checkpoint``: the folder of its published parameters
    (``checkpoints/*-ckpt-105.pt``); None: ``$LLM_HANDOVER_EDGEGRASP_DIR``."""

    checkpoint: str | None = None


@dataclass(frozen=True)
class GraspingConfig:
    """Which generator (its options: the field named after it), then the per-candidate refinements.

    ``refine``: candidates whose hand comes closer than ``refine.target_clear_m`` to the perceived human
    part slide away within their contacts (grasping.refine); a target of 0 disables it.
    ``relaxed_overlap_m``: when no refined candidate keeps ``success_clearance_m`` (the success rule's
    2 cm), the refinement runs again allowing a contact patch this short along the pad width; 0 disables.
    Measured (HSR, 75 each): 0 / 3 mm / 2 mm: test 66 / 67 / 68, dev 64 / 64 / 64, seed-11 set 54 / 56 /
    56, seed-13 54 / 55 / 55. ``hidden_side``: clearances are measured from the human part extruded
    along the view rays by its width (its hidden side). ``hold_model``: each candidate's estimated
    chance of holding the object (grasping.hold), shown to the selector: "shipped" (the mean of the
    logistic and the boosted model fitted on simulated trials), a path to one model (a logistic JSON or a
    boosted .npz), or "" (off).
    """

    backend: str = "antipodal"  # antipodal | vn-edgegrasp (alias edgegrasp)
    antipodal: AntipodalConfig = field(default_factory=AntipodalConfig)
    vn_edgegrasp: VNEdgeGraspOptions = field(default_factory=VNEdgeGraspOptions)
    refine: RefineConfig = field(default_factory=RefineConfig)
    relaxed_overlap_m: float = 0.002
    success_clearance_m: float = 0.02
    hidden_side: bool = True
    max_hidden_side_m: float = 0.08  # the extrusion is the part's width, at most this
    hold_model: str = "shipped"
    # one object on the table and no diverse candidate keeps the hand ``refine.target_clear_m`` from the
    # (extruded) human part with an estimated chance to hold of ``clear_resample_min_hold`` (0: clearance
    # only): the sampler runs once more seeded on the other parts' points at least
    # ``clear_resample_distance_m`` from it (or their farthest quarter), and the selection is made on the
    # pool with those grasps when its best candidate is better (pipeline.run; distance 0: off)
    clear_resample_distance_m: float = 0.03
    clear_resample_min_hold: float = 0.8
    # several objects on the table: the lift's collision check (grasping.lift) removes candidates whose
    # hand would rise through a neighbour's points; ``on_object_covered``: when another object lies on the
    # target (lifting it would carry that one along), "fail" (TargetCoveredError) or "warn" (go on)
    lift: LiftCheckConfig = field(default_factory=LiftCheckConfig)
    on_object_covered: str = "fail"
    # several objects on the table: the antipodal sampler checks up to this many candidates for collisions
    # (antipodal.max_checked, 768, otherwise): the neighbours reject many, and at 768 checks a screwdriver
    # beside two others kept 3 grasps, none on its handle (dev set; 10, 7 on the handle, at 3000)
    clutter_max_checked: int = 2304
    # several objects on the table: the neighbours' unseen volume and re-sampling on the robot's part
    # (grasping.clutter)
    clutter: ClutterGraspConfig = field(default_factory=ClutterGraspConfig)

    def __post_init__(self) -> None:
        if self.on_object_covered not in ("fail", "warn"):
            raise ConfigError(f"grasping.on_object_covered = {self.on_object_covered!r}; use 'fail' or 'warn'")
