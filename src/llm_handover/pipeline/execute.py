"""The execute step: run the chosen grasp and handover in simulation, and re-select after a failed
motion (or grasp) check -- what a system with a motion planner and a gripper that reports a failed grasp
does. The simulation itself (:mod:`llm_handover.simulation`) knows nothing of pipeline results: this
module turns a :class:`PipelineResult` into its inputs."""

from __future__ import annotations

import logging
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from llm_handover.core.catalog import resolve_part
from llm_handover.core.geometry import geometry_in_frame
from llm_handover.errors import HandoverError, InputError, SimulationError
from llm_handover.io.scene import Scene
from llm_handover.core.types import RGBDFrame
from llm_handover.pipeline.result import PipelineResult, Reselection, SimulationReport
from llm_handover.pipeline.run import plan_handover

log = logging.getLogger(__name__)


def next_selection(result: PipelineResult, tried: Sequence[int]) -> Any:
    """The selector's next-best choice: the pipeline's selector run again on its diverse candidates
    without those already ``tried`` (indices into ``result.candidates``), as a ``Selection`` whose
    ``index`` points into ``result.candidates``; None when none is left, or when the selector's choice
    lies on the human part (only such candidates remain)."""
    from llm_handover.reasoning import task_from_utterance
    from llm_handover.selection import select_grasp

    keep = [i for i in range(len(result.candidates)) if i not in set(tried)]
    if not keep:
        return None
    part_points_cam = dict(result.part_points_cam)
    objseg = result.object_segmentation
    geometries_cam = {n: geometry_in_frame(p, n, None) for n, p in part_points_cam.items()}
    clear, holds = result.hand_clearances, result.hold_probabilities
    sel = select_grasp(
        [result.candidates[i] for i in keep], geometries_cam, part_points_cam,
        geometry_in_frame(objseg.points_cam, "object", None), result.human_part,
        selector=result.selection.selector, seed=result.config.seed,
        object_name=result.object_name, task=task_from_utterance(result.task),
        robot_part=resolve_part(result.reasoning.robot_grasp_part, part_points_cam),
        hand_clearances=None if clear is None else [clear[i] for i in keep],
        hold_probabilities=None if holds is None else [holds[i] for i in keep],
    )
    if sel.part is not None and sel.part in result.human_part.split("+"):
        # only grasps on the person's part are left: handing it over by that part is no handover
        log.info("no candidate off the %s is left to re-select", result.human_part)
        return None
    return replace(sel, index=keep[int(sel.index)])


def with_selection(result: PipelineResult, sel: Any, replan: bool = True) -> PipelineResult:
    """``result`` with ``sel`` (e.g. from :func:`next_selection`) as the chosen grasp and the handover
    pose planned again for it (stage 6 with the run's inputs; ``replan=False`` keeps the old plan, for a
    caller that plans the handover itself)."""
    if not 0 <= int(sel.index) < len(result.candidates):
        raise InputError(f"candidate index {sel.index} out of range: the run has {len(result.candidates)} candidates")
    plan = result.handover
    if replan and result.cam2world is not None:
        up = result.up_axis_world
        plan = plan_handover(sel, np.asarray(result.cam2world, float), result.object_name, result.geometries,
                             result.object_segmentation, result.human_part,
                             None if up is None else np.asarray(up, float), result.config)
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
    tried = [int(result.selection.index)]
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


def simulate_once(result: PipelineResult, scene: Any, run_dir: str | Path | None,
                  config: Any = None) -> tuple[Any, dict[str, str]]:
    """Simulate ``result``'s chosen grasp and handover once: ``(SimulationResult, artifacts)``. The object
    comes from ``scene`` (a generated scene, a scene folder with ``meshes/``, or -- for a real capture --
    the perceived part point clouds); the strip and GIF go to ``run_dir`` when given."""
    from llm_handover.core.transforms import invert_transform, transform_points
    from llm_handover.simulation import SimulationConfig, as_sim_object, recording_artifacts, simulate_handover
    from llm_handover.simulation import sim_object_from_points

    cfg = config or result.config.simulation
    frame = getattr(scene, "frame", None) or getattr(getattr(scene, "scene", None), "frame", None) or scene
    cam2world = result.cam2world if result.cam2world is not None else getattr(frame, "cam2world", None)
    if cam2world is None:
        raise SimulationError(
            "the scene has no cam2world (camera_pose.json); the simulation needs the camera pose to place "
            "the grasp and the object in the robot's world")
    if result.handover is None:
        raise SimulationError("the pipeline produced no handover pose (no cam2world?); nothing to simulate")
    cam2world = np.asarray(cam2world, float)
    grasp_world = result.grasp.transformed(cam2world, "world")
    pts_world = {k: transform_points(cam2world, v) for k, v in result.part_points_cam.items()}
    try:
        obj = as_sim_object(scene)
    except (InputError, SimulationError, HandoverError):
        obj = sim_object_from_points(pts_world, result.object_name)
        # a real capture's world frame need not be the work cell's: when the object lies out of the
        # Panda's reach, move it (and its grasp) onto the cell's table in front of the robot; the handover
        # pose is relative to the robot and stays
        allp = np.vstack([np.asarray(v, float) for v in pts_world.values()])
        base = np.asarray((cfg or SimulationConfig()).robot_base_xyz, float)
        if np.linalg.norm(allp[:, :2].mean(0) - base[:2]) > 0.7 or abs(allp[:, 2].min()) > 0.03:
            shift = np.eye(4)
            shift[:2, 3] = -allp[:, :2].mean(0)
            shift[2, 3] = -allp[:, 2].min()
            log.info("real capture: object moved by %s m onto the simulated table", np.round(shift[:3, 3], 3))
            pts_world = {k: transform_points(shift, np.asarray(v, float)) for k, v in pts_world.items()}
            obj = sim_object_from_points(pts_world, result.object_name)
            grasp_world = grasp_world.transformed(shift, "world")
    names = set(result.handover.constraints)
    upright = None
    if "upright" in names:
        # judged against the true up axis when the scene knows it (a generated scene), else against the
        # up axis the pipeline perceived and planned with (a real capture has no ground truth)
        if getattr(obj, "up_object", None) is not None:
            upright = np.asarray(obj.up_object, float)
        else:
            up_est = result.up_axis_world
            upright = invert_transform(obj.object2world)[:3, :3] @ (
                np.asarray(up_est, float) if up_est is not None else np.array([0.0, 0.0, 1.0]))
    sharp = tuple(n.split(":", 1)[1] for n in names if n.startswith("sharp_away:"))
    res = simulate_handover(
        obj, grasp_world, result.handover, result.human_part or result.reasoning.human_grasp_part, pts_world, cfg,
        record=None if run_dir is None else Path(run_dir), robot_part=str(result.reasoning.robot_grasp_part),
        upright_axis_object=upright, sharp_parts=sharp, lift_path_world=result.lift_path_world(),
    )
    return res, recording_artifacts(res)


def simulate_result(result: PipelineResult, scene: Scene | RGBDFrame, run_dir: str | Path | None,
                    max_reselections: int | None = None) -> PipelineResult:
    """Execute the chosen grasp and handover in PyBullet and attach the :class:`SimulationReport`.

    The simulation plans the whole motion before it moves; when that check fails (``motion_failure``:
    the approach collides, no IK), or when the grasp check after closing fails on an object that did not
    move (``retryable``: a finger does not touch it), the selector's next-best candidate is planned and
    executed instead (:func:`next_selection`), until one passes the checks or the candidates run out
    (``max_reselections``: at most that many; None: all). The returned result has the executed grasp and
    its handover pose; ``simulation.reselections`` lists the rejected choices."""
    from llm_handover.pipeline import run_folder

    result, (sim, arts), rejected = execute_with_reselection(
        result, lambda r: simulate_once(r, scene, run_dir),
        lambda o: reselection_reason(o[0].failure_cause, bool(o[0].retryable), o[0].message),
        max_reselections=max_reselections,
    )
    out = replace(result, simulation=SimulationReport(sim, tuple(Reselection(**r) for r in rejected)))
    if run_dir is not None and result.artifacts:
        if rejected:  # the overlays show the executed grasp
            frame = scene.frame if isinstance(scene, Scene) else scene
            out = run_folder.write_run_folder(out, frame, Path(run_dir), result.config)
        out = replace(out, artifacts={**out.artifacts, **arts})
        run_folder.write_result_json(Path(run_dir), out)
    return out
