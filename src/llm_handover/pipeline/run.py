"""The end-to-end handover pipeline: the paper's figure 2 as a composition of the stages.

Task Reasoning (stage 1) runs in a worker thread concurrently with perception (stages 2 and 3a); then
part reasoning (3b), grasp generation (4), selection (5) and the handover pose (6). Each stage is called
through its package's entry functions with its section of :class:`PipelineConfig`; this module only
wires them and times them. The run folder is written by :mod:`.run_folder`, execution in simulation
(with re-selection) by :mod:`.execute`.
"""

from __future__ import annotations

import contextvars
import logging
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager, nullcontext
from dataclasses import asdict, dataclass, is_dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

import numpy as np

from llm_handover.core.catalog import CLASS_PARTS, resolve_part
from llm_handover.core.geometry import backproject, extrude_along_view, geometry_in_frame
from llm_handover.core.transforms import transform_points
from llm_handover.core.types import Grasp, HandoverPlan, PartGeometry, RGBDFrame
from llm_handover.errors import InputError
from llm_handover.io.scene import Scene
from llm_handover.pipeline.config import PipelineConfig
from llm_handover.pipeline.result import PipelineResult

log = logging.getLogger(__name__)


class _Timer:
    """Accumulates wall time per stage name, in milliseconds."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = {}

    @contextmanager
    def __call__(self, name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.ms[name] = self.ms.get(name, 0.0) + (time.perf_counter() - t0) * 1e3


def backend_options(stage_config: Any, backend: str) -> dict[str, Any]:
    """The options of ``backend``: the stage config's field named after it (``-`` as ``_``), else none."""
    opts = getattr(stage_config, backend.replace("-", "_"), None)
    return asdict(opts) if is_dataclass(opts) else {}


@dataclass(frozen=True)
class _HumanSide:
    """Stage 3(b)'s per-part points and what placed them (the fork, the free half, the hidden part)."""

    part_points_cam: dict[str, np.ndarray]
    geometries: dict[str, PartGeometry]
    human_part: str
    report: tuple[Any, ...]
    arms: Any
    region: Any
    hidden: Any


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
    ``reasoner``: an already-built reasoner (else built from ``config.reasoning.reasoner``).

    Inputs are checked first (task text and object name bounded and printable, settings in range), the
    run folder is claimed with :func:`llm_handover.io.outputs.prepare_output_dir` (never an input folder,
    never another run's files), and the whole run runs inside ``config.deadline_s``."""
    from llm_handover.core.text import check_object_name, check_task_text
    from llm_handover.llm.chat import ENV_DEADLINE, check_seconds, deadline_scope, env_seconds
    from llm_handover.pipeline.checks import check_run_config
    from llm_handover.reasoning import object_from_task

    if not isinstance(task, str) or not task.strip():
        raise InputError("the task text is empty; say what the person will do with the object")
    task = check_task_text(task, "the task text")
    obj = check_object_name(object_name if object_name is not None else object_from_task(task),
                            "--object" if object_name is not None else "the object named in the task")
    check_run_config(config)
    with deadline_scope(check_seconds(config.deadline_s, "deadline_s") or env_seconds(ENV_DEADLINE, None)):
        return _run_checked(scene, task, obj, config, run_dir, reasoner)


def _run_checked(scene: Scene | RGBDFrame, task: str, obj: str, config: PipelineConfig, run_dir: Any,
                 reasoner: Any) -> PipelineResult:
    from llm_handover.io.outputs import prepare_output_dir
    from llm_handover.llm import make_reasoner
    from llm_handover.llm.chat import check_deadline

    t_start = time.perf_counter()
    timer = _Timer()
    sc = scene if isinstance(scene, Scene) else Scene(frame=scene)
    frame = sc.frame
    if config.grasping.backend in ("vn-edgegrasp", "edgegrasp"):  # fail before perception, not after it
        from llm_handover.grasping import check_vn_edgegrasp_available

        check_vn_edgegrasp_available(config.grasping.vn_edgegrasp.checkpoint)
    run_path = None
    if run_dir is not None:  # never an input folder, never over another run's files (io.outputs)
        run_path = prepare_output_dir(run_dir, inputs=[sc.path]).path
    if reasoner is None:
        t = config.reasoning.llm_timeout_s
        reasoner = make_reasoner(config.reasoning.reasoner, run_dir=run_path, **({} if t is None else {"timeout_s": t}))
    calls_before = int(getattr(reasoner, "n_calls", 0))

    reasoning, objseg, grounding, parts, geometries, report, reasoning_parts, object_check = _perceive_and_reason(
        sc, task, obj, config, reasoner, timer)
    check_deadline("part reasoning")
    side = _human_side(frame, obj, reasoning, objseg, parts, geometries, report, config)
    several = _several(grounding)
    completion, gen = _generator(frame, objseg, config, timer)
    stage = _grasp_stage(obj, objseg, gen, config, timer, several)
    with timer("grasp_generation"):
        gset = stage.generate(config.seed)
    check_deadline("grasp generation")
    with timer("grasp_selection"):
        candidates, refined, holds, sel, regenerations = _select(task, obj, reasoning, objseg, side, gset, gen,
                                                                 config, reasoner, stage)
    check_deadline("grasp selection")
    with timer("lift_paths") if stage.lifts else nullcontext():
        lift_final = stage.check(candidates)  # each final candidate's lift path (the refinement moved some)

    plan, container, up_world = None, None, None
    with timer("handover_pose"):
        if frame.cam2world is not None:
            cam2world = np.asarray(frame.cam2world)
            container, up_world = perceived_up_axis(obj, objseg, side.part_points_cam, side.geometries, cam2world)
            plan = plan_handover(sel, cam2world, obj, side.geometries, objseg, side.human_part, up_world, config)
        else:
            log.warning("no cam2world for this frame: the handover pose needs the camera pose; skipped")
    timer.ms["total"] = (time.perf_counter() - t_start) * 1e3

    result = PipelineResult(
        object_name=obj, task=task, reasoning=reasoning, object_segmentation=objseg, grounding=grounding, parts=parts,
        geometries=side.geometries, part_report=side.report, part_points_cam=side.part_points_cam,
        human_part=side.human_part, candidates=tuple(candidates), n_generated=len(gset.grasps),
        regenerations=regenerations, selection=sel, grasp=sel.grasp, handover=plan, config=config,
        cam2world=None if frame.cam2world is None else np.asarray(frame.cam2world, float),
        timings_ms=dict(timer.ms), llm_calls=int(getattr(reasoner, "n_calls", 0)) - calls_before,
        clearance_refinement=refined.moves, hand_clearances=refined.clearances_m, hold_probabilities=holds,
        completion=completion, container_axis=container,
        up_axis_world=None if up_world is None else tuple(float(v) for v in up_world),
        human_region=side.region, hidden_part=side.hidden,
        arms=side.arms if side.arms is not None and side.arms.applied else None,
        object_check=object_check, lift_check=stage.lift_check,
        lift_paths_cam=None if lift_final is None else tuple(lift_final.path_of(i) for i in range(len(candidates))),
    )
    if run_path is not None and config.write_artifacts:
        from llm_handover.pipeline.run_folder import write_run_folder

        result = write_run_folder(result, frame, run_path, config)
    return result


def _perceive_and_reason(sc: Scene, task: str, obj: str, config: PipelineConfig, reasoner: Any, timer: _Timer):
    """Stages 1, 2, 3(a) and 3(b): task reasoning in a worker thread while perception runs."""
    from llm_handover.llm.chat import check_deadline
    from llm_handover.part_reasoning import refine_parts
    from llm_handover.perception import locate_target, segment_parts
    from llm_handover.pipeline.checks import check_object_plausible, import_heavy_modules
    from llm_handover.reasoning import reason_about_task, referring_from_task, task_from_utterance

    frame = sc.frame
    part_names = list(CLASS_PARTS.get(obj, ()))

    def _reason():
        t0 = time.perf_counter()
        r = reason_about_task(obj, task_from_utterance(task), part_names or None, reasoner)
        return r, (time.perf_counter() - t0) * 1e3

    seg_cfg, parts_cfg = config.segmentation, config.parts
    import_heavy_modules()  # before the worker thread imports anything (imports racing across threads)
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="task-reasoning") as pool:
        fut = pool.submit(contextvars.copy_context().run, _reason)  # the run's deadline goes along
        with timer("object_segmentation"):
            # the named object among those on the table (perception.grounding; one object: as segment_object)
            tp = seg_cfg.target_pixel
            objseg, grounding = locate_target(frame, obj, backend=seg_cfg.backend, scene=sc,
                                              target_pixel=None if tp is None else (int(tp[1]), int(tp[0])),
                                              config=seg_cfg.grounding, referring=referring_from_task(task, obj),
                                              **backend_options(seg_cfg, seg_cfg.backend))
        check_deadline("object segmentation")
        object_check = check_object_plausible(obj, objseg, frame)
        reasoning_parts = part_names
        if not reasoning_parts:  # unknown class: the part list comes from task reasoning
            reasoning, timer.ms["task_reasoning"] = fut.result()
            reasoning_parts = list(dict.fromkeys(
                [*reasoning.object_parts, reasoning.human_grasp_part, reasoning.robot_grasp_part]))
        with timer("part_segmentation"):
            proposals = segment_parts(frame, objseg, obj, reasoning_parts, backend=parts_cfg.backend, scene=sc,
                                      seed=config.seed, **backend_options(parts_cfg, parts_cfg.backend))
        reasoning, timer.ms["task_reasoning"] = fut.result()
    check_deadline("part segmentation and task reasoning")

    with timer("part_reasoning"):
        pr_cfg = config.part_reasoning
        if pr_cfg.enabled:
            pr = refine_parts(frame, objseg.mask, list(proposals), obj, reasoning_parts, reasoner, table=objseg.table,
                              config=pr_cfg.refine)
            parts, geometries, report = tuple(pr.parts), dict(pr.geometries), tuple(pr.report)
        else:
            parts, geometries, report = tuple(p for p in proposals if p.name and not p.mask.empty), {}, ()
    return reasoning, objseg, grounding, parts, geometries, report, reasoning_parts, object_check


def _human_side(frame: RGBDFrame, obj: str, reasoning: Any, objseg: Any, parts: tuple, geometries: dict,
                report: tuple, config: PipelineConfig) -> _HumanSide:
    """Per-part points in the camera frame (selection and metrics work in the grasp frame = cam), with
    the human part's points as the grasp must avoid them: a two-armed tool's handles to its fork, a lever's
    free half, a hidden part placed from its layout."""
    from llm_handover.part_reasoning import ReasoningStep, extend_arms
    from llm_handover.part_reasoning.hidden import hypothesize_hidden_part, needs_body_axis
    from llm_handover.selection import human_region

    pr_cfg = config.part_reasoning
    part_points_cam: dict[str, np.ndarray] = {}
    for p in parts:
        pts, _ = backproject(frame.depth_m, frame.intrinsics, p.mask)
        if len(pts):
            part_points_cam[p.name] = pts
    for name, pts in part_points_cam.items():  # without stage 3(b): geometry straight from the masks
        geometries.setdefault(name, geometry_in_frame(pts, name, frame.cam2world))
    geometries.setdefault("object", geometry_in_frame(objseg.points_cam, "object", frame.cam2world))
    human_part = resolve_part(reasoning.human_grasp_part, part_points_cam)
    arms = region = hidden = None
    if pr_cfg.two_armed_fork and objseg.table is not None and reasoning.human_grasp_part:
        # a two-armed tool's handles begin where it forks (the shanks look like the jaws' metal)
        part_points_cam, arms = extend_arms(part_points_cam, human_part, objseg.table.normal)
        for name in (arms.moved or {}):
            geometries.pop(name, None)
            if name in part_points_cam:
                geometries[name] = geometry_in_frame(part_points_cam[name], name, frame.cam2world)
        if arms.moved:
            geometries[human_part] = geometry_in_frame(part_points_cam[human_part], human_part, frame.cam2world)
    if objseg.table is not None and reasoning.human_grasp_part:
        # a lever lying over another part (a stapler's upper arm): the person needs its free half
        part_points_cam, region = human_region(part_points_cam, human_part, objseg.table.normal)
    if pr_cfg.hidden_parts and reasoning.human_grasp_part and human_part not in part_points_cam:
        axis_cam = None
        if needs_body_axis(obj, human_part):  # around a container's axis, from the perceived body
            geoms_cam = {n: geometry_in_frame(p, n, None) for n, p in part_points_cam.items() if len(p)}
            _, axis_cam = perceived_up_axis(obj, objseg, part_points_cam, geoms_cam, np.eye(4), frame="cam")
        hidden, why = hypothesize_hidden_part(obj, human_part, part_points_cam, axis_cam, frame.depth_m,
                                              frame.intrinsics, objseg.table, config=pr_cfg.hidden)
        log.info("hidden %s: %s", human_part, why)
        if hidden is not None:
            part_points_cam[human_part] = hidden.region_cam  # the grasp keeps clear of every place it may be
            if hidden.present:  # else the handover keeps presenting the object's centre, as without it
                geometries[human_part] = geometry_in_frame(hidden.points_cam, human_part, frame.cam2world)
            report = (*report, ReasoningStep("hidden", human_part, "placed from its layout on the object (a hypothesis, "
                                             f"{len(hidden.region_cam)} points)", hidden.reason))
    return _HumanSide(part_points_cam, geometries, human_part, report, arms, region, hidden)


@dataclass(frozen=True)
class _GraspCloud:
    points_cam: np.ndarray
    normals_cam: np.ndarray
    options: Mapping[str, Any]  # generator keywords for this cloud (a completed one has no viewpoint)


@dataclass(frozen=True)
class _Generator:
    cloud: _GraspCloud
    generate: Callable[..., Any]  # (seed, scene_points_cam, **generator options) -> GraspSet


def _several(grounding: Any) -> bool:
    """Grounding saw another object on the table than the target: an instance it did not take as part of
    it (an object the instance segmentation cut into pieces that grounding took whole is one object)."""
    if grounding is None or int(getattr(grounding, "n_instances", 1)) <= 1:
        return False
    chosen = getattr(grounding, "chosen", ())
    return not chosen or len(set(chosen)) < int(grounding.n_instances)


def _generator(frame: RGBDFrame, objseg: Any, config: PipelineConfig, timer: _Timer) -> tuple[Any, _Generator]:
    """Stage 4's sampler on the perceived cloud, or on the cloud with its mirrored back
    (``segmentation.complete_back``): ``generate(seed, scene_points_cam, **options)``."""
    from llm_handover.grasping import generate_grasps
    from llm_handover.perception import mirror_completion

    completion = None
    seg_cfg = config.segmentation
    if seg_cfg.complete_back and config.grasping.backend == "antipodal":
        with timer("completion"):
            completion = mirror_completion(objseg.points_cam, objseg.normals_cam, objseg.table, frame.depth_m,
                                           frame.intrinsics, object_mask=objseg.mask, config=seg_cfg.completion)
        log.info("completion: %s", completion.reason)
    done = completion if completion is not None and completion.applied else None
    # the cloud the grasps are made on: the front and the hypothesised back, a surface whose normals face
    # out everywhere (no one-view tests -- they would take the back's contacts for the unseen side)
    cloud = (_GraspCloud(done.points_cam, done.normals_cam, {"viewpoint": None}) if done is not None
             else _GraspCloud(objseg.points_cam, objseg.normals_cam, {}))
    g_cfg = config.grasping
    opts = backend_options(g_cfg, "vn-edgegrasp" if g_cfg.backend == "edgegrasp" else g_cfg.backend)
    n_samples = opts.pop("n_samples", None)  # None: the backend's default

    def generate(seed: int, scene_points_cam: np.ndarray | None, **more: Any):
        return generate_grasps(cloud.points_cam, cloud.normals_cam, objseg.table, scene_points_cam=scene_points_cam,
                               backend=g_cfg.backend, seed=seed, **{"n_samples": n_samples, **opts, **cloud.options, **more})

    return completion, _Generator(cloud, generate)


def _grasp_stage(obj: str, objseg: Any, gen: _Generator, config: PipelineConfig, timer: _Timer, several: bool):
    """The candidate pool's path (grasping.clutter.ClutterGrasps): with several objects on the table the
    neighbours' occupancy, the larger candidate budget, the lift check and the re-sampling; with one, the
    plain sampler."""
    from llm_handover.grasping.clutter import ClutterGrasps

    scene_pts = getattr(objseg, "scene_points_cam", None)
    with timer("neighbour_occupancy") if several and scene_pts is not None and len(scene_pts) else nullcontext():
        return ClutterGrasps(gen.generate, objseg.table, objseg.points_cam, scene_pts, config.grasping, several,
                             seed=config.seed, antipodal=config.grasping.backend == "antipodal", object_name=obj)


def _select(task: str, obj: str, reasoning: Any, objseg: Any, side: _HumanSide, gset: Any, gen: _Generator,
            config: PipelineConfig, reasoner: Any, stage: Any):
    """Stage 5 (with the paper's bounded regeneration inside selection.diverse_subset), after the
    clearance refinement and the hold estimates of the diverse candidates (grasping). ``stage``: the
    candidate pool's path (grasping.clutter.ClutterGrasps: with several objects the lift check, and the
    sampler runs again on the robot's side when the neighbours left too few grasps there)."""
    from llm_handover.grasping import hold_estimates, refine_for_clearance
    from llm_handover.reasoning import task_from_utterance
    from llm_handover.selection import diverse_subset, off_part_mask, select_grasp

    g_cfg, s_cfg = config.grasping, config.selection
    part_points_cam, human_part = side.part_points_cam, side.human_part
    object_geometry_cam = geometry_in_frame(objseg.points_cam, "object", None)
    preferred = off_part_mask(part_points_cam, human_part) if s_cfg.prefer_off_human_part else None
    pool = stage.pool(gset, preferred, part_points_cam, human_part)
    diverse = diverse_subset(
        pool, k=s_cfg.k_diverse, dominant_side_m=float(np.max(object_geometry_cam.obb_extent)),
        regenerate=stage.regenerate, preferred=preferred,
    )
    human_pts = part_points_cam.get(human_part)
    if human_pts is not None and len(human_pts) and g_cfg.hidden_side and side.hidden is None:
        # the camera sees one side: the part may extend behind it by about its width, and a finger
        # closing from the far side meets that hidden half first
        width = float(np.sort(geometry_in_frame(human_pts, human_part, None).obb_extent)[1])
        human_pts = extrude_along_view(human_pts, min(width, g_cfg.max_hidden_side_m), table=objseg.table)
    cloud = gen.cloud

    def refine(grasps: Sequence[Grasp]) -> Any:
        return refine_for_clearance(
            list(grasps), cloud.points_cam, human_pts, g_cfg.refine, relaxed_overlap_m=g_cfg.relaxed_overlap_m,
            success_clearance_m=g_cfg.success_clearance_m, table=objseg.table, scene_points=stage.obstacles_cam)

    def holds_of(grasps: Sequence[Grasp]) -> tuple[float, ...] | None:
        return hold_estimates(list(grasps), objseg.points_cam, getattr(objseg, "normals_cam", None), objseg.table,
                              g_cfg.hold_model, object_name=obj)

    refined, holds = refine(diverse.grasps), None
    if not stage.several and g_cfg.backend == "antipodal":
        diverse, refined, holds = _clear_side_resample(pool, diverse, refined, part_points_cam, human_part, human_pts,
                                                       stage, config, preferred, refine, object_geometry_cam, holds_of)
    candidates = list(refined.candidates)
    if holds is None:  # (the re-sampling's check computed them for these candidates already)
        holds = holds_of(candidates)
    geometries_cam = {n: geometry_in_frame(pts, n, None) for n, pts in part_points_cam.items()}
    sel = select_grasp(
        candidates, geometries_cam, part_points_cam, object_geometry_cam, human_part,
        selector=s_cfg.selector, reasoner=reasoner, seed=config.seed, object_name=obj,
        task=task_from_utterance(task), robot_part=resolve_part(reasoning.robot_grasp_part, part_points_cam),
        hand_clearances=None if refined.clearances_m is None else list(refined.clearances_m),
        hold_probabilities=None if holds is None else list(holds),
    )
    return candidates, refined, holds, sel, int(getattr(diverse, "regenerations", 0))


#: the clear-side re-sampling run's seed is the run's seed plus this (clutter's re-sampling adds 500, the
#: diversity step's regenerations 1000 k)
CLEAR_RESAMPLE_SEED_OFFSET = 700


def _n_viable(clearances: Sequence[float], holds: Sequence[float] | None, target_m: float, min_hold: float) -> int:
    """How many candidates keep the hand ``target_m`` from the person's part and, with hold estimates,
    hold with at least ``min_hold``."""
    ok = np.asarray(clearances, float) >= target_m
    if holds is not None:
        ok &= np.asarray(holds, float) >= min_hold
    return int(np.count_nonzero(ok))


def _clear_side_resample(pool: Sequence[Grasp], diverse: Any, refined: Any, part_points_cam: Mapping[str, np.ndarray],
                         human_part: str | None, human_pts: np.ndarray | None, stage: Any, config: PipelineConfig,
                         preferred: Any, refine: Callable, object_geometry_cam: PartGeometry,
                         holds_of: Callable[[Sequence[Grasp]], Sequence[float] | None] = lambda g: None):
    """One object, and no diverse candidate both keeps the hand ``refine.target_clear_m`` from the human
    part and holds with an estimated chance of ``clear_resample_min_hold`` (a knife whose thin blade gave
    the sampler few grasps, a toothbrush head, a lying spray bottle): sample once more seeded on the
    robot's side away from the human part (:func:`~llm_handover.grasping.refine.clear_side_points`), and
    take the diverse subset of the larger pool when it has such a candidate (a subset that has none
    either is no better: among candidates that all miss the bar the selector's choice is a coin flip).
    ``stage``: the candidate pool's path (its ``generate`` and ``keep``). Returns ``(diverse, refined,
    holds)``: ``holds`` the hold estimates of ``refined``'s candidates when the check computed them, else None."""
    from llm_handover.errors import NoFeasibleGraspError
    from llm_handover.grasping.clutter import off_part_points
    from llm_handover.grasping.refine import clear_side_points
    from llm_handover.selection import diverse_subset

    g_cfg = config.grasping
    dist, target = g_cfg.clear_resample_distance_m, g_cfg.refine.target_clear_m
    clear = refined.clearances_m
    if dist <= 0 or human_pts is None or not len(human_pts) or not clear:
        return diverse, refined, None
    min_hold = g_cfg.clear_resample_min_hold
    holds = holds_of(refined.candidates) if min_hold > 0 else None
    if _n_viable(clear, holds, target, min_hold):
        return diverse, refined, holds
    seeds = clear_side_points(off_part_points(part_points_cam, human_part), human_pts, dist)
    if not len(seeds):
        return diverse, refined, holds
    try:
        new = list(stage.keep(stage.generate(config.seed + CLEAR_RESAMPLE_SEED_OFFSET, seed_points=seeds,
                                             **g_cfg.clutter.generator_options()).grasps))
    except NoFeasibleGraspError as e:
        log.info("clear-side re-sampling found no grasp: %s", e)
        return diverse, refined, holds
    if not new:
        return diverse, refined, holds
    diverse2 = diverse_subset(list(pool) + new, k=config.selection.k_diverse,
                              dominant_side_m=float(np.max(object_geometry_cam.obb_extent)), preferred=preferred)
    refined2 = refine(diverse2.grasps)
    holds2 = holds_of(refined2.candidates) if holds is not None else None
    n = _n_viable(refined2.clearances_m, holds2, target, min_hold)
    log.info("clear-side re-sampling: %d grasps joined a pool of %d; %d of the new subset's %d candidates keep the "
             "hand %.3f m clear%s", len(new), len(pool), n, len(refined2.candidates), target,
             f" and hold with >= {min_hold}" if holds is not None else "")
    return (diverse2, refined2, holds2) if n else (diverse, refined, holds)


def perceived_up_axis(obj: str, objseg: Any, part_points_cam: Mapping[str, np.ndarray],
                      geometries: Mapping[str, Any], cam2world: np.ndarray,
                      frame: str = "world") -> tuple[Any, np.ndarray | None]:
    """:func:`llm_handover.handover.perceived_up_axis` on the perceived object in the world frame
    (``cam2world`` the camera pose, ``geometries`` those in ``frame``; the camera frame itself with
    ``cam2world`` the identity and ``frame="cam"``)."""
    from llm_handover.handover import CONTAINER_CLASSES
    from llm_handover.handover import perceived_up_axis as up_axis

    if obj not in CONTAINER_CLASSES:
        return None, None
    R = cam2world[:3, :3]
    normals = getattr(objseg, "normals_cam", None)
    table = getattr(objseg, "table", None)
    handle = [pts for name, pts in part_points_cam.items() if "handle" in name.split("+") and len(pts)]
    return up_axis(
        obj, {n: g for n, g in geometries.items() if getattr(g, "frame", "world") == frame},
        points_world=transform_points(cam2world, np.asarray(objseg.points_cam)),
        normals_world=None if normals is None else np.asarray(normals) @ R.T,
        exclude_points_world=transform_points(cam2world, np.vstack(handle)) if handle else None,
        table_normal_world=None if table is None else R @ np.asarray(table.normal, float),
    )


_KINEMATICS: Any = None


def _reachability():
    """The Panda IK reachability check, built once per process (~0.8 s: PyBullet and the URDF)."""
    global _KINEMATICS
    if _KINEMATICS is None:
        from llm_handover.simulation import PandaKinematics

        _KINEMATICS = PandaKinematics()
    return _KINEMATICS.reachable


def plan_handover(sel: Any, cam2world: np.ndarray, obj: str, geometries: Mapping[str, Any], objseg: Any,
                  human_part: str, up_world: np.ndarray | None, config: PipelineConfig) -> HandoverPlan:
    """Stage 6 for the selected grasp ``sel``: the handover pose in the world frame (the paper's axis rule
    plus the task-aware constraints), checked for a Panda IK solution when configured."""
    from llm_handover.handover import handover_pose

    h_cfg = config.handover
    grasp_world: Grasp = sel.grasp.transformed(cam2world, "world")
    human_center_world = (
        geometries[human_part].center if human_part in geometries
        else transform_points(cam2world, geometry_in_frame(objseg.points_cam, "object", None).center[None])[0]
    )
    return handover_pose(
        grasp_world, human_center_world, grasp_world.center,
        h_cfg.pose, object_name=obj, part_geometries=geometries, human_part=human_part,
        robot_part=getattr(sel, "part", "") or "", constraints=h_cfg.constraints,
        reachable=_reachability() if h_cfg.check_reachability else None,
        up_world=up_world,
    )
