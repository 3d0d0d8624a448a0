"""``llm-handover eval grasps``: the paper's robot-grasp comparison table.

Upper part, end to end (``llm_handover.pipeline.run_pipeline`` on the RGB-D frame): ours (``llm``)
against the ``heuristic``, ``planner`` and ``random`` selectors. The pipeline runs once per case; the
baselines re-select from the same diverse candidates, part points and predicted human part, which is
what running the pipeline with each selector computes (every stage before selection is seeded and
identical).

Lower part, ground-truth inputs: the ground-truth object mask and part masks back-projected with the
depth, the table plane from the camera pose, and the ground-truth human grasp part; ours (``llm``)
against the ablations ``llm-nG`` and ``llm-nH`` (and, for reference, the baselines).

Success is :func:`llm_handover.evaluation.grasp_metric.grasp_success` against the complete
ground-truth part surface points (``gt_points.npz``). Cases: every scene of the dataset paired with
each of the paper's object-task pairs for its class (``core.catalog.PAPER_PAIRS``): 12 classes x 5
instances x 3 poses = 180 conventional and 4 pairs x 5 x 3 = 60 unconventional evaluations.
"""

from __future__ import annotations

import json
import logging
import statistics
import time
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from llm_handover.core.catalog import PAPER_PAIRS, ObjectTask
from llm_handover.core.geometry import backproject, geometry_from_points
from llm_handover.core.progress import progress as progress_bar
from llm_handover.core.transforms import invert_transform, transform_points
from llm_handover.core.types import Grasp, TablePlane
from llm_handover.errors import (
    AmbiguousTargetError,
    HandoverError,
    InputError,
    NoFeasibleGraspError,
    SceneIOError,
)
from llm_handover.evaluation.grasp_metric import grasp_success, split_human_region

log = logging.getLogger(__name__)

KIND = "grasps"
HELP = "robot-grasp success: end to end (ours vs heuristic/planner/random) and with ground-truth inputs (ours, LLM-nG, LLM-nH)"
NEEDS_DATA = False  # without --data, scenes are generated in memory

GROUPS = ("conventional easy", "conventional complex", "unconventional")
E2E_METHODS = ("llm", "heuristic", "planner", "random")
GT_METHODS = ("llm", "llm-nG", "llm-nH", "heuristic", "planner", "random")
LABELS = {"llm": "Ours (LLM)", "llm-nG": "LLM-nG", "llm-nH": "LLM-nH", "heuristic": "Heuristic",
          "planner": "Grasp planner", "random": "Random", "edgegrasp-only": "EdgeGrasp only (VN-EdgeGrasp's best)"}
#: the paper's EdgeGrasp-only baseline: the network's best-scored grasp on the object cloud, no task
#: reasoning, no diversity step (``--edgegrasp-only``; needs torch and the VN-EdgeGrasp parameters)
EDGEGRASP_ONLY = "edgegrasp-only"


_EDGEGRASP_CACHE: dict[tuple, Any] = {}


def edgegrasp_best(points_cam, normals_cam, table, seed: int = 0, key: tuple | None = None):
    """The VN-EdgeGrasp network's best-scored grasp on an object cloud (the EdgeGrasp-only baseline);
    ``key`` (e.g. the scene and half) reuses the answer for the other tasks of the same cloud."""
    from llm_handover import grasping

    if key is not None and key in _EDGEGRASP_CACHE:
        hit = _EDGEGRASP_CACHE[key]
        if isinstance(hit, Exception):
            raise hit
        return hit
    try:
        g = grasping.generate_grasps(points_cam, normals_cam, table, backend="vn-edgegrasp", seed=seed).best
    except NoFeasibleGraspError as e:
        if key is not None:
            _EDGEGRASP_CACHE.clear()
            _EDGEGRASP_CACHE[key] = e
        raise
    if key is not None:
        _EDGEGRASP_CACHE.clear()
        _EDGEGRASP_CACHE[key] = g
    return g

#: Ground-truth human grasp part of the paper's 16 object-task pairs -- evaluation labels (the part the
#: person takes for the post-handover use), used for scoring and as the "ground-truth human part" input
#: of the lower table. The reasoning benchmark's annotations (``reasoning/*.json``, entries {object,
#: task, human: [preferred, ...]}) override them when present, ``--human-parts FILE`` overrides both.
GT_HUMAN_PARTS: dict[tuple[str, str], str] = {
    ("hammer", "hammer a nail"): "handle",
    ("knife", "cut"): "handle",
    ("mug", "drink"): "handle",
    ("screwdriver", "screw"): "handle",
    ("pan", "cook"): "handle",
    ("spoon", "stir"): "handle",
    ("scissor", "cut"): "handles",
    ("plier", "pinch"): "handles",
    ("stapler", "staple"): "upper arm",
    ("bottle", "pour"): "body",
    ("spraying bottle", "spray"): "trigger",
    ("toothbrush", "brush teeth"): "handle",
    ("screwdriver", "hammer"): "shaft",
    ("screwdriver", "play xylophone"): "shaft",
    ("spoon", "open lid of jar"): "bowl",
    ("toothbrush", "push pin into a hole"): "brush head",
}


def task_text(pair: ObjectTask, meta: dict | None = None) -> str:
    """The task given to the pipeline: the pair's post-handover task, as in the paper's table and the
    reasoning benchmark (the object name is passed separately). A cluttered scene whose ``meta`` has a
    ``referring`` phrase for the target among same-class objects gets the request that says it, as
    ``eval handover`` gives it (:func:`llm_handover.evaluation.handover.task_text`)."""
    if ((meta or {}).get("referring") or {}).get("kind"):
        from llm_handover.evaluation.handover import task_text as request_text

        return request_text(pair, meta)
    return pair.task


def load_human_parts(path: str | Path | None = None) -> tuple[dict[tuple[str, str], str], str]:
    """(object, task) -> ground-truth human part, and where the labels came from."""
    table = dict(GT_HUMAN_PARTS)
    source = "evaluation.grasps.GT_HUMAN_PARTS"
    try:
        for f in resources.files("llm_handover.reasoning").iterdir():
            if f.name.endswith(".json"):
                try:
                    obj = json.loads(f.read_text())
                except (ValueError, OSError):
                    continue
                entries = obj.get("pairs", obj.get("cases", [])) if isinstance(obj, dict) else obj
                n = 0
                for e in entries if isinstance(entries, list) else []:
                    if not isinstance(e, dict) or not {"object", "task"} <= set(e):
                        continue
                    h = e.get("human_grasp_part", e.get("human"))
                    if isinstance(h, list):  # acceptable answers, the preferred first
                        h = h[0] if h else None
                    if isinstance(h, str) and h:
                        table[(e["object"], e["task"])] = h
                        n += 1
                if n:
                    source = f"llm_handover/reasoning/{f.name}"
    except (ModuleNotFoundError, FileNotFoundError):
        pass
    if path is not None:
        p = Path(path)
        try:
            obj = json.loads(p.read_text())
        except (OSError, ValueError) as e:
            raise InputError(f"--human-parts {p}: cannot read JSON ({e})") from None
        for k, v in obj.items():
            o, _, t = k.partition("|")
            table[(o.strip(), t.strip())] = v
        source = str(p)
    return table, source


# ------------------------------------------------------------------------------------------------ cases
@dataclass
class CaseData:
    """One scene with its ground truth, in the camera frame."""

    name: str
    object_name: str
    scene: Any  # io.scene.Scene
    gt_points_cam: dict[str, np.ndarray]
    #: several objects on the table: the other objects' complete surfaces (sampled from their meshes) and
    #: their visible points (instances.png with the depth), camera frame; None for a single object
    neighbours_cam: np.ndarray | None = None
    neighbours_visible_cam: np.ndarray | None = None

    @property
    def cluttered(self) -> bool:
        return self.neighbours_cam is not None

    def cam2object(self) -> np.ndarray | None:
        o2w = self.scene.meta.get("object2world")
        c2w = self.scene.frame.cam2world
        if o2w is None or c2w is None:
            return None
        return invert_transform(np.asarray(o2w, float)) @ np.asarray(c2w, float)


def _n_scenes(data: Path | None, classes: Sequence[str] | None, instances: int, poses: int,
              limit: int | None) -> int | None:
    """How many scenes :func:`_scene_sources` yields (with ``--data`` and ``--classes``: at most this many)."""
    if data is not None:
        from llm_handover.io.scene import dataset_scene_dirs

        n = len(dataset_scene_dirs(data))
    else:
        from llm_handover.core.catalog import CLASSES

        n = len(classes or CLASSES) * instances * poses
    return min(n, limit) if limit else n


def _scene_sources(data: Path | None, classes: Sequence[str] | None, instances: int, poses: int, seed: int,
                   limit: int | None) -> Iterable[CaseData]:
    if data is not None:
        from llm_handover.io.scene import dataset_scene_dirs, load_scene

        dirs = dataset_scene_dirs(data)
        n = 0
        for d in dirs:
            sc = load_scene(d)
            obj = sc.object_name
            if classes and obj not in classes:
                continue
            gt_p = d / "gt_points.npz"
            if not gt_p.exists():
                raise SceneIOError("has no gt_points.npz; eval grasps needs the ground-truth part points", d)
            z = np.load(gt_p, allow_pickle=False)
            yield CaseData(d.name, obj, sc, _gt_cam(sc, z["points_world"], z["labels"], [str(s) for s in z["label_names"]]),
                           *_neighbours_cam(d, sc))
            n += 1
            if limit and n >= limit:
                return
    else:
        from llm_handover.core.catalog import CLASSES
        from llm_handover.datasets import make_scene

        n = 0
        for c in classes or CLASSES:
            for i in range(instances):
                for p in range(poses):
                    gs = make_scene(c, i, p, seed)
                    yield CaseData(gs.scene.name, c, gs.scene,
                                   _gt_cam(gs.scene, gs.gt_points_world, gs.gt_labels, list(gs.gt_label_names)))
                    n += 1
                    if limit and n >= limit:
                        return


#: spacing (m) of the points sampled on the neighbours' meshes for the grasp metric's fifth rule
NEIGHBOUR_SPACING_M = 0.003


def _neighbours_cam(scene_dir: Path, scene: Any) -> tuple[np.ndarray | None, np.ndarray | None]:
    """A cluttered scene's other objects in the camera frame: ``(complete surfaces, visible points)``
    (their meshes sampled every ~3 mm; instances.png's other labels back-projected); (None, None) with
    one object."""
    from llm_handover.datasets.clutter import read_instance_image
    from llm_handover.simulation.execute import read_neighbours

    meta = scene.meta or {}
    nbs = read_neighbours(scene_dir, meta) if len(meta.get("instances") or ()) > 1 else ()
    if not nbs:
        return None, None
    import trimesh

    world2cam = invert_transform(np.asarray(scene.frame.cam2world, float))
    pts = []
    for k, nb in enumerate(nbs):
        for mesh in nb.part_meshes.values():
            n = int(min(max(mesh.area / NEIGHBOUR_SPACING_M**2, 50), 40000))
            p, _ = trimesh.sample.sample_surface(mesh, n, seed=k)
            pts.append(transform_points(world2cam @ nb.object2world, np.asarray(p, float)))
    inst = read_instance_image(scene_dir)
    visible = np.zeros((0, 3))
    if inst is not None:
        target_id = int(meta.get("target_instance", 1))
        visible, _ = backproject(scene.frame.depth_m, scene.frame.intrinsics, (inst > 0) & (inst != target_id))
    return np.vstack(pts), visible


def _gt_cam(scene, points_world, labels, names) -> dict[str, np.ndarray]:
    cam2world = scene.frame.cam2world
    if cam2world is None:
        raise SceneIOError("has no camera_pose.json; ground-truth points are in the world frame", scene.path)
    pts = transform_points(invert_transform(np.asarray(cam2world)), np.asarray(points_world, float))
    labels = np.asarray(labels)
    return {n: pts[labels == i] for i, n in enumerate(names) if np.any(labels == i)}


def table_from_cam2world(cam2world: np.ndarray) -> TablePlane:
    """The table top (world z = 0) in the camera frame."""
    R, t = cam2world[:3, :3], cam2world[:3, 3]
    n = R.T @ np.array([0.0, 0.0, 1.0])
    return TablePlane(normal=n / np.linalg.norm(n), offset=float(t[2]), frame="cam")


# ------------------------------------------------------------------------------------------------ runs
@dataclass
class Outcome:
    case: str
    object: str
    task: str
    group: str
    half: str  # "gt" | "e2e"
    method: str
    success: bool
    reason: str
    human_part: str
    predicted_human_part: str = ""
    grasp_part: str | None = None
    regenerations: int = 0
    spread_ok: bool = True
    timings_ms: dict[str, float] = field(default_factory=dict)
    #: several objects: the pipeline's target mask's IoU with the true target's (e2e; None: one object)
    target_iou: float | None = None
    #: ``--grounding ask``: grounding answered that two objects are equally likely and the person pointed
    asked: bool = False


def _success(case: CaseData, grasp: Any, gt_points: Mapping[str, np.ndarray], human_part: str,
             lift_path: np.ndarray | None = None) -> tuple[bool, str]:
    """The grasp metric, with the fifth rule (clear of the neighbours, the hand swept along the planned
    ``lift_path`` when there is one) on a cluttered case."""
    if not case.cluttered:
        return grasp_success(grasp, gt_points, human_part)
    up = table_from_cam2world(np.asarray(case.scene.frame.cam2world)).normal
    return grasp_success(grasp, gt_points, human_part, obstacle_points=case.neighbours_cam, up=up, lift_path=lift_path)


def run_gt_case(case: CaseData, pair: ObjectTask, human_part: str, methods: Sequence[str], reasoner: Any,
                seed: int = 0, k: int = 10, clutter: Any = None,
                on_selected: Callable[[str, Grasp], None] | None = None) -> list[Outcome]:
    """The lower table for one case: ground-truth object/part points and human part. ``clutter``: the
    :class:`~llm_handover.grasping.clutter.ClutterGraspConfig` of a cluttered case (None: the default).
    ``on_selected(method, grasp)``: called with each method's selected grasp (a benchmark's diagnosis)."""
    from dataclasses import replace

    from llm_handover import grasping, selection
    from llm_handover.grasping import GraspingConfig
    from llm_handover.grasping.clutter import ClutterGrasps

    sc = case.scene
    frame = sc.frame
    base = dict(case=case.name, object=pair.object, task=pair.task, group=pair.group, half="gt",
                human_part=human_part, predicted_human_part=human_part)
    if sc.object_mask is None or not sc.part_masks:
        raise SceneIOError("has no ground-truth object/part masks; eval grasps needs a generated dataset", sc.path)
    t0 = time.perf_counter()
    points_cam, _ = backproject(frame.depth_m, frame.intrinsics, sc.object_mask)
    normals_cam = grasping.estimate_normals(points_cam)
    table = table_from_cam2world(np.asarray(frame.cam2world))
    part_points = {}
    for n, m in sc.part_masks.items():
        p, _ = backproject(frame.depth_m, frame.intrinsics, m)
        if len(p) >= 3:
            part_points[n] = p
    part_points = split_human_region(pair.object, human_part, part_points, case.cam2object())
    part_points = {n: p for n, p in part_points.items() if len(p) >= 3}
    parts = {n: geometry_from_points(p, n) for n, p in part_points.items()}
    obj_geom = geometry_from_points(points_cam, "object")
    gt_points = split_human_region(pair.object, human_part, case.gt_points_cam, case.cam2object())
    t_in = (time.perf_counter() - t0) * 1e3
    g_cfg = GraspingConfig() if clutter is None else replace(GraspingConfig(), clutter=clutter)
    # the pipeline's candidate path (grasping.clutter.ClutterGrasps) on the ground-truth points: with
    # neighbours their visible points (the occupancy built from them), the lift check, the re-sampling
    stage = ClutterGrasps(lambda sd, scene_pts, **more: grasping.generate_grasps(
        points_cam, normals_cam, table, scene_points_cam=scene_pts, seed=sd, **more),
        table, points_cam, case.neighbours_visible_cam, g_cfg, several=case.cluttered, seed=seed)
    try:
        t1 = time.perf_counter()
        gset = stage.generate(seed)
        t_gen = (time.perf_counter() - t1) * 1e3
        t2 = time.perf_counter()
        preferred = selection.off_part_mask(part_points, human_part)  # as the pipeline does
        pool = stage.pool(gset, preferred, part_points, human_part)
        div = selection.diverse_subset(pool, k=k, dominant_side_m=float(np.max(obj_geom.obb_extent)),
                                       regenerate=stage.regenerate, preferred=preferred)
        t_div = (time.perf_counter() - t2) * 1e3
    except NoFeasibleGraspError as e:
        div, no_grasp = None, e
    out = []
    for m in methods:
        t3 = time.perf_counter()
        if m == EDGEGRASP_ONLY:
            try:
                g = edgegrasp_best(points_cam, normals_cam, table, seed=seed, key=(case.name, "gt", seed))
            except NoFeasibleGraspError as e:
                out.append(Outcome(**base, method=m, success=False, reason=f"no_feasible_grasp: {e.reason}"))
                continue
            ok, why = _success(case, g, gt_points, human_part)
            out.append(Outcome(**base, method=m, success=ok, reason=why,
                               timings_ms={"generation": round((time.perf_counter() - t3) * 1e3, 2)}))
            continue
        if div is None:
            out.append(Outcome(**base, method=m, success=False, reason=f"no_feasible_grasp: {no_grasp.reason}"))
            continue
        sel = selection.select_grasp(list(div.grasps), parts, part_points, obj_geom, human_part, selector=m,
                                     reasoner=reasoner, seed=seed, object_name=pair.object, task=pair.task)
        t_sel = (time.perf_counter() - t3) * 1e3
        if on_selected is not None:
            on_selected(m, sel.grasp)
        chk = stage.check([sel.grasp])  # its lift path, as the pipeline plans it for its candidates
        ok, why = _success(case, sel.grasp, gt_points, human_part, None if chk is None else chk.path_of(0))
        out.append(Outcome(**base, method=m, success=ok, reason=why, grasp_part=sel.part,
                           regenerations=div.regenerations, spread_ok=div.satisfied,
                           timings_ms={"inputs": round(t_in, 2), "generation": round(t_gen, 2),
                                       "diversity": round(t_div, 2), "selection": round(t_sel, 2)}))
    return out


#: how the end-to-end half finds the target on a cluttered table: ``pipeline`` (the pipeline's grounding by
#: name), ``pointed`` (an oracle: ``target_pixel`` at the most interior pixel of the true target's mask,
#: as a user pointing at it -- the instance segmentation still decides the mask) or ``ask`` (the
#: service's exchange: grounding by name, and when it answers that two objects are about equally likely
#: (:class:`~llm_handover.errors.AmbiguousTargetError`, HTTP 422 with the candidates) the person points
#: at the one they mean -- the ``pointed`` oracle's pixel -- and the pipeline runs again with it)
GROUNDING_MODES = ("pipeline", "pointed", "ask")
#: the ``--grounding`` option's help (eval grasps and eval handover)
GROUNDING_HELP = ("cluttered sets: the pipeline's grounding by name; 'pointed' (an oracle: --target-pixel at the "
                  "true target's most interior pixel); or 'ask' (by name, and when the pipeline answers that two "
                  "objects are equally likely, the person points as in 'pointed' and it runs again: the service's "
                  "422 exchange) (default: pipeline)")


def run_asking(run: Callable[[Any], Any], cfg: Any, grounding: str, object_mask: np.ndarray | None,
               on_ask: Callable[[], None] | None = None) -> Any:
    """``run(cfg)`` (a pipeline run with that :class:`~llm_handover.pipeline.PipelineConfig`); with
    ``grounding`` ``"ask"`` and the true target's ``object_mask``, an AmbiguousTargetError makes the person
    point at the target (:func:`oracle_target_pixel`): ``on_ask()`` is called and ``run`` runs again with
    that ``target_pixel``. Any other error, and the second run's, propagates."""
    try:
        return run(cfg)
    except AmbiguousTargetError:
        if grounding != "ask" or object_mask is None:
            raise
        if on_ask is not None:
            on_ask()
        return run(cfg.with_overrides({"target_pixel": oracle_target_pixel(object_mask)}))


def oracle_target_pixel(object_mask: np.ndarray) -> tuple[int, int]:
    """``(u, v)`` = (column, row) of the pixel farthest inside a ground-truth mask (the ``pointed`` oracle)."""
    from scipy import ndimage

    m = np.asarray(object_mask, bool)
    if not m.any():
        raise InputError("the ground-truth target mask is empty; the pointed oracle has no pixel to point at")
    r, c = np.unravel_index(int(np.argmax(ndimage.distance_transform_edt(m))), m.shape)
    return int(c), int(r)


def run_e2e_case(case: CaseData, pair: ObjectTask, human_part: str, methods: Sequence[str], reasoner: Any,
                 seed: int = 0, k: int = 10, grounding: str = "pipeline") -> list[Outcome]:
    """The upper table for one case: the whole pipeline on the RGB-D frame."""
    from llm_handover import pipeline, selection

    base = dict(case=case.name, object=pair.object, task=pair.task, group=pair.group, half="e2e",
                human_part=human_part)
    if case.cluttered:
        base["target_iou"] = 0.0  # until the pipeline's target mask says otherwise
    pointed = {}
    if grounding == "pointed" and case.cluttered and case.scene.object_mask is not None:
        pointed = {"target_pixel": oracle_target_pixel(case.scene.object_mask.data)}
    cfg = pipeline.PipelineConfig(selector="llm", seed=seed, k_diverse=k, write_artifacts=False, **pointed)
    text = task_text(pair, case.scene.meta if case.cluttered else None)
    t0 = time.perf_counter()
    mask = case.scene.object_mask.data if case.cluttered and case.scene.object_mask is not None else None
    try:
        res = run_asking(lambda c: pipeline.run_pipeline(case.scene, text, object_name=pair.object, config=c,
                                                         reasoner=reasoner),
                         cfg, grounding, mask, on_ask=lambda: base.update(asked=True))
    except HandoverError as e:
        why = f"{type(e).__name__}: {' '.join(str(e).split())[:160]}"
        if isinstance(e, NoFeasibleGraspError):
            why = f"no_feasible_grasp: {e.reason}"
        return [Outcome(**base, method=m, success=False, reason=f"pipeline failed: {why}") for m in methods]
    t_total = (time.perf_counter() - t0) * 1e3
    if case.cluttered and case.scene.object_mask is not None:
        gm, m_ = case.scene.object_mask.data, res.object_mask.data
        base["target_iou"] = round(float((gm & m_).sum() / max((gm | m_).sum(), 1)), 4)
    pp = dict(res.part_points_cam)
    pred_h = res.human_part
    parts = {n: geometry_from_points(p, n) for n, p in pp.items() if len(p) >= 3}
    obj_geom = geometry_from_points(res.object_segmentation.points_cam, "object")
    gt_points = split_human_region(pair.object, human_part, case.gt_points_cam, case.cam2object())
    out = []
    for m in methods:
        if m == EDGEGRASP_ONLY:  # the network on the pipeline's perceived object cloud
            try:
                ob = res.object_segmentation
                g = edgegrasp_best(ob.points_cam, ob.normals_cam, ob.table, seed=seed, key=(case.name, "e2e", seed))
            except NoFeasibleGraspError as e:
                out.append(Outcome(**base, method=m, success=False, reason=f"no_feasible_grasp: {e.reason}",
                                   predicted_human_part=pred_h))
                continue
            ok, why = _success(case, g, gt_points, human_part)
            out.append(Outcome(**base, method=m, success=ok, reason=why, predicted_human_part=pred_h))
            continue
        if m == "llm":
            sel = res.selection
        else:
            sel = selection.select_grasp(list(res.candidates), parts, pp, obj_geom, pred_h, selector=m,
                                         reasoner=reasoner, seed=seed, object_name=pair.object, task=pair.task)
        paths = res.lift_paths_cam
        ok, why = _success(case, sel.grasp, gt_points, human_part, None if paths is None else paths[int(sel.index)])
        out.append(Outcome(**base, method=m, success=ok, reason=why, predicted_human_part=pred_h,
                           grasp_part=sel.part, regenerations=res.regenerations,
                           timings_ms={"pipeline_total": round(t_total, 1),
                                       **{kk: round(float(v), 2) for kk, v in res.timings_ms.items()}}))
    return out


# ------------------------------------------------------------------------------------------------ tables
def aggregate(outcomes: Sequence[Outcome], half: str, methods: Sequence[str]) -> dict[str, dict[str, Any]]:
    rows: dict[str, dict[str, Any]] = {}
    for m in methods:
        sel = [o for o in outcomes if o.half == half and o.method == m]
        if not sel:
            continue
        row: dict[str, Any] = {}
        for g in (*GROUPS, "conventional", "all"):
            if g == "all":
                gs = sel
            elif g == "conventional":
                gs = [o for o in sel if o.group.startswith("conventional")]
            else:
                gs = [o for o in sel if o.group == g]
            n = len(gs)
            s = sum(o.success for o in gs)
            row[g] = {"n": n, "success": s, "rate": (s / n) if n else None}
        rows[m] = row
    return rows


#: a cluttered case's target counts as found when the pipeline's mask overlaps the true one by this IoU
#: (as evaluation.handover.WRONG_OBJECT_IOU)
FOUND_IOU = 0.3


def clutter_summary(outcomes: Sequence[Outcome], method: str = "llm") -> dict[str, Any] | None:
    """Cluttered end-to-end cases of ``method``: target found (mask IoU >= :data:`FOUND_IOU`), the grasp on
    the right object (the first rule of the metric holds), robot-grasp success, and the grasps that would
    hit a neighbour; None without cluttered cases."""
    cl = [o for o in outcomes if o.half == "e2e" and o.method == method and o.target_iou is not None]
    if not cl:
        return None
    ran = [o for o in cl if not o.reason.startswith("pipeline failed")]
    n = len(cl)
    found = sum(o.target_iou >= FOUND_IOU for o in cl)
    right = sum(not o.reason.startswith("off_object") for o in ran)
    return {"n": n, "target_found": found, "grasp_on_target": right, "success": sum(o.success for o in cl),
            "success_rate": sum(o.success for o in cl) / n, "hits_neighbour": sum(o.reason.startswith("hits_neighbour") for o in cl),
            "pipeline_failed": n - len(ran), "asked": sum(o.asked for o in cl)}


def _fmt(cell: Mapping[str, Any]) -> str:
    if not cell["n"]:
        return "–"
    return f"{100 * cell['rate']:.1f}% ({cell['success']}/{cell['n']})"


def markdown_table(rows: Mapping[str, Mapping[str, Any]], title: str) -> str:
    head = ["Method", "Conv. easy", "Conv. complex", "Unconventional", "Conventional", "All"]
    lines = [f"**{title}**", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for m, row in rows.items():
        cells = [LABELS.get(m, m)] + [_fmt(row[g]) for g in (*GROUPS, "conventional", "all")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def failure_breakdown(outcomes: Sequence[Outcome], half: str, method: str) -> dict[str, int]:
    out: dict[str, int] = {}
    for o in outcomes:
        if o.half == half and o.method == method and not o.success:
            key = o.reason.split(":")[0]
            out[key] = out.get(key, 0) + 1
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def _plot(tables: Mapping[str, Mapping[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(tables), figsize=(6 * len(tables), 3.6), squeeze=False)
    for ax, (title, rows) in zip(axes[0], tables.items()):
        ms = list(rows)
        x = np.arange(len(GROUPS))
        w = 0.8 / max(len(ms), 1)
        for j, m in enumerate(ms):
            vals = [100 * (rows[m][g]["rate"] or 0.0) for g in GROUPS]
            ax.bar(x + j * w, vals, w, label=LABELS.get(m, m))
        ax.set_xticks(x + w * (len(ms) - 1) / 2, [g.replace("conventional ", "conv. ") for g in GROUPS])
        ax.set_ylim(0, 105)
        ax.set_ylabel("robot-grasp success (%)")
        ax.set_title(title)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_eval(
    out: str | Path,
    data: str | Path | None = None,
    classes: Sequence[str] | None = None,
    instances: int = 5,
    poses: int = 3,
    seed: int = 0,
    k: int = 10,
    end_to_end: bool = True,
    gt_methods: Sequence[str] = GT_METHODS,
    e2e_methods: Sequence[str] = E2E_METHODS,
    reasoner_name: str | None = None,
    human_parts_file: str | Path | None = None,
    limit: int | None = None,
    grounding: str = "pipeline",
) -> dict[str, Any]:
    """Run both halves over every case and write ``grasps.md``, ``grasps.json`` and ``grasps.png``.
    ``grounding``: how the end-to-end half finds a cluttered scene's target (:data:`GROUNDING_MODES`)."""
    if grounding not in GROUNDING_MODES:
        raise InputError(f"--grounding {grounding!r}: use one of {list(GROUNDING_MODES)}")
    from llm_handover.llm import make_reasoner

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    human_table, human_source = load_human_parts(human_parts_file)
    reasoner = make_reasoner(reasoner_name)
    e2e_note = ""
    if end_to_end:
        try:
            import llm_handover.pipeline  # noqa: F401
        except ModuleNotFoundError as e:
            end_to_end = False
            e2e_note = f"end-to-end half skipped: llm_handover.pipeline is not available ({e})"
            log.warning(e2e_note)
    outcomes: list[Outcome] = []
    t0 = time.perf_counter()
    n_scenes = 0
    cases = _scene_sources(Path(data) if data else None, classes, instances, poses, seed, limit)
    for case in progress_bar(cases, total=_n_scenes(Path(data) if data else None, classes, instances, poses, limit),
                         desc="eval grasps", unit="scene"):
        n_scenes += 1
        for pair in (p for p in PAPER_PAIRS if p.object == case.object_name):
            hp = human_table.get((pair.object, pair.task))
            if hp is None:
                raise InputError(f"no ground-truth human part for {pair.object!r} / {pair.task!r}; add it via --human-parts")
            if hp not in case.gt_points_cam:
                log.warning("%s: human part %r has no ground-truth points; case skipped", case.name, hp)
                continue
            outcomes += run_gt_case(case, pair, hp, gt_methods, reasoner, seed=seed, k=k)
            if end_to_end:
                outcomes += run_e2e_case(case, pair, hp, e2e_methods, reasoner, seed=seed, k=k, grounding=grounding)
        log.info("eval grasps: %d scenes, %d outcomes, %.0f s", n_scenes, len(outcomes), time.perf_counter() - t0)
    if not outcomes:
        raise InputError("no evaluation cases: the dataset has no scene of the paper's classes")
    gt_rows = aggregate(outcomes, "gt", gt_methods)
    e2e_rows = aggregate(outcomes, "e2e", e2e_methods) if end_to_end else {}
    gt_t = [o.timings_ms for o in outcomes if o.half == "gt" and o.method == gt_methods[0] and o.timings_ms]
    timing = {}
    if gt_t:
        timing = {
            "generation_ms_median": round(statistics.median(t["generation"] for t in gt_t), 2),
            "diversity_ms_median": round(statistics.median(t["diversity"] for t in gt_t), 2),
            "selection_ms_median": round(statistics.median(t["selection"] for t in gt_t), 2),
            "generation_plus_selection_ms_median": round(statistics.median(
                t["generation"] + t["diversity"] + t["selection"] for t in gt_t), 2),
        }
    gt_cases = [o for o in outcomes if o.half == "gt" and o.method == gt_methods[0]]
    regen = {"regenerations_total": sum(o.regenerations for o in gt_cases),
             "cases_regenerated": sum(o.regenerations > 0 for o in gt_cases),
             "spread_not_met": sum(not o.spread_ok for o in gt_cases)}
    md = ["# Robot-grasp success (eval grasps)", ""]
    if end_to_end:
        md += [markdown_table(e2e_rows, "End to end (synthetic RGB-D; predicted objects, parts and human part)"), ""]
    else:
        md += [f"_{e2e_note or 'end-to-end half not run (--no-end-to-end)'}_", ""]
    md += [markdown_table(gt_rows, "Ground-truth inputs (object/part masks and human part)"), ""]
    md += [f"Cases: {len(gt_cases)} ({sum(o.group.startswith('conventional') for o in gt_cases)} conventional, "
           f"{sum(o.group == 'unconventional' for o in gt_cases)} unconventional) on {n_scenes} scenes; "
           f"human-part labels: {human_source}; reasoner: {getattr(reasoner, 'name', reasoner_name)}; "
           f"k = {k}; seed = {seed}.", ""]
    md += [f"Diversity check: {regen['cases_regenerated']} cases regenerated ({regen['regenerations_total']} "
           f"regenerations), {regen['spread_not_met']} cases still below the 1/3-side spread.", ""]
    if timing:
        md += ["Timing (GT inputs, median per case): " + ", ".join(f"{k_}={v}" for k_, v in timing.items()), ""]
    clutter = clutter_summary(outcomes) if end_to_end else None
    if clutter:
        md += [f"Several objects on the table ({clutter['n']} end-to-end cases, grounding: {grounding}): target found "
               f"(mask IoU >= {FOUND_IOU}) in {clutter['target_found']}, the grasp on the target in "
               f"{clutter['grasp_on_target']}, robot-grasp success {clutter['success']} "
               f"({100 * clutter['success_rate']:.1f}%); grasps that would hit another object (metric rule 5): "
               f"{clutter['hits_neighbour']}; pipeline failures (grounding and others): {clutter['pipeline_failed']}"
               + (f"; asked to point (two objects equally likely): {clutter['asked']}" if grounding == "ask" else "")
               + ".", ""]
    md += ["Failure reasons:", ""]
    for half, rows in (("e2e", e2e_rows), ("gt", gt_rows)):
        for m in rows:
            fb = failure_breakdown(outcomes, half, m)
            if fb:
                md.append(f"- {half} / {LABELS.get(m, m)}: " + ", ".join(f"{k_} {v}" for k_, v in fb.items()))
    text = "\n".join(md) + "\n"
    (out / "grasps.md").write_text(text)
    result = {
        "kind": KIND, "end_to_end": e2e_rows, "ground_truth_inputs": gt_rows, "timing": timing,
        "diversity": regen, "human_parts_source": human_source, "n_scenes": n_scenes, "seed": seed, "k": k,
        "clutter": clutter, "grounding": grounding,
        "reasoner": getattr(reasoner, "name", reasoner_name), "note": e2e_note,
        "outcomes": [asdict(o) for o in outcomes], "elapsed_s": round(time.perf_counter() - t0, 1),
    }
    (out / "grasps.json").write_text(json.dumps(result, indent=1, default=float))
    tables = {"ground-truth inputs": gt_rows}
    if end_to_end:
        tables = {"end to end": e2e_rows, **tables}
    try:
        _plot(tables, out / "grasps.png")
    except Exception as e:  # plotting is a convenience; never lose the tables to it
        log.warning("plot not written: %s", e)
    result["markdown"] = text
    return result


# ------------------------------------------------------------------------------------------------ CLI
def add_arguments(p) -> None:
    p.add_argument("--classes", default=None, help="comma list of classes (default: all 12)")
    p.add_argument("--instances", type=int, default=5, help="instances per class when generating in memory")
    p.add_argument("--poses", type=int, default=3, help="poses per instance when generating in memory")
    p.add_argument("--seed", type=int, default=0, help="random seed of the generated scenes and the grasp sampling")
    p.add_argument("--k", type=int, default=10, help="diverse candidates given to the selector")
    p.add_argument("--no-end-to-end", dest="end_to_end", action="store_false",
                   help="only the ground-truth-inputs half (no pipeline runs)")
    p.add_argument("--reasoner", default=None, help="reasoner for the llm selectors (default: embedded offline)")
    p.add_argument("--human-parts", default=None, help="JSON {'object|task': part} overriding the human-part labels")
    p.add_argument("--limit", type=int, default=None, help="evaluate only the first N scenes")
    p.add_argument("--grounding", choices=GROUNDING_MODES, default="pipeline", help="end-to-end half, " + GROUNDING_HELP)
    p.add_argument("--edgegrasp-only", action="store_true",
                   help="add the paper's EdgeGrasp-only baseline row (VN-EdgeGrasp's best grasp; needs torch and "
                        "$LLM_HANDOVER_EDGEGRASP_DIR)")


def run_cli(args) -> int:
    # under `eval all` another kind may own a flag of the same name: read every flag defensively
    classes = getattr(args, "classes", None)
    if isinstance(classes, str):
        classes = [c.strip() for c in classes.split(",") if c.strip()]
    res = run_eval(
        out=args.out, data=getattr(args, "data", None), classes=classes or None,
        instances=int(getattr(args, "instances", 5) or 5), poses=int(getattr(args, "poses", 3) or 3),
        seed=int(getattr(args, "seed", 0) or 0), k=int(getattr(args, "k", 10) or 10),
        end_to_end=bool(getattr(args, "end_to_end", True)),
        reasoner_name=getattr(args, "reasoner", None), human_parts_file=getattr(args, "human_parts", None),
        limit=getattr(args, "limit", None), grounding=getattr(args, "grounding", None) or "pipeline",
        **({"gt_methods": (*GT_METHODS, EDGEGRASP_ONLY), "e2e_methods": (*E2E_METHODS, EDGEGRASP_ONLY)}
           if getattr(args, "edgegrasp_only", False) else {}),
    )
    print(res["markdown"])
    print(f"wrote {Path(args.out) / 'grasps.md'}, grasps.json, grasps.png")
    return 0
