"""A run as a Rerun recording (``.rrd``): open it with ``rerun FILE.rrd`` (the viewer of ``rerun-sdk``).

Entity tree (camera-frame data hang below the camera's transform, so everything shows in the world frame
when the scene's ``cam2world`` is known; without it the camera frame is the root):

- ``world/camera`` -- ``cam2world`` (Transform3D + axes); ``world/camera/image`` the pinhole with
  ``image/rgb`` and ``image/depth`` (metres);
- ``world/camera/cloud`` -- the object's points, in their colours; ``world/camera/parts/<name>`` each
  perceived part's points (the human part in the human colour);
- ``world/camera/grasps/candidates/<i>`` and ``world/camera/grasps/chosen`` -- ``grasp2cam`` transforms with
  axes and the gripper's wireframe (+z approach, +y closing);
- ``world/handover/gripper`` -- the handover pose ``gripper2world`` with the gripper, ``world/handover/object``
  where the object is then presented (``object2world``, axes).

``rerun-sdk`` is the optional extra ``[rerun]``, imported only here and only when a recording is written.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from llm_handover.core.geometry import backproject
from llm_handover.core.types import Grasp
from llm_handover.errors import BackendUnavailableError

log = logging.getLogger(__name__)

_MAX_CLOUD_POINTS = 60000


def require_rerun():
    """The ``rerun`` module; :class:`BackendUnavailableError` naming the extra when it is not installed."""
    try:
        import rerun as rr
    except ModuleNotFoundError as e:
        if e.name != "rerun":
            raise
        raise BackendUnavailableError(
            "--rerun needs the rerun-sdk package, which is not installed; install it with "
            "pip install 'llm-handover[rerun]' (or pip install rerun-sdk), or leave out --rerun") from None
    return rr


def _log_pose(rec: Any, rr: Any, path: str, pose: np.ndarray, axis_m: float) -> None:
    T = np.asarray(pose, float)
    rec.log(path, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]), rr.TransformAxes3D(axis_m))


def _gripper_strips(width_m: float) -> np.ndarray:
    from llm_handover.viz.overlay import gripper_segments

    return gripper_segments(max(float(width_m), 0.01))


def _log_grasp(rec: Any, rr: Any, path: str, g: Grasp, color: tuple[int, int, int], label: str) -> None:
    _log_pose(rec, rr, path, g.pose, 0.03)
    rec.log(f"{path}/gripper", rr.LineStrips3D(_gripper_strips(g.width), colors=[color], labels=[label]))


def write_rerun(result: Any, scene: Any, path: str | Path, application_id: str = "llm-handover") -> Path:
    """Write ``result`` (a :class:`~llm_handover.pipeline.PipelineResult`) of the run on ``scene`` (a
    :class:`~llm_handover.io.scene.Scene` or an :class:`~llm_handover.core.types.RGBDFrame`) to the
    Rerun recording ``path``; returns the path. Raises :class:`BackendUnavailableError` without rerun-sdk."""
    rr = require_rerun()
    from llm_handover.viz.overlay import CANDIDATE_COLOR, CHOSEN_COLOR, HUMAN_COLOR, PART_COLORS

    frame = getattr(scene, "frame", scene)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(application_id)
    rec.save(str(out))
    rec.send_recording_name(f"{result.object_name}: {result.task}")
    intr = frame.intrinsics
    if frame.cam2world is not None:
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        _log_pose(rec, rr, "world/camera", frame.cam2world, 0.1)
    else:
        rec.log("world/camera", rr.TransformAxes3D(0.1))
    K = np.array([[intr.fx, 0.0, intr.cx], [0.0, intr.fy, intr.cy], [0.0, 0.0, 1.0]])
    rec.log("world/camera/image", rr.Pinhole(image_from_camera=K, resolution=[intr.width, intr.height],
                                             camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=0.1))
    rec.log("world/camera/image/rgb", rr.Image(np.asarray(frame.color, np.uint8)))
    rec.log("world/camera/image/depth", rr.DepthImage(np.asarray(frame.depth_m, np.float32), meter=1.0))
    depth = np.asarray(frame.depth_m)
    pts, px = backproject(depth, intr, result.object_mask)
    if len(pts):
        step = max(1, len(pts) // _MAX_CLOUD_POINTS)
        colors = np.asarray(frame.color)[px[::step, 0], px[::step, 1]]
        rec.log("world/camera/cloud", rr.Points3D(pts[::step], colors=colors, radii=0.0015))
    human = getattr(result.reasoning, "human_grasp_part", "")
    for i, pm in enumerate(result.parts):
        p, _ = backproject(depth, intr, pm.mask)
        if not len(p):
            continue
        name = pm.name or f"unlabelled_{i}"
        color = HUMAN_COLOR if name == human else PART_COLORS[i % len(PART_COLORS)]
        rec.log(f"world/camera/parts/{name.replace('/', '_')}", rr.Points3D(p, colors=[color], radii=0.002,
                                                                           labels=[name]))
    for i, g in enumerate(result.candidates):
        _log_grasp(rec, rr, f"world/camera/grasps/candidates/{i}", g, CANDIDATE_COLOR, f"candidate {i}")
    _log_grasp(rec, rr, "world/camera/grasps/chosen", result.grasp, CHOSEN_COLOR, "chosen grasp")
    plan = result.handover
    if plan is not None:
        _log_pose(rec, rr, "world/handover/gripper", plan.gripper2world, 0.05)
        rec.log("world/handover/gripper/wireframe", rr.LineStrips3D(_gripper_strips(plan.grasp.width),
                                                                    colors=[CHOSEN_COLOR], labels=["handover"]))
        if plan.object2world is not None:
            _log_pose(rec, rr, "world/handover/object", plan.object2world, 0.05)
    rec.flush()
    rec.disconnect()
    log.info("wrote the Rerun recording %s (open it with: rerun %s)", out, out)
    return out
