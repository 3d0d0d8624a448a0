"""The end-to-end handover pipeline: the paper's figure 2 as one function.

Task Reasoning (stage 1) runs in a worker thread concurrently with perception (stages 2 and 3a); then
part reasoning (3b), grasp generation (4), selection (5) and the handover pose (6). Each stage is called
through its package's public entry function; this module only wires them, times them and writes the run
folder (result JSON, resolved config, transcript, overlay PNG, 3D HTML).
"""

from __future__ import annotations

import json
import logging
import platform
import re
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from llm_handover import __version__
from llm_handover.core.catalog import CLASS_PARTS, CLASSES
from llm_handover.core.geometry import backproject, extrude_along_view, geometry_in_frame
from llm_handover.core.transforms import transform_points
from llm_handover.core.types import Grasp, HandoverPlan, Mask, PartGeometry, PartMask, RGBDFrame
from llm_handover.errors import InputError
from llm_handover.io.scene import Scene
from llm_handover.part_reasoning.arms import extend_arms
from llm_handover.part_reasoning.report import ReasoningStep

log = logging.getLogger(__name__)


# ------------------------------------------------------------------------------------------------ config
@dataclass(frozen=True)
class PipelineConfig:
    """Every choice of a run. Backends are names resolved by each stage's factory."""

    reasoner: str | None = None  # None: the embedded offline default
    segmenter: str = "depth"  # object segmentation backend
    parts_backend: str = "geometric"  # part segmentation stage (a)
    part_reasoning: bool = True  # stage 3(b)
    grasp_backend: str = "antipodal"
    selector: str = "llm"
    k_diverse: int = 10
    seed: int = 0
    constraints: bool = True  # task-aware handover orientation constraints
    check_reachability: bool = True  # handover orientations must have a Panda IK solution (PyBullet)
    # candidates whose hand comes closer than this to the perceived human part slide away within their
    # contacts (grasping.refine); 0 disables. The success rule's 2 cm plus perceived-boundary uncertainty.
    clearance_target_m: float = 0.025
    # when no refined candidate keeps the success rule's 2 cm, the refinement is run again allowing a
    # contact patch this short along the pad width (default 4 mm); 0 disables. Measured (HSR, 75 each):
    # 0 / 3 mm / 2 mm: test 66 / 67 / 68, dev 64 / 64 / 64, seed-11 set 54 / 56 / 56, seed-13 54 / 55 / 55
    relaxed_overlap_m: float = 0.002
    # clearances are measured from the human part extruded along the view rays by its width (its hidden side)
    hidden_side: bool = True
    # up to half the diverse candidates are sampled among the grasps off the perceived human part first
    prefer_off_human_part: bool = True
    # a two-armed tool's handles extend to where it forks (part_reasoning.arms)
    two_armed_fork: bool = True
    # a human part the camera did not see is placed from its class layout where the view is occluded
    # (part_reasoning.hidden: a mug's handle behind its body); the grasp keeps clear of it and the
    # handover presents it
    hidden_parts: bool = True
    # each candidate's estimated chance of holding the object (grasping.hold), shown to the selector:
    # "shipped" (the model fitted on simulated trials), a path to another hold-model JSON, or "" (off)
    hold_model: str = "shipped"
    # the object's unseen back mirrored about the symmetry plane the depth image allows
    # (perception.completion), for the antipodal generator's contacts and collisions: a bottle's body
    # can then be grasped across; objects no plane fits (flat tools) keep the one-view generator.
    # Off by default: on seeds 67/71/79/83 (300 handovers) the HSR is 231 either way and the best
    # candidate's (benchmarks/replay_selection.py's oracle) 254 -> 255 (docs/simulation.md, session 9)
    complete_back: bool = False
    # (u, v) pixel of the object the person means (run --target-pixel), for a table with several objects
    target_pixel: tuple[int, int] | None = None
    write_artifacts: bool = True

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def target_pixel_rc(self) -> tuple[int, int] | None:
        """``target_pixel`` as (row, col), or None."""
        return None if self.target_pixel is None else (int(self.target_pixel[1]), int(self.target_pixel[0]))


@dataclass(frozen=True)
class PipelineResult:
    """Everything a run produced. Poses are in the camera frame unless a name says otherwise."""

    object_name: str
    task: str
    reasoning: Any  # reasoning.TaskReasoning
    object_mask: Mask
    parts: tuple[PartMask, ...]
    geometries: Mapping[str, PartGeometry]  # world frame when cam2world is known
    part_report: tuple[Any, ...]
    candidates: tuple[Grasp, ...]  # diverse subset given to the selector, grasp2cam
    n_generated: int
    selection: Any  # selection.Selection
    grasp: Grasp  # chosen, grasp2cam
    handover: HandoverPlan | None
    timings_ms: Mapping[str, float]
    llm_calls: int
    artifacts: Mapping[str, str] = field(default_factory=dict)
    simulation: Mapping[str, Any] | None = None
    extras: Mapping[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The JSON object of the CLI contract (DESIGN.md, ``llm-handover run --json``)."""
        r = self.reasoning
        out = {
            "object": self.object_name,
            "task": self.task,
            "reasoning": {
                "post_handover_task": r.post_handover_task,
                "object_parts": list(r.object_parts),
                "human_grasp_part": r.human_grasp_part,
                "robot_grasp_part": r.robot_grasp_part,
            },
            "parts": [g.to_dict() for name, g in self.geometries.items() if name != "object"],
            "object_geometry": self.geometries["object"].to_dict() if "object" in self.geometries else None,
            "grasp": {
                "pose": np.asarray(self.grasp.pose).tolist(),
                "frame": "grasp2cam",
                "width": self.grasp.width,
                "score": self.grasp.score,
                "part": getattr(self.selection, "part", None),
                "index": getattr(self.selection, "index", None),
                "n_candidates": len(self.candidates),
                "n_generated": self.n_generated,
                "selector": getattr(self.selection, "selector", None),
                "clearance_refinement": list(self.extras.get("clearance_refinement") or []),
                # the mirrored back the generator used (perception.completion), or why there was none
                "completion": self.extras.get("completion"),
                # the hold model's estimate for every candidate (None: off), in candidate order
                "hold_probabilities": (None if self.extras.get("hold_probabilities") is None
                                       else [round(float(v), 3) for v in self.extras["hold_probabilities"]]),
            },
            "handover_pose": None if self.handover is None else np.asarray(self.handover.gripper2world).tolist(),
            "handover_constraints": [] if self.handover is None else list(self.handover.constraints),
            # a mug's up axis from its body's normals, when the handover used it (else from the parts)
            "container_axis": self.extras.get("container_axis"),
            "part_report": [_step_json(s) for s in self.part_report],
            "human_region": self.extras.get("human_region"),
            # a human part the camera did not see, placed from its layout (its "parts" entry is this hypothesis)
            "hidden_part": self.extras.get("hidden_part"),
            "arms": self.extras.get("arms"),
            # which object on the table is the target, how it was chosen and how sure (perception.grounding)
            "grounding": self.extras.get("grounding"),
            "timings_ms": {k: round(v, 2) for k, v in self.timings_ms.items()},
            "llm_calls": self.llm_calls,
            "artifacts": dict(self.artifacts),
        }
        if self.simulation is not None:
            out["simulation"] = dict(self.simulation)
        return out


def _step_json(step: Any) -> Any:
    if hasattr(step, "to_dict"):
        return step.to_dict()
    if hasattr(step, "__dataclass_fields__"):
        return {k: (v if isinstance(v, (str, int, float, bool, type(None), list, dict)) else str(v))
                for k, v in asdict(step).items()}
    return str(step)


# ------------------------------------------------------------------------------------------------ helpers
_HAND_ME = re.compile(
    r"\b(?:hand|pass|give|bring|get|fetch)\s+(?:me\s+)?(?:the|a|an|that|this|your)\s+([a-z][a-z \-]*?)"
    r"(?=\s*(?:,|\.|;|!|\?|$|\bso\b|\bto\b|\bbecause\b|\bi\b|\bplease\b|\bfor\b|\band\b))",
    re.IGNORECASE,
)


def object_from_task(task: str) -> str:
    """The object a task text asks for: a known class name in it, else the noun after "hand me the".

    Raises :class:`InputError` when neither is found (pass ``--object``).
    """
    low = task.lower()
    aliases = {c: [c, c + "s", c + "es"] for c in CLASSES}
    aliases["scissor"] += ["pair of scissors"]
    aliases["plier"] += ["pair of pliers"]
    aliases["spraying bottle"] += ["spray bottle", "sprayer"]
    aliases["mug"] += ["cup"]
    best = None
    for cls in sorted(CLASSES, key=len, reverse=True):  # "spraying bottle" before "bottle"
        for a in aliases[cls]:
            m = re.search(rf"\b{re.escape(a)}\b", low)
            if m and (best is None or m.start() < best[1]):
                best = (cls, m.start())
        if best and best[0] == cls:
            break
    if best:
        return best[0]
    m = _HAND_ME.search(task)
    if m:
        return m.group(1).strip().lower()
    raise InputError(f"cannot tell which object the task {task!r} asks for; pass --object NAME")


def _prompt_hashes() -> dict[str, str]:
    """Hash of every packaged prompt (one per query kind), recorded with each run."""
    from llm_handover.errors import ConfigError
    from llm_handover.llm.query import prompt_hash, query_kinds

    out = {}
    for kind in query_kinds():
        try:
            out[kind] = prompt_hash(kind)
        except ConfigError:  # a kind registered at run time without a packaged prompt (e.g. by a test)
            continue
    return out


def _versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {"llm-handover": __version__, "python": platform.python_version()}
    for pkg in ("numpy", "open3d-cpu", "open3d", "trimesh", "pydantic", "openai", "pybullet", "xllamacpp"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            continue
    return out


class _Timer:
    """Accumulates wall time per stage name, in milliseconds."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = {}

    @contextmanager
    def __call__(self, name: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.ms[name] = self.ms.get(name, 0.0) + (time.perf_counter() - t0) * 1e3


# ------------------------------------------------------------------------------------------------ run
def run_pipeline(
    scene: Scene | RGBDFrame,
    task: str,
    object_name: str | None = None,
    config: PipelineConfig = PipelineConfig(),
    run_dir: str | Path | None = None,
    reasoner: Any = None,
) -> PipelineResult:
    """Run the whole pipeline on one RGB-D frame (or a loaded scene, whose ground truth the ``gt``
    backends may use). ``run_dir``: where the run folder is written (nothing is written when None).
    ``reasoner``: an already-built reasoner (else built from ``config.reasoner``)."""
    from llm_handover import grasping, selection
    from llm_handover.llm import make_reasoner
    from llm_handover.part_reasoning import refine_parts
    from llm_handover.perception import parts as perception_parts
    from llm_handover.perception.grounding import locate_target
    from llm_handover.reasoning.task import reason_about_task, task_from_utterance

    t_start = time.perf_counter()
    timer = _Timer()
    sc = scene if isinstance(scene, Scene) else Scene(frame=scene)
    frame = sc.frame
    if not task or not task.strip():
        raise InputError("the task text is empty; say what the person will do with the object")
    obj = (object_name or object_from_task(task)).strip().lower()
    run_path = Path(run_dir) if run_dir is not None else None
    if run_path is not None:
        run_path.mkdir(parents=True, exist_ok=True)
    if reasoner is None:
        reasoner = make_reasoner(config.reasoner, run_dir=run_path)
    calls_before = int(getattr(reasoner, "n_calls", 0))
    part_names = list(CLASS_PARTS.get(obj, ()))

    # --- stage 1 in a worker thread, concurrent with stages 2 + 3(a)
    def _reason():
        t0 = time.perf_counter()
        r = reason_about_task(obj, task_from_utterance(task), part_names or None, reasoner)
        return r, (time.perf_counter() - t0) * 1e3

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="task-reasoning") as pool:
        fut = pool.submit(_reason)
        with timer("object_segmentation"):
            # the named object among those on the table (perception.grounding; one object: as segment_object)
            objseg, grounding = locate_target(frame, obj, backend=config.segmenter, scene=sc,
                                              target_pixel=config.target_pixel_rc())
        reasoning_parts = part_names
        if not reasoning_parts:  # unknown class: the part list comes from task reasoning
            reasoning, timer.ms["task_reasoning"] = fut.result()
            reasoning_parts = list(reasoning.candidate_parts) if hasattr(reasoning, "candidate_parts") else list(
                dict.fromkeys([*reasoning.object_parts, reasoning.human_grasp_part, reasoning.robot_grasp_part]))
        with timer("part_segmentation"):
            proposals = perception_parts.segment_parts(
                frame, objseg, obj, reasoning_parts, backend=config.parts_backend, scene=sc, seed=config.seed
            )
        reasoning, timer.ms["task_reasoning"] = fut.result()

    # --- stage 3(b)
    with timer("part_reasoning"):
        if config.part_reasoning:
            pr = refine_parts(frame, objseg.mask, list(proposals), obj, reasoning_parts, reasoner, table=objseg.table)
            parts, geometries, report = tuple(pr.parts), dict(pr.geometries), tuple(pr.report)
        else:
            parts, geometries, report = tuple(p for p in proposals if p.name and not p.mask.empty), {}, ()

    # per-part points in the camera frame (selection and metrics work in the grasp frame = cam)
    part_points_cam: dict[str, np.ndarray] = {}
    for p in parts:
        pts, _ = backproject(frame.depth_m, frame.intrinsics, p.mask)
        if len(pts):
            part_points_cam[p.name] = pts
    for name, pts in part_points_cam.items():  # without stage 3(b): geometry straight from the masks
        geometries.setdefault(name, geometry_in_frame(pts, name, frame.cam2world))
    geometries.setdefault("object", geometry_in_frame(objseg.points_cam, "object", frame.cam2world))
    human_part = resolve_part(reasoning.human_grasp_part, part_points_cam)
    arms = None
    if config.two_armed_fork and objseg.table is not None and reasoning.human_grasp_part:
        # a two-armed tool's handles begin where it forks (the shanks look like the jaws' metal)
        part_points_cam, arms = extend_arms(part_points_cam, human_part, objseg.table.normal)
        for name in (arms.moved or {}):
            geometries.pop(name, None)
            if name in part_points_cam:
                geometries[name] = geometry_in_frame(part_points_cam[name], name, frame.cam2world)
        if arms.moved:
            geometries[human_part] = geometry_in_frame(part_points_cam[human_part], human_part, frame.cam2world)
    region = None
    if objseg.table is not None and reasoning.human_grasp_part:
        # a lever lying over another part (a stapler's upper arm): the person needs its free half
        part_points_cam, region = selection.human_region(part_points_cam, human_part, objseg.table.normal)
    hidden = None
    if config.hidden_parts and reasoning.human_grasp_part and human_part not in part_points_cam:
        hidden = _hidden_part(obj, human_part, part_points_cam, geometries, objseg, frame)
        if hidden is not None:
            part_points_cam[human_part] = hidden.region_cam  # the grasp keeps clear of every place it may be
            if hidden.present:  # else the handover keeps presenting the object's centre, as without it
                geometries[human_part] = geometry_in_frame(hidden.points_cam, human_part, frame.cam2world)
            report = (*report, ReasoningStep("hidden", human_part, "placed from its layout on the object (a hypothesis, "
                                             f"{len(hidden.region_cam)} points)", hidden.reason))
    geometries_cam = {n: geometry_in_frame(pts, n, None) for n, pts in part_points_cam.items()}
    object_geometry_cam = geometry_in_frame(objseg.points_cam, "object", None)

    # --- stage 4 + 5 (with the paper's bounded regeneration inside selection.diverse_candidates)
    completion = None
    if config.complete_back and config.grasp_backend == "antipodal":
        from llm_handover.perception.completion import mirror_completion

        with timer("completion"):
            completion = mirror_completion(objseg.points_cam, objseg.normals_cam, objseg.table, frame.depth_m,
                                           frame.intrinsics, object_mask=objseg.mask)
        log.info("completion: %s", completion.reason)
    completed = completion if completion is not None and completion.applied else None
    # the cloud the grasps are made on: the front and the hypothesised back, a surface whose normals face
    # out everywhere (no one-view tests -- they would take the back's contacts for the unseen side)
    grasp_points, grasp_normals, grasp_kw = (
        (completed.points_cam, completed.normals_cam, {"viewpoint": None}) if completed is not None
        else (objseg.points_cam, objseg.normals_cam, {}))

    def _generate(seed: int):
        return grasping.generate_grasps(
            grasp_points, grasp_normals, objseg.table,
            scene_points_cam=getattr(objseg, "scene_points_cam", None),
            backend=config.grasp_backend, seed=seed, **grasp_kw,
        )

    with timer("grasp_generation"):
        gset = _generate(config.seed)
    with timer("grasp_selection"):
        diverse = selection.diverse_subset(
            gset.grasps, k=config.k_diverse, dominant_side_m=float(np.max(object_geometry_cam.obb_extent)),
            regenerate=lambda attempt: _generate(config.seed + 1000 * attempt).grasps,
            preferred=selection.off_part_mask(part_points_cam, human_part) if config.prefer_off_human_part else None,
        )
        human_pts = part_points_cam.get(human_part)
        if human_pts is not None and len(human_pts) and config.hidden_side and hidden is None:
            # the camera sees one side: the part may extend behind it by about its width, and a finger
            # closing from the far side meets that hidden half first
            width = float(np.sort(geometry_in_frame(human_pts, human_part, None).obb_extent)[1])
            human_pts = extrude_along_view(human_pts, min(width, 0.08), table=objseg.table)
        candidates, refined, clearances = _refine_clearance(list(diverse.grasps), objseg, human_pts, config,
                                                            object_points_cam=grasp_points)
        holds = _hold_probabilities(candidates, objseg, config, object_name=obj)
        sel = selection.select_grasp(
            candidates, geometries_cam, part_points_cam, object_geometry_cam, human_part,
            selector=config.selector, reasoner=reasoner, seed=config.seed, object_name=obj,
            task=task_from_utterance(task), robot_part=resolve_part(reasoning.robot_grasp_part, part_points_cam),
            hand_clearances=clearances, hold_probabilities=holds,
        )

    # --- stage 6: handover pose in the world frame (needs cam2world)
    plan = None
    container = None
    up_world = None
    with timer("handover_pose"):
        if frame.cam2world is not None:
            cam2world = np.asarray(frame.cam2world)
            container, up_world = _perceived_up_axis(obj, objseg, part_points_cam, geometries, cam2world)
            plan = _handover_plan(sel, cam2world, obj, geometries, objseg, human_part, up_world, config)
        else:
            log.warning("no cam2world for this frame: the handover pose needs the camera pose; skipped")
    timer.ms["total"] = (time.perf_counter() - t_start) * 1e3
    llm_calls = int(getattr(reasoner, "n_calls", 0)) - calls_before

    result = PipelineResult(
        object_name=obj, task=task, reasoning=reasoning, object_mask=objseg.mask, parts=parts,
        geometries=geometries, part_report=report, candidates=tuple(candidates), n_generated=len(gset.grasps),
        selection=sel, grasp=sel.grasp, handover=plan, timings_ms=dict(timer.ms), llm_calls=llm_calls,
        extras={"regenerations": getattr(diverse, "regenerations", 0), "human_part": human_part,
                "grounding": grounding.to_dict(),
                "completion": None if completion is None else completion.to_dict(),
                "completion_cloud_cam": None if completed is None else (completed.points_cam, completed.normals_cam),
                "clearance_refinement": refined, "hand_clearances": clearances,
                "hold_probabilities": holds,
                "container_axis": None if container is None else container.to_dict(),
                "up_axis_world": None if up_world is None else [float(v) for v in up_world],
                "human_region": None if region is None else region.reason,
                "hidden_part": None if hidden is None else hidden.to_dict(),
                "arms": None if arms is None or not arms.applied else arms.reason,
                "objseg": objseg, "part_points_cam": part_points_cam, "config": config,
                "cam2world": None if frame.cam2world is None else np.asarray(frame.cam2world, float)},
    )
    if run_path is not None and config.write_artifacts:
        result = write_run_folder(result, frame, run_path, config)
    return result


def _handover_plan(sel: Any, cam2world: np.ndarray, obj: str, geometries: Mapping[str, Any], objseg: Any,
                   human_part: str, up_world: np.ndarray | None, config: PipelineConfig) -> HandoverPlan:
    """Stage 6 for the selected grasp ``sel``: the handover pose in the world frame (the paper's axis rule
    plus the task-aware constraints), checked for a Panda IK solution when configured."""
    from llm_handover.handover import HandoverConfig, handover_pose

    grasp_world = sel.grasp.transformed(cam2world, "world")
    human_center_world = (
        geometries[human_part].center if human_part in geometries
        else transform_points(cam2world, geometry_in_frame(objseg.points_cam, "object", None).center[None])[0]
    )
    return handover_pose(
        grasp_world, human_center_world, grasp_world.center,
        HandoverConfig(), object_name=obj, part_geometries=geometries, human_part=human_part,
        robot_part=getattr(sel, "part", "") or "", constraints=config.constraints,
        reachable=_reachability() if config.check_reachability else None,
        up_world=up_world,
    )


def next_selection(result: PipelineResult, tried: Sequence[int]) -> Any:
    """The selector's next-best choice: the pipeline's selector run again on its diverse candidates
    without those already ``tried`` (indices into ``result.candidates``), as a ``Selection`` whose
    ``index`` points into ``result.candidates``; None when none is left, or when the selector's choice
    lies on the human part (only such candidates remain). What a system with a motion planner does when
    the planner rejects the chosen grasp."""
    from llm_handover import selection
    from llm_handover.reasoning.task import task_from_utterance

    keep = [i for i in range(len(result.candidates)) if i not in set(tried)]
    if not keep:
        return None
    part_points_cam = result.extras.get("part_points_cam") or {}
    objseg = result.extras.get("objseg")
    config = result.extras.get("config") or PipelineConfig()
    if objseg is None:  # a result without its perception (e.g. rebuilt from JSON): the next by order
        return replace(result.selection, grasp=result.candidates[keep[0]], index=keep[0],
                       reason=f"candidate {keep[0]}: the next one in order (no perception to select with)")
    geometries_cam = {n: geometry_in_frame(p, n, None) for n, p in part_points_cam.items()}
    clear = result.extras.get("hand_clearances")
    holds = result.extras.get("hold_probabilities")
    sel = selection.select_grasp(
        [result.candidates[i] for i in keep], geometries_cam, part_points_cam,
        geometry_in_frame(objseg.points_cam, "object", None), result.extras.get("human_part"),
        selector=getattr(result.selection, "selector", config.selector), seed=config.seed,
        object_name=result.object_name, task=task_from_utterance(result.task),
        robot_part=resolve_part(result.reasoning.robot_grasp_part, part_points_cam),
        hand_clearances=None if clear is None else [clear[i] for i in keep],
        hold_probabilities=None if holds is None else [holds[i] for i in keep],
    )
    human = str(result.extras.get("human_part") or "")
    if sel.part is not None and sel.part in human.split("+"):
        # only grasps on the person's part are left: handing it over by that part is no handover
        log.info("no candidate off the %s is left to re-select", human)
        return None
    return replace(sel, index=keep[int(sel.index)])


def with_selection(result: PipelineResult, sel: Any, replan: bool = True) -> PipelineResult:
    """``result`` with ``sel`` (e.g. from :func:`next_selection`) as the chosen grasp and the handover
    pose planned again for it (stage 6 with the run's inputs; ``replan=False`` keeps the old plan, for a
    caller that plans the handover itself)."""
    if not 0 <= int(sel.index) < len(result.candidates):
        raise InputError(f"candidate index {sel.index} out of range: the run has {len(result.candidates)} candidates")
    plan = result.handover
    cam2world = result.extras.get("cam2world")
    if replan and cam2world is not None and result.extras.get("objseg") is not None:
        up = result.extras.get("up_axis_world")
        plan = _handover_plan(sel, np.asarray(cam2world, float), result.object_name, result.geometries,
                              result.extras["objseg"], str(result.extras.get("human_part")),
                              None if up is None else np.asarray(up, float),
                              result.extras.get("config") or PipelineConfig())
    return replace(result, selection=sel, grasp=sel.grasp, handover=plan)


def reselection_reason(failure_cause: str | None, retryable: bool, message: str) -> str | None:
    """Why a simulated execution hands over to the next candidate -- the motion check rejected the grasp
    before the robot moved, or the grasp check failed on an object that did not move -- else None."""
    return message if failure_cause == "motion_failure" or retryable else None


def execute_with_reselection(
    result: PipelineResult,
    execute: Callable[[PipelineResult], Any],
    motion_failure: Callable[[Any], str | None],
    max_reselections: int | None = None,
    replan: bool = True,
) -> tuple[PipelineResult, Any, list[dict[str, Any]]]:
    """Execute the chosen grasp; while the motion check rejects it, the selector's next-best candidate.

    ``execute(result) -> outcome`` runs ``result``'s chosen grasp; ``motion_failure(outcome)`` is the
    motion check's message when it rejected the grasp (before the robot moved), else None. Stops when a
    grasp passes the check, when :func:`next_selection` has no candidate left (or only ones on the human
    part), or after ``max_reselections`` (None: no limit). ``replan``: see :func:`with_selection`.
    Returns ``(the result that was executed last, its outcome, [{"index", "motion_failure"}, ...] of
    the rejected choices)``."""
    rejected: list[dict[str, Any]] = []
    tried = [int(getattr(result.selection, "index", 0))]
    outcome = execute(result)
    while (msg := motion_failure(outcome)) is not None and (
            max_reselections is None or len(rejected) < max_reselections):
        nxt = next_selection(result, tried)
        if nxt is None:
            break
        rejected.append({"index": tried[-1], "motion_failure": msg})
        log.info("candidate %d: %s; re-selected candidate %d", tried[-1], msg, nxt.index)
        tried.append(int(nxt.index))
        result = with_selection(result, nxt, replan=replan)
        outcome = execute(result)
    return result, outcome, rejected


def _refine_clearance(candidates: list[Grasp], objseg: Any, human_points_cam: np.ndarray | None,
                      config: PipelineConfig, object_points_cam: np.ndarray | None = None,
                      ) -> tuple[list[Grasp], list[dict[str, Any]], list[float] | None]:
    """Slide every candidate whose hand comes within ``config.clearance_target_m`` of the perceived human
    part along its pad width / approach, keeping its contacts (:func:`llm_handover.grasping.refine.slide_clear`;
    a target of 0 keeps every candidate). Returns the candidates (same order), one record per moved
    candidate, and each candidate's hand clearance from the human part (None without human points).
    ``object_points_cam``: the cloud the grasps were generated on (the completed one), else the observed."""
    if human_points_cam is None or not len(human_points_cam):
        return candidates, [], None
    from llm_handover.grasping.refine import RefineConfig, hand_clearance, slide_clear

    if config.clearance_target_m <= 0:
        return candidates, [], [hand_clearance(g.pose, g.width, human_points_cam) for g in candidates]
    from llm_handover.simulation.config import SimulationConfig

    def slide(g: Grasp, rc: RefineConfig) -> tuple[Any, float]:
        r = slide_clear(g, objseg.points_cam if object_points_cam is None else object_points_cam,
                        human_points_cam, rc, table=objseg.table,
                        scene_points=getattr(objseg, "scene_points_cam", None))
        # the refinement measured the unmoved grasp exactly; a moved one is measured again on all points
        return r, (hand_clearance(r.grasp.pose, r.grasp.width, human_points_cam) if r.moved else r.clearance_before_m)

    def record(i: int, r: Any, clearance_m: float, **extra: Any) -> dict[str, Any]:
        return {"index": i, "shift_x_m": round(r.shift_m[0], 4), "shift_z_m": round(r.shift_m[1], 4),
                "clearance_before_m": round(r.clearance_before_m, 4), "clearance_m": round(clearance_m, 4),
                "contacts": r.n_contacts, **extra}

    rc = RefineConfig(target_clear_m=config.clearance_target_m)
    out, clear, moved = [], [], {}
    for i, g in enumerate(candidates):
        r, c = slide(g, rc)
        out.append(r.grasp)
        clear.append(c)
        if r.moved:
            moved[i] = record(i, r, r.clearance_m)
    if config.relaxed_overlap_m and max(clear) < SimulationConfig.clearance_min_m:
        # no candidate keeps the person's part clear by the success rule's 2 cm (a toothbrush head barely
        # longer than a pad): a shorter contact patch is a risk to the hold, too little clearance a failed
        # handover
        rr = replace(rc, min_overlap_m=config.relaxed_overlap_m)
        for i, g in enumerate(candidates):
            r, c = slide(g, rr)
            if r.moved and c > clear[i] + 1e-4:
                out[i], clear[i] = r.grasp, c
                moved[i] = record(i, r, c, relaxed_overlap_m=config.relaxed_overlap_m)
    return out, [moved[i] for i in sorted(moved)], clear


def _hold_probabilities(candidates: Sequence[Grasp], objseg: Any, config: PipelineConfig,
                        object_name: str | None = None) -> list[float] | None:
    """Each candidate's :func:`llm_handover.grasping.hold.hold_probabilities` on the perceived object
    (None when ``config.hold_model`` is off or there is no table to know gravity by)."""
    if not config.hold_model or objseg.table is None or not len(candidates):
        return None
    from llm_handover.grasping.hold import HoldModel, hold_probabilities

    model = None if config.hold_model == "shipped" else HoldModel.load(config.hold_model)
    p = hold_probabilities(candidates, objseg.points_cam, getattr(objseg, "normals_cam", None), objseg.table, model,
                           object_name=object_name)
    return [float(v) for v in p]


def _perceived_up_axis(obj: str, objseg: Any, part_points_cam: Mapping[str, np.ndarray],
                       geometries: Mapping[str, Any], cam2world: np.ndarray,
                       frame: str = "world") -> tuple[Any, np.ndarray | None]:
    """:func:`llm_handover.handover.constraints.perceived_up_axis` on the perceived object in the world
    frame (``cam2world`` the camera pose, ``geometries`` those in ``frame``; the camera frame itself with
    ``cam2world`` the identity and ``frame="cam"``)."""
    from llm_handover.handover.constraints import CONTAINER_CLASSES, perceived_up_axis

    if obj not in CONTAINER_CLASSES:
        return None, None
    R = cam2world[:3, :3]
    normals = getattr(objseg, "normals_cam", None)
    table = getattr(objseg, "table", None)
    handle = [pts for name, pts in part_points_cam.items() if "handle" in name.split("+") and len(pts)]
    return perceived_up_axis(
        obj, {n: g for n, g in geometries.items() if getattr(g, "frame", "world") == frame},
        points_world=transform_points(cam2world, np.asarray(objseg.points_cam)),
        normals_world=None if normals is None else np.asarray(normals) @ R.T,
        exclude_points_world=transform_points(cam2world, np.vstack(handle)) if handle else None,
        table_normal_world=None if table is None else R @ np.asarray(table.normal, float),
    )


def _hidden_part(obj: str, human_part: str, part_points_cam: Mapping[str, np.ndarray], geometries: Mapping[str, Any],
                 objseg: Any, frame: RGBDFrame) -> Any:
    """:func:`llm_handover.part_reasoning.hidden.hypothesize_hidden_part` for a human part that was not
    perceived, with the container's axis from the perceived body (camera frame); None when there is none."""
    from llm_handover.part_reasoning.hidden import (
        HIDDEN_PART_LAYOUTS,
        RadialAppendage,
        hypothesize_hidden_part,
    )

    layout = HIDDEN_PART_LAYOUTS.get((obj, human_part))
    if layout is None:
        return None
    axis_cam = None
    if isinstance(layout, RadialAppendage):  # around a container's axis
        geoms_cam = {n: geometry_in_frame(p, n, None) for n, p in part_points_cam.items() if len(p)}
        _, axis_cam = _perceived_up_axis(obj, objseg, part_points_cam, geoms_cam, np.eye(4), frame="cam")
    hidden, why = hypothesize_hidden_part(obj, human_part, part_points_cam, axis_cam, frame.depth_m,
                                          frame.intrinsics, getattr(objseg, "table", None))
    log.info("hidden %s: %s", human_part, why)
    return hidden


_KINEMATICS: Any = None


def _reachability():
    """The Panda IK reachability check, built once per process (~0.8 s: PyBullet and the URDF)."""
    global _KINEMATICS
    if _KINEMATICS is None:
        from llm_handover.simulation import PandaKinematics

        _KINEMATICS = PandaKinematics()
    return _KINEMATICS.reachable


def resolve_part(name: str, available: Mapping[str, Any]) -> str:
    """Map a reasoned part name onto the labels present (a merged label "shaft+tip" contains "tip")."""
    if name in available:
        return name
    for label in available:
        if name in label.split("+"):
            return label
    return name


# ------------------------------------------------------------------------------------------------ outputs
def write_run_folder(result: PipelineResult, frame: RGBDFrame, run_dir: Path, config: PipelineConfig) -> PipelineResult:
    """Write result.json, config.json, overlay.png and scene3d.html; return the result with artifact paths."""
    from llm_handover.viz.overlay import draw_overlay
    from llm_handover.viz.scene3d import write_scene_html

    run_dir.mkdir(parents=True, exist_ok=True)
    human = result.extras.get("human_part")
    artifacts: dict[str, str] = {}
    masks = {p.name: p.mask for p in result.parts}
    title = f"{result.object_name}: {result.task}  |  human: {result.reasoning.human_grasp_part}  robot: {result.reasoning.robot_grasp_part}"
    objseg = result.extras["objseg"]
    part_points = result.extras["part_points_cam"]
    hidden = result.extras.get("hidden_part")
    placed_label = f"{hidden['name']} (not seen: placed)" if hidden else ""
    draw_overlay(frame.color, frame.intrinsics, result.object_mask, masks, result.candidates, result.grasp, human,
                 title, run_dir / "overlay.png", placed_points_cam=part_points.get(hidden["name"]) if hidden else None,
                 placed_label=placed_label)
    artifacts["overlay_png"] = str(run_dir / "overlay.png")
    if frame.cam2world is not None:
        c2w = np.asarray(frame.cam2world)
        obj_pts = transform_points(c2w, objseg.points_cam)
        parts_pts = {n: transform_points(c2w, p) for n, p in part_points.items()}
        cands = [g.transformed(c2w, "world") for g in result.candidates]
        chosen = result.grasp.transformed(c2w, "world")
        fr = "world"
    else:
        obj_pts, parts_pts, cands, chosen, fr = objseg.points_cam, part_points, list(result.candidates), result.grasp, "cam"
    colors = getattr(objseg, "colors", None)
    human3d = human
    if hidden and hidden["name"] in parts_pts:  # the placed part is drawn as what it is
        human3d = f"{hidden['name']} (not seen: placed from its layout)"
        parts_pts = {(human3d if n == hidden["name"] else n): p for n, p in parts_pts.items()}
    write_scene_html(run_dir / "scene3d.html", obj_pts, parts_pts, cands, chosen, human3d, colors, title, fr)
    artifacts["scene3d_html"] = str(run_dir / "scene3d.html")
    transcript = run_dir / "transcript.jsonl"
    if transcript.exists():
        artifacts["transcript"] = str(transcript)
    cfg = {"config": config.to_dict(), "versions": _versions(), "prompt_hashes": _prompt_hashes(),
           "seed": config.seed, "object": result.object_name, "task": result.task}
    (run_dir / "config.json").write_text(json.dumps(cfg, indent=1))
    artifacts["config"] = str(run_dir / "config.json")
    artifacts["result_json"] = str(run_dir / "result.json")
    result = replace(result, artifacts=artifacts)
    (run_dir / "result.json").write_text(json.dumps(result.to_json(), indent=1))
    return result


def summary_lines(result: PipelineResult) -> list[str]:
    """A short human-readable summary of a run (what ``llm-handover run`` prints without ``--json``)."""
    r = result.reasoning
    g = result.grasp
    lines = [
        f"object: {result.object_name}   task: {result.task}",
        f"post-handover task: {r.post_handover_task}",
        f"human grasps: {r.human_grasp_part}   robot grasps: {r.robot_grasp_part}   "
        f"functional parts: {', '.join(r.object_parts)}",
        "parts found: " + ", ".join(f"{p.name} ({p.mask.area} px)" for p in result.parts),
    ]
    if not getattr(r, "understood", True):  # the reasoner answered with the object's default
        lines.append(f"task not understood: {r.understanding}; the parts are the object's default")
    gr = result.extras.get("grounding")
    if gr and gr.get("n_instances", 1) > 1:
        lines.append(f"target: {gr['method']}, confidence {gr['confidence']:.2f}, {gr['n_instances']} objects on "
                     f"the table -- {gr['reason']}")
    hidden = result.extras.get("hidden_part")
    if hidden:
        where = (f" in the {hidden['sector_deg']:.0f} deg around the body hidden from the camera"
                 if hidden["sector_deg"] > 0 else "")
        lines.append(f"{hidden['name']}: not seen; placed from its layout{where} (a hypothesis, kept clear"
                     + (" and presented)" if hidden.get("presented", True) else "; not presented)"))
    done = result.extras.get("completion")
    if done:  # --complete-back: the mirrored back the grasps were made on, or why there was none
        lines.append(f"unseen back: {done['reason'] if done['applied'] else 'not completed: ' + done['reason']}")
    lines += [
        f"grasp: on {getattr(result.selection, 'part', '?')}, candidate {getattr(result.selection, 'index', '?')} "
        f"of {len(result.candidates)} diverse ({result.n_generated} generated), width {g.width * 100:.1f} cm, "
        f"centre (cam) {np.round(g.center, 3).tolist()}",
    ]
    if result.handover is not None:
        p = np.asarray(result.handover.gripper2world)[:3, 3]
        cons = ", ".join(result.handover.constraints) or "none"
        lines.append(f"handover pose (world): position {np.round(p, 3).tolist()}, constraints: {cons}")
    if result.simulation is not None:
        s = result.simulation
        lines.append(
            f"simulation: {'SUCCESS' if s.get('success') else 'FAILED (' + str(s.get('failure_cause')) + ')'}  "
            f"held {s.get('held_s')} s, clearance {s.get('clearance_m')} m, facing {s.get('facing_angle_deg')} deg"
        )
        for rej in s.get("reselections") or ():
            lines.append(f"  candidate {rej['index']} rejected: {rej['motion_failure']}")
        if not s.get("success") and s.get("message"):
            lines.append(f"  {s['message']}")
    t = result.timings_ms
    lines.append("timings (ms): " + ", ".join(f"{k} {v:.0f}" for k, v in t.items()) + f"   LLM calls: {result.llm_calls}")
    for k, v in result.artifacts.items():
        lines.append(f"wrote {k}: {v}")
    return lines


def simulate_result(result: PipelineResult, scene: Scene | RGBDFrame, run_dir: str | Path | None,
                    max_reselections: int | None = None) -> PipelineResult:
    """Execute the chosen grasp and handover in PyBullet and attach the ``simulation`` JSON object.

    The simulation plans the whole motion before it moves; when that check fails (``motion_failure``:
    the approach collides, no IK), or when the grasp check after closing fails on an object that did not
    move (``retryable``: a finger does not touch it), the selector's next-best candidate is planned and
    executed instead (:func:`next_selection`), like a system with a motion planner and a gripper that
    reports a failed grasp, until one passes the checks or the
    candidates run out (``max_reselections``: at most that many; None: all). The returned result has the
    executed grasp and its handover pose; ``simulation.reselections`` lists the rejected choices."""
    from llm_handover.simulation import run_and_record

    def sim_info(sim: Any) -> dict[str, Any]:
        return dict(sim.get("simulation", sim))

    result, sim, rejected = execute_with_reselection(
        result, lambda r: run_and_record(r, scene, run_dir),
        lambda sim: reselection_reason(sim_info(sim).get("failure_cause"), bool(sim_info(sim).get("retryable")),
                                       sim_info(sim).get("message", "")),
        max_reselections=max_reselections,
    )
    info = sim_info(sim)
    info["reselections"] = rejected
    out = replace(result, simulation=info)
    if run_dir is not None and result.artifacts:
        if rejected and result.extras.get("objseg") is not None:  # the overlays show the executed grasp
            frame = scene.frame if isinstance(scene, Scene) else scene
            out = write_run_folder(out, frame, Path(run_dir), result.extras.get("config") or PipelineConfig())
        arts = dict(out.artifacts)
        for k, v in (sim.get("artifacts", {}) if isinstance(sim, dict) else {}).items():
            arts[k] = v
        out = replace(out, artifacts=arts)
        (Path(run_dir) / "result.json").write_text(json.dumps(out.to_json(), indent=1))
    return out
