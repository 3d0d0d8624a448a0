"""``llm-handover eval handover``: the paper's hardware table (handover success rate) in simulation.

The paper measures the handover success rate (HSR) on 75 real handovers: 5 per object-task pair, for
the conventional easy and complex pairs and three unconventional tasks. Here every handover is executed
on a simulated Panda (:mod:`llm_handover.simulation`) and judged by the rule of
:mod:`llm_handover.simulation.hsr`; each failure gets one cause of the fixed taxonomy with its scene id.
It runs twice: with the task-aware orientation constraints (:mod:`llm_handover.handover.constraints`)
and with the paper's axis rule alone; both runs are judged by the same rule (so a mug presented upside
down fails in both).

Modes:
* ``gt`` -- ground-truth inputs: the true human/robot parts of each pair (:func:`gt_parts`: the reasoning
  benchmark's annotations), the true
  part geometry, candidate grasps from the grasping stage on the true object surface, and the rule
  "best-scoring grasp on the robot part whose hand and fingers stay 2.5 cm from the human part, whose
  grasp and pre-grasp the Panda can reach with an approach that keeps the arm off the table". It isolates handover pose + execution.
* ``pipeline`` -- the whole pipeline (:func:`llm_handover.pipeline.run_pipeline`) from the RGB-D image
  with the embedded offline default; upstream failures are attributed against the ground truth: a wrong
  human part -> task reasoning; the chosen grasp on the true human part where the pipeline did not see
  the human part, or a blocked/misoriented handover when the human part was not segmented -> part
  segmentation (on the true and the perceived human part: human part blocked); no grasp -> no diverse
  grasps.
  The handover pose is recomputed from the pipeline's perceived inputs with the Panda's reachability.
* ``auto`` (default) -- ``pipeline`` when it can run here, else ``gt``.
"""

from __future__ import annotations

import argparse
import functools
import json
import logging
import os
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from llm_handover.core.catalog import PAPER_PAIRS, ObjectTask
from llm_handover.core.progress import progress as progress_bar
from llm_handover.core.transforms import transform_points
from llm_handover.core.types import Grasp, TablePlane
from llm_handover.errors import ConfigError, HandoverError, InputError, NoFeasibleGraspError
from llm_handover.evaluation.grasps import (  # the same pointing oracle as eval grasps
    GROUNDING_HELP,
    GROUNDING_MODES,
    oracle_target_pixel,
    run_asking,
)
from llm_handover.io.jsonio import json_default

log = logging.getLogger(__name__)

KIND = "handover"
HELP = "handover success rate of simulated Panda handovers (the paper's hardware table) + failure breakdown"
NEEDS_DATA = False

def gt_parts(pair: ObjectTask) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(acceptable human parts, acceptable robot parts) of a pair, preferred first, from the reasoning
    benchmark's annotations (``reasoning/benchmark_pairs.json``, the project's single source of these
    labels); :class:`ConfigError` for a pair it does not annotate."""
    ann = _benchmark_annotations().get((pair.object, pair.task))
    if ann is None:
        raise ConfigError(
            f"no ground-truth human/robot parts for {pair.object!r} / {pair.task!r}; "
            "annotate the pair in llm_handover/reasoning/benchmark_pairs.json"
        )
    return ann


_ANNOTATIONS: dict[tuple[str, str], tuple[tuple[str, ...], tuple[str, ...]]] | None = None


def _benchmark_annotations() -> dict[tuple[str, str], tuple[tuple[str, ...], tuple[str, ...]]]:
    global _ANNOTATIONS
    if _ANNOTATIONS is None:
        from importlib import resources

        text = resources.files("llm_handover.reasoning").joinpath("benchmark_pairs.json").read_text()
        annotations = {}
        for it in json.loads(text).get("pairs", []):
            h, r = tuple(it.get("human") or ()), tuple(it.get("robot") or ())
            if h and r:
                annotations.setdefault((it["object"], it["task"]), (h, r))
        _ANNOTATIONS = annotations
    return _ANNOTATIONS


#: The three unconventional tasks of the hardware table (the paper's table has three of its four).
UNCONVENTIONAL_TASKS: tuple[tuple[str, str], ...] = (
    ("screwdriver", "hammer"),
    ("spoon", "open lid of jar"),
    ("toothbrush", "push pin into a hole"),
)


def hardware_pairs() -> list[ObjectTask]:
    """The 15 pairs of the hardware table: 6 conventional easy, 6 complex, 3 unconventional."""
    out = [p for p in PAPER_PAIRS if p.group != "unconventional"]
    out += [p for p in PAPER_PAIRS if p.group == "unconventional" and (p.object, p.task) in UNCONVENTIONAL_TASKS]
    return out


def task_text(pair: ObjectTask, meta: dict | None = None) -> str:
    """The request a person makes for ``pair``; with a cluttered scene's ``meta`` whose ``referring``
    names the target among same-class objects ("mug on the left"), the request carries that phrase."""
    ref = (meta or {}).get("referring") or {}
    noun = ref.get("noun_phrase") if ref.get("kind") else None
    return f"Hand me the {noun or pair.object}, I need to {pair.task}."


# ------------------------------------------------------------------------------------------ cases
@dataclass(frozen=True)
class Case:
    pair: ObjectTask
    scene_id: str
    load: Callable[[], Any]  # -> GeneratedScene or scene folder Path


def build_cases(pairs: Sequence[ObjectTask], per_task: int, data: Path | None, seed: int,
                every_scene: bool = False) -> list[Case]:
    """``per_task`` scenes per pair: from ``data`` (scene folders of that class, in index order, spread
    over instances), else generated in memory (instance k, resting pose k mod 3). ``every_scene``: each
    scene of ``data`` once instead, with the first of ``pairs`` of its class (a cluttered set, whose
    target classes are drawn at random)."""
    cases: list[Case] = []
    by_class: dict[str, list[Path]] = {}
    if every_scene:
        if data is None:
            raise InputError("every_scene needs a dataset (--data DIR)")
        from llm_handover.io.scene import dataset_scene_dirs

        first = {}
        for p in pairs:
            first.setdefault(p.object, p)
        for d in dataset_scene_dirs(data):
            meta_p = d / "meta.json"
            cls = json.loads(meta_p.read_text()).get("object") if meta_p.exists() else None
            if cls in first:
                cases.append(Case(first[cls], d.name, (lambda d=d: d)))
        return cases
    if data is not None:
        from llm_handover.io.scene import dataset_scene_dirs

        for d in dataset_scene_dirs(data):
            meta_p = d / "meta.json"
            if not meta_p.exists():
                continue
            cls = json.loads(meta_p.read_text()).get("object")
            by_class.setdefault(cls, []).append(d)
    for pair in pairs:
        if data is not None:
            dirs = by_class.get(pair.object, [])
            if not dirs:
                raise InputError(
                    f"dataset {data} has no scene of class {pair.object!r}; generate it with "
                    f"`llm-handover dataset generate --classes {pair.object.replace(' ', '_')}` or drop the pair"
                )
            step = max(1, len(dirs) // per_task)
            chosen = [dirs[(k * step + k) % len(dirs)] for k in range(per_task)]
            for d in chosen:
                cases.append(Case(pair, d.name, (lambda d=d: d)))
        else:
            from llm_handover.datasets.generator import make_scene, scene_id

            for k in range(per_task):
                sid = scene_id(pair.object, k, k % 3)
                cases.append(Case(pair, sid, (lambda o=pair.object, k=k: make_scene(o, instance=k, pose=k % 3, seed=seed))))
    return cases


# ------------------------------------------------------------------------------------------ GT inputs
def _sample_parts_world(sim_obj: Any, n_per_part: int = 700, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    import trimesh

    pts, nrm, lab = [], [], []
    names = list(sim_obj.part_meshes)
    R = sim_obj.object2world[:3, :3]
    for i, n in enumerate(names):
        m = sim_obj.part_meshes[n]
        p, f = trimesh.sample.sample_surface(m, n_per_part, seed=seed + i)
        pts.append(transform_points(sim_obj.object2world, np.asarray(p)))
        nrm.append(np.asarray(m.face_normals)[f] @ R.T)
        lab.append(np.full(len(p), i))
    return np.vstack(pts), np.vstack(nrm), np.concatenate(lab), names


def gt_human_region_world(sim_obj: Any, object_name: str, human: str) -> np.ndarray | None:
    """World points of the region of the true human part the person needs (issue 6's rule, the grasp
    metric's :func:`~llm_handover.evaluation.grasp_metric.split_human_region`: a stapler's upper arm ->
    its front half), or None when the whole part is the human part (no region rule applies)."""
    from llm_handover.evaluation.grasp_metric import HUMAN_REGIONS, split_human_region
    from llm_handover.simulation.execute import part_points_object

    if (object_name, human) not in HUMAN_REGIONS or human not in sim_obj.part_meshes:
        return None
    pts_obj = part_points_object(sim_obj, human)
    region = split_human_region(object_name, human, {human: pts_obj}, np.eye(4))[human]
    return transform_points(sim_obj.object2world, region)


def _region_kwargs(sim_obj: Any, object_name: str, human: str) -> tuple[str, dict]:
    """(human part label, extra simulate_handover kwargs) judging clearance/facing on the human region."""
    region = gt_human_region_world(sim_obj, object_name, human)
    if region is None:
        return human, {}
    label = f"{human} (region)"
    return label, {"part_points_world": {label: region}}


def gt_grasp(sim_obj: Any, human: str, robot: str, kin: Any, seed: int = 0, min_clear_m: float = 0.025,
             approach_m: float = 0.10, human_points_world: np.ndarray | None = None,
             stats: dict | None = None) -> Grasp:
    """The GT-mode grasp rule: among the grasping stage's candidates on the true object surface, those
    not on the human part whose hand and fingers (box model) stay ``min_clear_m`` from it; grasps on the
    robot part first, then by score; the first whose grasp and pre-grasp the Panda can reach. Without
    such a grasp, the reachable grasp off the human part with the most clearance (it will likely fail as
    "human part blocked"). Raises :class:`NoFeasibleGraspError` when no grasp avoids the human part.
    ``human_points_world``: the human region when the person needs only part of the human part (the
    grasp must avoid the region; the rest of the part counts as another part). ``stats``: filled with
    ``best_clearance_m``, the largest hand clearance from the human part of any candidate off it (after
    sliding), whether reachable or not -- what the Panda hand can achieve on this object at all."""
    from scipy.spatial import cKDTree

    from llm_handover import grasping
    from llm_handover.grasping.refine import RefineConfig, slide_clear
    from llm_handover.simulation.execute import gripper_clearance_at

    P, N, L, names = _sample_parts_world(sim_obj, seed=seed)
    table = TablePlane(np.array([0.0, 0.0, 1.0]), 0.0, "world")
    # the true surface is complete and its mesh normals point outward: no viewpoint (the generator would
    # otherwise flip every normal toward the world origin, i.e. into the object, and approach from inside)
    gs = grasping.generate_grasps(P, N, table, frame="world", seed=seed, n_samples=96, viewpoint=None)
    tree = cKDTree(P)
    human_names = [h for h in human.split("+") if h in names]
    human_mask = np.isin(L, [names.index(h) for h in human_names])
    human_pts = P[human_mask]
    if human_points_world is not None and len(human_points_world):
        human_pts = np.asarray(human_points_world, float)
        near_region = cKDTree(human_pts).query(P)[0] < 0.004
        human_mask = human_mask & near_region
    ri = names.index(robot) if robot in names else -1
    ranked, fallback, clears = [], [], []
    for g in gs.grasps:
        _, idx = tree.query(g.center)
        if human_mask[idx]:
            continue
        clear = gripper_clearance_at(human_pts, g.pose, g.width) if len(human_pts) else 1.0
        if clear < min_clear_m and len(human_pts):  # slide it within its contacts away from the part
            g = slide_clear(g, P, human_pts, RefineConfig(target_clear_m=min_clear_m), table=table).grasp
            clear = gripper_clearance_at(human_pts, g.pose, g.width)
        clears.append(clear)
        if clear >= min_clear_m:
            ranked.append(((L[idx] != ri, -g.score), g))
        else:
            fallback.append(((-clear,), g))
    ranked.sort(key=lambda t: t[0])
    fallback.sort(key=lambda t: t[0])
    if stats is not None:
        stats["best_clearance_m"] = float(max(clears)) if clears else 0.0  # none: every candidate on the part
        stats["n_clear"] = len(ranked)

    def reachable(g: Grasp) -> bool:
        pre = np.array(g.pose, float)
        pre[:3, 3] -= pre[:3, 2] * approach_m
        ok = kin.reachable(np.asarray(g.pose)) and kin.reachable(pre)
        if ok and hasattr(kin, "approach_clear"):  # the arm's links stay off the table on the way in
            ok = kin.approach_clear(np.asarray(g.pose), g.width)
        return ok

    for _, g in ranked[:8] + fallback[:4]:
        if reachable(g):
            return g
    raise NoFeasibleGraspError(
        f"no reachable grasp off the {human!r} among {len(gs.grasps)} candidates "
        f"({len(ranked)} clear of it by {min_clear_m * 100:.1f} cm)", reason="no_grasp_off_human_part",
    )


def up_axis_object(object_name: str) -> np.ndarray:
    """Containers' up axis in the dataset's object frame (canonical pose: opening up, +z)."""
    return np.array([0.0, 0.0, 1.0])


# ------------------------------------------------------------------------------------------ one handover
@dataclass
class Record:
    scene_id: str
    object: str
    task: str
    group: str
    constraints: bool
    success: bool
    cause: str | None
    detail: str = ""
    held_s: float = 0.0
    clearance_m: float | None = None
    facing_angle_deg: float | None = None
    checks: list = field(default_factory=list)
    sim_wall_s: float = 0.0
    human_part: str = ""
    robot_part: str = ""
    #: pipeline mode: re-selections after a failed pre-execution motion check, and the first choice
    fallbacks: int = 0
    first_choice: dict = field(default_factory=dict)
    #: GT mode: the largest hand clearance any candidate off the human part achieves on this object
    best_clearance_m: float | None = None
    #: the handover solver found a reachable pose meeting every constraint (and facing) for this grasp
    plan_feasible: bool | None = None
    #: cluttered scenes (meta.json "instances"): objects on the table, the target's visible share, the
    #: IoU of the pipeline's target mask with the true target's (None: no target mask / no run), how the
    #: target was chosen, and the largest move of another object in the simulation
    n_objects: int = 1
    target_visible_fraction: float | None = None
    #: a same-class twin is visible and the request has no referring phrase: AmbiguousTargetError is right
    ambiguity_is_right: bool = False
    target_iou: float | None = None
    grounding: str = ""
    neighbour_shift_m: float | None = None
    #: the first phase (approach, close, lift, carry, hold) at whose end a neighbour was past the limits
    neighbour_disturbed_in: str | None = None
    #: per phase, what touched a neighbour (``hand``, ``arm``, ``object``)
    neighbour_touched_by: dict = field(default_factory=dict)
    carry_check: str = ""
    neighbours_not_at_rest: int = 0  # fell off the table while settling: not measured
    #: ``grounding="ask"``: grounding answered that two objects are equally likely and the person pointed
    asked: bool = False


def _plan_for(grasp_world: Grasp, sim_obj: Any, part_centers_world: dict, human: str, robot: str,
              cls: str, constraints_on: bool, cfg: Any, kin: Any, up_world: Any = None) -> Any:
    """The constrained handover plan: on the true up axis with ``sim_obj`` (GT mode), else on
    ``up_world`` (the one the pipeline planned with; +z when it has none: not a container)."""
    from llm_handover.handover.constraints import (
        DEFAULT_CONSTRAINTS,
        HandoverContext,
        constrained_handover_pose,
    )

    if sim_obj is not None:  # ground truth
        up_world = sim_obj.object2world[:3, :3] @ up_axis_object(cls)
    elif up_world is None:
        up_world = np.array([0.0, 0.0, 1.0])
    ctx = HandoverContext(
        object_name=cls, grasp2world=np.asarray(grasp_world.pose), part_centers_world=part_centers_world,
        human_part=human, location_world=cfg.handover_location(), receive_world=cfg.receive_point(),
        robot_base_world=np.asarray(cfg.robot_base_xyz, float), up_world=up_world,
    )
    return constrained_handover_pose(grasp_world, ctx, DEFAULT_CONSTRAINTS if constraints_on else (),
                                     reachable=kin.reachable, robot_part=robot)


def _sim_checks(cls: str, human: str) -> dict[str, Any]:
    from llm_handover.handover.constraints import CONTAINER_CLASSES, SHARP_PARTS

    return {
        "upright_axis_object": up_axis_object(cls) if cls in CONTAINER_CLASSES else None,
        "sharp_parts": tuple(p for p in SHARP_PARTS.get(cls, ()) if p not in human.split("+")),
    }


def run_gt_case(case: Case, loaded: Any, constraints_on: bool, cfg: Any, kin: Any, seed: int,
                record_dir: Path | None = None) -> Record:
    from llm_handover.simulation import settled_object, simulate_handover

    pair = case.pair
    humans, robots = gt_parts(pair)
    human, robot = humans[0], robots[0]
    rec = Record(case.scene_id, pair.object, pair.task, pair.group, constraints_on, False, None,
                 human_part=human, robot_part=robot)
    # the true object where it rests in the simulated cell (a few dataset poses tip or roll on the hull
    # body); GT mode knows the object, so it plans on that pose
    sim_obj = settled_object(loaded, cfg)
    stats: dict = {}
    try:
        region = gt_human_region_world(sim_obj, pair.object, human)
        grasp = gt_grasp(sim_obj, human, robot, kin, seed=seed, human_points_world=region, stats=stats)
    except NoFeasibleGraspError as e:
        rec.cause, rec.detail = "no_diverse_grasps", str(e)
        rec.best_clearance_m = stats.get("best_clearance_m", 0.0)
        return rec
    rec.best_clearance_m = stats.get("best_clearance_m")
    # part centres from surface samples (vertex means are biased by mesh density)
    P, _, L, names = _sample_parts_world(sim_obj, n_per_part=300, seed=seed)
    centers = {n: P[L == i].mean(axis=0) for i, n in enumerate(names)}
    if region is not None:  # the handover faces the region the person takes
        centers[human] = region.mean(axis=0)
    ch = _plan_for(grasp, sim_obj, centers, human, robot, pair.object, constraints_on, cfg, kin)
    rec.plan_feasible = bool(ch.feasible)
    judged, extra = _region_kwargs(sim_obj, pair.object, human)
    res = simulate_handover(
        sim_obj, grasp, ch.plan, judged, config=cfg, robot_part=robot,
        record=None if record_dir is None else record_dir / f"{case.scene_id}_{pair.task.replace(' ', '_')}",
        **_sim_checks(pair.object, human), **extra,
    )
    _fill(rec, res)
    return rec


def _fill(rec: Record, res: Any) -> None:
    rec.success = bool(res.success)
    rec.cause = res.failure_cause
    rec.detail = res.message
    rec.held_s = float(res.held_s)
    rec.clearance_m = None if not np.isfinite(res.clearance_m) else float(res.clearance_m)
    rec.facing_angle_deg = None if not np.isfinite(res.facing_angle_deg) else float(res.facing_angle_deg)
    rec.checks = [c.to_dict() for c in res.constraints]
    rec.sim_wall_s = float(res.wall_time_s)
    if getattr(res, "n_neighbours", 0):
        rec.neighbour_shift_m = float(res.neighbour_shift_m)
        rec.neighbour_disturbed_in = getattr(res, "neighbour_disturbed_in", None)
        rec.neighbour_touched_by = {k: list(v) for k, v in getattr(res, "neighbour_touched_by", {}).items()}
        rec.carry_check = getattr(res, "carry_check", "")
        rec.neighbours_not_at_rest = int(getattr(res, "neighbours_not_at_rest", 0))


_PIPELINE_CACHE: dict[tuple, Any] = {}
#: the cache keys whose run asked the person to point (``grounding="ask"``)
_ASKED: set[tuple] = set()
#: a cluttered scene's target counts as the right object when the pipeline's mask overlaps the true
#: target's by at least this IoU (below it the grasp is planned on another object)
WRONG_OBJECT_IOU = 0.3


def _clutter_record(rec: Record, scene: Any) -> None:
    """A cluttered scene's object count and the target's visible share into ``rec``."""
    instances = (scene.meta or {}).get("instances") or []
    rec.n_objects = max(len(instances), 1)
    if instances:
        rec.target_visible_fraction = float(instances[0].get("visible_fraction", 1.0))
    ref = (scene.meta or {}).get("referring")
    rec.ambiguity_is_right = bool(ref) and not ref.get("kind")


def _upstream_failure(rec: Record, e: Exception) -> None:
    """The cause of a pipeline run that raised: reasoning, grounding (a cluttered scene's target not
    found or ambiguous), segmentation, else a motion failure."""
    from llm_handover.errors import (
        AmbiguousTargetError,
        ObjectNotFoundError,
        PerceptionError,
        ReasoningError,
        TargetCoveredError,
    )

    rec.cause = "task_reasoning" if isinstance(e, ReasoningError) else (
        "object_grounding" if rec.n_objects > 1 and isinstance(e, (AmbiguousTargetError, ObjectNotFoundError))
        else "part_segmentation" if isinstance(e, PerceptionError)
        else "target_covered" if isinstance(e, TargetCoveredError) else "motion_failure")
    rec.detail = f"{type(e).__name__}: {e}"
    if rec.cause == "object_grounding":
        rec.grounding, rec.target_iou = type(e).__name__, 0.0


def _wrong_object(rec: Record, scene: Any, r: Any, object_name: str) -> bool:
    """Record how the target was grounded; True (cause ``object_grounding``) when, on a cluttered scene,
    the pipeline's target mask misses the true target (IoU < :data:`WRONG_OBJECT_IOU`)."""
    gr = r.grounding.to_dict() if getattr(r, "grounding", None) is not None else {}
    rec.grounding = str(gr.get("method", ""))
    if scene.object_mask is None or rec.n_objects <= 1:
        return False
    gt_m, m = scene.object_mask.data, r.object_mask.data
    rec.target_iou = round(float((gt_m & m).sum() / max((gt_m | m).sum(), 1)), 4)
    if rec.target_iou >= WRONG_OBJECT_IOU:
        return False
    rec.cause = "object_grounding"
    rec.detail = (f"the pipeline took another object for the {object_name} (target mask IoU "
                  f"{rec.target_iou:.2f}; {gr.get('reason', '')})")
    return True


def _cached_pipeline_run(case: Case, scene: Any, rec: Record, constraints_on: bool, seed: int,
                         parts_backend: str | None, grounding: str) -> Any:
    """The pipeline's result on ``case`` (or the HandoverError it raised, re-raised), computed once for
    the with/without-constraints runs. ``grounding``: ``pointed`` gives the true target's pixel; ``ask``
    gives it only after an AmbiguousTargetError (the person points; ``rec.asked``)."""
    from llm_handover.pipeline import PipelineConfig, run_pipeline

    pair = case.pair
    key = (case.scene_id, pair.task, seed, parts_backend, grounding)
    mask = scene.object_mask.data if rec.n_objects > 1 and scene.object_mask is not None else None
    pointed = {"target_pixel": oracle_target_pixel(mask)} if grounding == "pointed" and mask is not None else {}
    if key not in _PIPELINE_CACHE:
        _PIPELINE_CACHE.clear()
        _ASKED.clear()
        cfg_run = PipelineConfig(seed=seed, constraints=constraints_on, write_artifacts=False,
                                 **({"parts_backend": parts_backend} if parts_backend else {}), **pointed)
        try:
            _PIPELINE_CACHE[key] = run_asking(lambda c: run_pipeline(scene, task_text(pair, scene.meta), pair.object, c),
                                              cfg_run, grounding, mask, on_ask=lambda: _ASKED.add(key))
        except HandoverError as e:
            _PIPELINE_CACHE[key] = e
    rec.asked = key in _ASKED
    r = _PIPELINE_CACHE[key]
    if isinstance(r, HandoverError):
        raise r
    return r


def run_pipeline_case(case: Case, loaded: Any, constraints_on: bool, cfg: Any, kin: Any, seed: int,
                      record_dir: Path | None = None, max_fallbacks: int | None = None,
                      parts_backend: str | None = None, grounding: str = "pipeline") -> Record:
    """Whole pipeline from the image; upstream failures attributed against the ground truth."""
    from scipy.spatial import cKDTree

    from llm_handover.pipeline import execute_with_reselection, reselection_reason
    from llm_handover.simulation import as_sim_object, simulate_handover

    pair = case.pair
    gt_humans, gt_robots = gt_parts(pair)
    rec = Record(case.scene_id, pair.object, pair.task, pair.group, constraints_on, False, None)
    scene = loaded.scene if hasattr(loaded, "scene") else __import__("llm_handover.io.scene", fromlist=["x"]).load_scene(loaded)
    sim_obj = as_sim_object(loaded)
    _clutter_record(rec, scene)
    try:
        r = _cached_pipeline_run(case, scene, rec, constraints_on, seed, parts_backend, grounding)
    except NoFeasibleGraspError as e:
        rec.cause, rec.detail = "no_diverse_grasps", str(e)
        return rec
    except HandoverError as e:
        _upstream_failure(rec, e)
        return rec
    if _wrong_object(rec, scene, r, pair.object):
        return rec
    human = r.human_part or r.reasoning.human_grasp_part
    rec.human_part, rec.robot_part = r.reasoning.human_grasp_part, r.reasoning.robot_grasp_part
    said = r.reasoning.human_grasp_part.split("+")
    matched = [h for h in gt_humans if h in said]
    if not matched:
        rec.cause = "task_reasoning"
        rec.detail = f"human part {r.reasoning.human_grasp_part!r}, expected one of {list(gt_humans)}"
        return rec
    gt_human = matched[0]
    gt_robot = next((p for p in gt_robots if p != gt_human), gt_robots[0])
    cam2world = np.asarray(scene.frame.cam2world)
    P, _, L, names = _sample_parts_world(sim_obj, n_per_part=300, seed=seed)
    tree = cKDTree(P)
    judged, extra = _region_kwargs(sim_obj, pair.object, gt_human)
    region_world = next(iter(extra["part_points_world"].values())) if extra else None
    rest_world = None
    if region_world is not None and gt_human in names:
        H = P[L == names.index(gt_human)]
        rest_world = H[cKDTree(region_world).query(H)[0] > 0.004]
    # the handover stage's inputs as the pipeline has them (perceived world-frame part centres; a human
    # part that was not segmented falls back to the object centre, as in the pipeline), plus reachability
    centers = {n: np.asarray(g.center) for n, g in r.geometries.items() if n != "object" and g.frame == "world"}
    seen = any(h in centers for h in human.split("+"))
    # a part placed from its layout (a hypothesis) still counts as not segmented
    human_missing = not seen or r.hidden_part is not None
    if not seen:
        obj_g = r.geometries.get("object")
        centers[human] = np.asarray(obj_g.center) if obj_g is not None else \
            r.grasp.transformed(cam2world, "world").center

    def attempt(grasp_cam: Grasp, lift_path_world: np.ndarray | None = None) -> tuple[Any, str | None, str]:
        """(simulation result or None, upstream cause, detail) of one chosen grasp (and its planned lift)."""
        grasp_world = grasp_cam.transformed(cam2world, "world")
        _, idx = tree.query(grasp_world.center)
        on_human = names[L[idx]] in gt_human.split("+")
        if on_human and rest_world is not None and len(rest_world):
            # a region rule: the rest of the lever counts as another part (as in GT mode and the grasp metric)
            d_region = float(np.min(np.linalg.norm(region_world - grasp_world.center, axis=1)))
            on_human = d_region <= float(np.min(np.linalg.norm(rest_world - grasp_world.center, axis=1)))
        if on_human:
            # perceived there as the human part too: the pipeline chose it knowingly (blocked), else the
            # segmentation put another part where the human part is
            cause = on_true_human_part_cause(grasp_cam.center, r.part_points_cam, human)
            seen_as_human = cause == "human_part_blocked"
            return None, cause, (f"the chosen grasp lies on the true {gt_human!r}"
                                 + (" and on the perceived one" if seen_as_human else "")
                                 + f" (perceived parts: {sorted(r.geometries)})")
        up = r.up_axis_world  # the pipeline's perceived up axis (containers)
        ch = _plan_for(grasp_world, None, centers, human, r.reasoning.robot_grasp_part, pair.object,
                       constraints_on, cfg, kin, up_world=None if up is None else np.asarray(up, float))
        res = simulate_handover(
            sim_obj, grasp_world, ch.plan, judged, config=cfg, robot_part=gt_robot,
            record=None if record_dir is None else record_dir / f"{case.scene_id}_{pair.task.replace(' ', '_')}",
            **_sim_checks(pair.object, gt_human), **extra, lift_path_world=lift_path_world,
        )
        return res, None, ""

    # the pre-execution motion check failed (the approach collides with geometry the camera did not see,
    # or no IK): like a real system with a motion planner, try the selector's next-best candidate
    executed, (res, upstream, detail), rejected = execute_with_reselection(
        r, lambda rr: attempt(rr.grasp, rr.lift_path_world()),
        lambda o: None if o[0] is None else reselection_reason(o[0].failure_cause, o[0].retryable, o[0].message),
        max_reselections=MAX_FALLBACKS if max_fallbacks is None else max_fallbacks, replan=False,
    )
    rec.fallbacks = len(rejected)
    rec.first_choice = dict(rejected[0]) if rejected else {}
    if upstream is not None:
        rec.cause, rec.detail = upstream, detail
        return rec
    _fill(rec, res)
    if rec.fallbacks:
        rec.detail = (f"candidate {executed.selection.index} after {rec.fallbacks} re-selection(s) (first choice "
                      f"{rejected[0]['index']}: {rejected[0]['motion_failure'][:120]}); {rec.detail}")
    if not rec.success and human_missing and rec.cause in ("human_part_blocked", "orientation"):
        rec.detail = f"human part {human!r} was not segmented; {rec.detail}"
        rec.cause = "part_segmentation"
    return rec


def on_true_human_part_cause(grasp_center: np.ndarray, part_points: dict, human: str) -> str:
    """The cause of a pipeline grasp that lies on the true human part: "human_part_blocked" when the
    pipeline saw it there too (the grasp's nearest perceived part is the human part: it chose it
    knowingly), else "part_segmentation" (another part was perceived where the human part is)."""
    from scipy.spatial import cKDTree

    c = np.asarray(grasp_center, float)
    near = {n: float(cKDTree(np.asarray(v, float)).query(c)[0]) for n, v in part_points.items() if len(v)}
    return "human_part_blocked" if near and min(near, key=near.get) == human else "part_segmentation"


#: how many times pipeline mode re-selects after a failed pre-execution motion check (None: until the
#: candidates run out, as a planner-driven system would)
MAX_FALLBACKS: int | None = None


def pipeline_available() -> bool:
    try:
        from llm_handover.handover import handover_pose  # noqa: F401
        from llm_handover.pipeline import run_pipeline  # noqa: F401
        from llm_handover.selection import select_grasp  # noqa: F401
    except ImportError:
        return False
    return True


# ------------------------------------------------------------------------------------------ driver
def evaluate(
    mode: str = "auto",
    per_task: int = 5,
    data: Path | None = None,
    constraints: Sequence[bool] = (True, False),
    seed: int = 0,
    sim_config: Any = None,
    record_dir: Path | None = None,
    pairs: Sequence[ObjectTask] | None = None,
    progress: Callable[[str], None] | None = None,
    every_scene: bool = False,
    rerun_dir: Path | None = None,
    parts_backend: str | None = None,
    grounding: str = "pipeline",
) -> dict[str, Any]:
    """Run the handover evaluation; returns the JSON-able report (see :func:`markdown_report`).
    ``rerun_dir``: a Rerun recording (:mod:`llm_handover.viz.rerun_log`) of every failed pipeline case.
    ``parts_backend``: the pipeline mode's part segmenter (None: the pipeline's default). ``grounding``:
    how a cluttered scene's target is found, ``pipeline`` or the ``pointed`` oracle (evaluation.grasps)."""
    from llm_handover.simulation import PandaKinematics, SimulationConfig

    if mode == "auto":
        mode = "pipeline" if pipeline_available() else "gt"
    if mode not in ("gt", "pipeline"):
        raise ConfigError(f"unknown handover eval mode {mode!r}; use gt, pipeline or auto")
    cfg = sim_config or SimulationConfig()
    pairs = list(pairs or hardware_pairs())
    cases = build_cases(pairs, per_task, data, seed, **({"every_scene": True} if every_scene else {}))
    if grounding not in GROUNDING_MODES:
        raise ConfigError(f"unknown grounding {grounding!r}; use one of {list(GROUNDING_MODES)}")
    runner = run_gt_case if mode == "gt" else functools.partial(run_pipeline_case, parts_backend=parts_backend,
                                                                   grounding=grounding)
    records: list[Record] = []
    t0 = time.perf_counter()
    with PandaKinematics(cfg) as kin:
        for i, case in enumerate(progress_bar(cases, total=len(cases), desc="eval handover", unit="case")):
            loaded = case.load()
            for on in constraints:
                try:
                    rec = runner(case, loaded, on, cfg, kin, seed, record_dir)
                except HandoverError as e:  # a failure of the case itself, kept as motion failure with its message
                    log.warning("%s: %s", case.scene_id, e)
                    rec = Record(case.scene_id, case.pair.object, case.pair.task, case.pair.group, on, False,
                                 "motion_failure", detail=f"{type(e).__name__}: {e}")
                records.append(rec)
                if rerun_dir is not None and not rec.success:
                    _failure_recording(rerun_dir, case, loaded, on, seed)
                if progress:
                    progress(f"[{i + 1}/{len(cases)}] {case.scene_id} {case.pair.task!r} constraints={'on' if on else 'off'}: "
                             f"{'ok' if rec.success else rec.cause}")
    rep = build_report(records, mode, per_task, cfg, time.perf_counter() - t0)
    if rep.get("clutter"):
        rep["clutter"]["grounding"] = grounding
    return rep


def _failure_recording(rerun_dir: Path, case: Any, loaded: Any, constraints_on: bool, seed: int) -> None:
    """Write the failed case's pipeline run as ``<rerun_dir>/<scene>_<task>_<constraints>.rrd`` (pipeline
    mode; a case that failed before the pipeline produced a result has nothing to show)."""
    from llm_handover.pipeline import PipelineResult
    from llm_handover.viz.rerun_log import write_rerun

    r = next((v for k, v in _PIPELINE_CACHE.items() if k[:3] == (case.scene_id, case.pair.task, seed)), None)
    if not isinstance(r, PipelineResult):
        return
    scene = loaded.scene if hasattr(loaded, "scene") else __import__("llm_handover.io.scene", fromlist=["x"]).load_scene(loaded)
    name = f"{case.scene_id}_{case.pair.task.replace(' ', '_')}_{'constraints' if constraints_on else 'paper_rule'}.rrd"
    write_rerun(r, scene, Path(rerun_dir) / name)


def build_report(records: list[Record], mode: str, per_task: int, cfg: Any, wall_s: float) -> dict[str, Any]:
    from llm_handover.simulation.hsr import FAILURE_CAUSES

    def rate(rs: list[Record]) -> float | None:
        return None if not rs else sum(r.success for r in rs) / len(rs)

    settings = sorted({r.constraints for r in records}, reverse=True)
    rows = []
    pairs = list(dict.fromkeys((r.group, r.object, r.task) for r in records))
    for g, o, t in pairs:
        row = {"group": g, "object": o, "task": t}
        for on in settings:
            rs = [r for r in records if (r.group, r.object, r.task, r.constraints) == (g, o, t, on)]
            row["hsr_constraints" if on else "hsr_paper_rule"] = rate(rs)
            row["n"] = len(rs)
        rows.append(row)
    groups = {}
    for g in dict.fromkeys(r.group for r in records):
        groups[g] = {("constraints" if on else "paper_rule"): rate([r for r in records if r.group == g and r.constraints == on])
                     for on in settings}
    overall = {("constraints" if on else "paper_rule"): rate([r for r in records if r.constraints == on]) for on in settings}
    breakdown = {}
    for on in settings:
        fails = [r for r in records if r.constraints == on and not r.success]
        breakdown["constraints" if on else "paper_rule"] = {c: sum(r.cause == c for r in fails) for c in FAILURE_CAUSES}
    admits = rule_admits(records, cfg)
    clutter = None
    cl = [r for r in records if r.n_objects > 1]
    if cl:
        vis = [r for r in cl if (r.target_visible_fraction or 0) >= 0.5]
        ran = [r for r in cl if r.neighbour_shift_m is not None]
        clutter = {
            "n": len(cl), "n_target_visible": len(vis),
            "target_found": sum(r.target_iou is not None and r.target_iou >= WRONG_OBJECT_IOU for r in vis),
            "right_object_rate": (sum(r.target_iou is not None and r.target_iou >= WRONG_OBJECT_IOU for r in vis)
                                  / len(vis)) if vis else None,
            "grounding_errors": {k: sum(r.grounding == k for r in cl) for k in ("AmbiguousTargetError", "ObjectNotFoundError")},
            # the right object, or AmbiguousTargetError where two of the class stand and the request names no one
            "right_or_correctly_ambiguous": sum((r.target_iou is not None and r.target_iou >= WRONG_OBJECT_IOU)
                                                or (r.ambiguity_is_right and r.grounding == "AmbiguousTargetError")
                                                for r in vis),
            # grounding="ask": the runs where the person pointed after an AmbiguousTargetError, and the right
            # object found by name alone (without pointing)
            "asked": sum(r.asked for r in cl),
            "right_by_name": sum(r.target_iou is not None and r.target_iou >= WRONG_OBJECT_IOU and not r.asked for r in vis),
            "n_simulated_with_neighbours": len(ran),
            "neighbour_disturbed": sum(r.cause == "neighbour_disturbed" for r in cl),
            "no_neighbour_collision_rate": (sum(r.cause != "neighbour_disturbed" for r in ran) / len(ran)) if ran else None,
            # refused before execution because another object lies on the target (counted as collisions
            # in the strict rate: executing them would have carried that object along)
            "target_covered": sum(r.cause == "target_covered" for r in cl),
            "no_neighbour_collision_rate_strict": (
                sum(r.cause != "neighbour_disturbed" for r in ran)
                / (len(ran) + sum(r.cause == "target_covered" for r in cl))) if ran else None,
            "disturbed_in": dict(Counter(r.neighbour_disturbed_in for r in cl if r.cause == "neighbour_disturbed")),
            "carry_lifted_higher": sum(r.carry_check.startswith("lifted") for r in ran),
        }
    return {
        "kind": KIND,
        "mode": mode,
        "per_task": per_task,
        "rule_admits": admits,
        "clutter": clutter,
        "n_handovers": {("constraints" if on else "paper_rule"): sum(r.constraints == on for r in records) for on in settings},
        "overall_hsr": overall,
        "groups": groups,
        "rows": rows,
        "failure_breakdown": breakdown,
        "failures": [asdict(r) for r in records if not r.success],
        "records": [asdict(r) for r in records],
        "sim_wall_s_median": float(np.median([r.sim_wall_s for r in records if r.sim_wall_s > 0])) if any(
            r.sim_wall_s > 0 for r in records) else None,
        "wall_s": round(wall_s, 1),
        "load": list(os.getloadavg()),
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()
                   if k != "class_density"},
    }


def rule_admits(records: list[Record], cfg: Any) -> dict[str, Any] | None:
    """GT mode, constraints on: which handovers the success rule admits at all with this hand and these
    constraints -- some candidate off the human part keeps the hand ``clearance_min_m`` from it
    (``best_clearance_m``) and the handover solver found a reachable pose meeting every constraint for
    the executed grasp (``plan_feasible``) -- and the HSR among those. None without GT records."""
    rs = [r for r in records if r.constraints and r.best_clearance_m is not None]
    if not rs:
        return None
    lim = float(getattr(cfg, "clearance_min_m", 0.02))
    out_clear = [r for r in rs if r.best_clearance_m < lim]
    out_plan = [r for r in rs if r.best_clearance_m >= lim and r.plan_feasible is False]
    adm = [r for r in rs if r.best_clearance_m >= lim and r.plan_feasible is not False]
    return {
        "n": len(rs),
        "n_admitted": len(adm),
        "hsr_admitted": (sum(r.success for r in adm) / len(adm)) if adm else None,
        "ceiling_hsr": len(adm) / len(rs),
        "no_grasp_clear": [{"scene_id": r.scene_id, "task": r.task, "best_clearance_m": round(r.best_clearance_m, 4)}
                           for r in out_clear],
        "constraints_unsatisfiable": [{"scene_id": r.scene_id, "task": r.task} for r in out_plan],
    }


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.0f}%"


def markdown_report(rep: dict[str, Any]) -> str:
    keys = [k for k in ("constraints", "paper_rule") if k in rep["overall_hsr"]]
    head = {"constraints": "HSR (task-aware constraints)", "paper_rule": "HSR (paper axis rule only)"}
    lines = [
        f"# Handover success rate (simulated Panda, mode `{rep['mode']}`)",
        "",
        f"{rep['per_task']} handovers per object-task pair; success = held 2 s at the handover pose, human part "
        ">= 2 cm clear of the gripper and facing the human (<= 45 deg), upright within 15 deg (mug, pan) and "
        "sharp parts pointing away (>= 90 deg). Both settings are judged by the same rule.",
        "",
        "| group | object | task | " + " | ".join(head[k] for k in keys) + " |",
        "|---|---|---|" + "---|" * len(keys),
    ]
    for row in rep["rows"]:
        vals = [_pct(row.get("hsr_constraints" if k == "constraints" else "hsr_paper_rule")) for k in keys]
        lines.append(f"| {row['group']} | {row['object']} | {row['task']} | " + " | ".join(vals) + " |")
    for g, v in rep["groups"].items():
        lines.append(f"| **{g}** | | | " + " | ".join(f"**{_pct(v.get(k))}**" for k in keys) + " |")
    lines.append("| **all** | | | " + " | ".join(f"**{_pct(rep['overall_hsr'].get(k))}** "
                                                 f"(n={rep['n_handovers'][k]})" for k in keys) + " |")
    lines += ["", "## Failure breakdown", "", "| cause | " + " | ".join(head[k] for k in keys) + " |",
              "|---|" + "---|" * len(keys)]
    causes = list(next(iter(rep["failure_breakdown"].values())))
    for c in causes:
        lines.append(f"| {c} | " + " | ".join(str(rep["failure_breakdown"][k][c]) for k in keys) + " |")
    cl = rep.get("clutter")
    if cl:
        lines += ["", "## Several objects on the table", "",
                  f"{cl['n']} handovers on cluttered scenes (grounding: {cl.get('grounding', 'pipeline')}); target visible (>= 50 % of it) in {cl['n_target_visible']}: "
                  f"right object chosen (target mask IoU >= {WRONG_OBJECT_IOU}) in {cl['target_found']} "
                  f"({_pct(cl['right_object_rate'])}); right or correctly ambiguous (two of the class, no referring "
                  f"phrase: AmbiguousTargetError) in {cl.get('right_or_correctly_ambiguous', cl['target_found'])}; "
                  f"grounding errors {cl['grounding_errors']}; "
                  + (f"asked to point (two equally likely) in {cl['asked']}, right by name alone in {cl['right_by_name']}; "
                     if cl.get("grounding") == "ask" else "")
                  + "a neighbour knocked "
                  f"over or dragged along in {cl['neighbour_disturbed']} of {cl['n_simulated_with_neighbours']} simulated "
                  f"handovers (no neighbour collision {_pct(cl['no_neighbour_collision_rate'])}; by phase "
                  f"{cl.get('disturbed_in', {})}); refused because another object lies on the target: "
                  f"{cl.get('target_covered', 0)} (counted as collisions: {_pct(cl.get('no_neighbour_collision_rate_strict'))}); "
                  f"carries lifted higher to clear a neighbour: {cl.get('carry_lifted_higher', 0)}."]
    adm = rep.get("rule_admits")
    if adm:
        lines += ["", "## What the rule admits (ground truth, constraints on)", "",
                  f"{adm['n_admitted']} of {adm['n']} handovers are possible at all: some grasp off the human part "
                  "keeps the Panda hand >= 2 cm from it and the handover solver finds a reachable pose meeting every "
                  f"constraint (ceiling {_pct(adm['ceiling_hsr'])}); HSR among them {_pct(adm['hsr_admitted'])}."]
        for r in adm["no_grasp_clear"]:
            lines.append(f"- {r['scene_id']} / {r['task']}: no generated grasp (after sliding) clears the human part by 2 cm "
                         f"(best {1000 * r['best_clearance_m']:.1f} mm)")
        for r in adm["constraints_unsatisfiable"]:
            lines.append(f"- {r['scene_id']} / {r['task']}: no reachable orientation of its grasp meets every constraint")
    lines += ["", "## Failures", "", "| setting | scene | task | cause | detail |", "|---|---|---|---|---|"]
    for f in rep["failures"]:
        setting = "constraints" if f["constraints"] else "paper rule"
        lines.append(f"| {setting} | {f['scene_id']} | {f['task']} | {f['cause']} | {f['detail'][:140]} |")
    lines += ["", f"Simulated handover wall time, median: {rep['sim_wall_s_median']:.2f} s; whole evaluation "
              f"{rep['wall_s']:.0f} s (load {', '.join(f'{x:.2f}' for x in rep['load'])})." if rep["sim_wall_s_median"]
              else ""]
    return "\n".join(lines) + "\n"


def plot_report(rep: dict[str, Any], path: Path) -> Path:
    """Bar chart of the HSR per object-task pair, with and without the constraints."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = rep["rows"]
    labels = [f"{r['object']}\n{r['task']}" for r in rows]
    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(max(6.0, 0.75 * len(rows)), 3.6))
    keys = [("hsr_constraints", "task-aware constraints"), ("hsr_paper_rule", "paper axis rule")]
    present = [(k, lab) for k, lab in keys if any(k in r for r in rows)]
    w = 0.8 / max(len(present), 1)
    for i, (k, lab) in enumerate(present):
        ax.bar(x + (i - (len(present) - 1) / 2) * w, [100 * (r.get(k) or 0.0) for r in rows], w, label=lab)
    ax.set_xticks(x, labels, rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("HSR (%)")
    ax.set_ylim(0, 118)  # room for the legend above the 100 % bars
    ax.legend(fontsize=7, loc="upper center", ncol=2)
    ax.set_title(f"Simulated handover success rate (mode {rep['mode']})", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------------------ CLI
def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mode", choices=("auto", "gt", "pipeline"), default="auto",
                   help="gt: ground-truth parts and a simple grasp rule; pipeline: the whole pipeline (default auto)")
    p.add_argument("--per-task", type=int, default=5, help="handovers per object-task pair (paper: 5)")
    p.add_argument("--constraints", choices=("both", "on", "off"), default="both",
                   help="with and/or without the task-aware orientation constraints (default both)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the generated scenes, the pipeline and the simulation")
    p.add_argument("--every-scene", action="store_true",
                   help="each scene of --data once, with its class's first pair (cluttered sets; ignores --per-task)")
    p.add_argument("--human-hand", type=str, default=None,
                   help="x,y,z of the human's receiving hand (moves the handover location), metres")
    p.add_argument("--record", action="store_true", help="write a PNG strip + GIF per handover into --out/frames")
    p.add_argument("--rerun", nargs="?", const="", default=None, metavar="DIR",
                   help="write a Rerun recording (.rrd) of every failed pipeline case into DIR (default: "
                        "--out/rerun); needs the [rerun] extra")
    p.add_argument("--pairs", type=str, default=None,
                   help="only these pairs of the table: comma-separated OBJECT or OBJECT/TASK (e.g. bottle,screwdriver/hammer)")
    p.add_argument("--parts-backend", default=None,
                   help="pipeline mode: the part segmenter (geometric | learned | ...; default: the pipeline's)")
    p.add_argument("--grounding", choices=GROUNDING_MODES, default="pipeline", help="pipeline mode, " + GROUNDING_HELP)
    p.add_argument("--sim", action="append", default=[], metavar="KEY=VALUE",
                   help="override a simulation setting (SimulationConfig field), e.g. --sim carry_velocity_limited=true; "
                        "repeatable")


def select_pairs(spec: str | None) -> list[ObjectTask]:
    """The hardware-table pairs matching ``spec`` ("bottle,screwdriver/hammer"); all for None."""
    pairs = hardware_pairs()
    if not spec:
        return pairs
    out = []
    for item in (t.strip() for t in spec.split(",") if t.strip()):
        obj, _, task = item.partition("/")
        hit = [p for p in pairs if p.object == obj.strip().replace("_", " ") and (not task or p.task == task.strip())]
        if not hit:
            raise InputError(f"--pairs: {item!r} is not a pair of the table; pairs: "
                             + ", ".join(f"{p.object}/{p.task}" for p in pairs))
        out += [p for p in hit if p not in out]
    return out


def _rerun_dir(args: argparse.Namespace, out: Path) -> Path | None:
    value = getattr(args, "rerun", None)
    if value is None:
        return None
    from llm_handover.viz.rerun_log import require_rerun

    require_rerun()  # fail before hours of simulation, not at the first failure
    return Path(value) if value else out / "rerun"


def run_cli(args: argparse.Namespace) -> int:
    from llm_handover.simulation import SimulationConfig

    if args.per_task < 1:
        raise InputError(f"--per-task must be >= 1, got {args.per_task}")
    from llm_handover.simulation.config import overrides_from_strings

    cfg = SimulationConfig().with_overrides(overrides_from_strings(getattr(args, "sim", None) or []))
    if getattr(args, "human_hand", None):
        try:
            xyz = tuple(float(v) for v in args.human_hand.split(","))
        except ValueError:
            raise InputError(f"--human-hand must be x,y,z in metres, got {args.human_hand!r}") from None
        cfg = cfg.with_overrides({"human_hand_xyz": xyz})
    settings = {"both": (True, False), "on": (True,), "off": (False,)}[args.constraints]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rep = evaluate(
        mode=args.mode, per_task=args.per_task, data=getattr(args, "data", None), constraints=settings,
        seed=args.seed, sim_config=cfg, record_dir=(out / "frames") if getattr(args, "record", False) else None,
        pairs=select_pairs(getattr(args, "pairs", None)),
        progress=lambda s: log.info("%s", s), every_scene=bool(getattr(args, "every_scene", False)),
        rerun_dir=_rerun_dir(args, out), parts_backend=getattr(args, "parts_backend", None),
        grounding=getattr(args, "grounding", None) or "pipeline",
    )
    md = markdown_report(rep)
    (out / "handover.md").write_text(md)
    try:
        plot_report(rep, out / "handover.png")
    except Exception as e:
        log.warning("could not draw handover.png (%s)", e)
    (out / "handover.json").write_text(json.dumps(rep, indent=1, default=json_default))
    print(md)
    return 0

