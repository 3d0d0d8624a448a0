"""Small renders of a simulated handover (ER_TINY_RENDERER, headless) as a PNG strip and a GIF,
and :func:`run_and_record`, the library side of ``llm-handover run --simulate``."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from llm_handover.core.types import HandoverPlan
from llm_handover.errors import HandoverError, InputError, SimulationError
from llm_handover.simulation.config import SimulationConfig

log = logging.getLogger(__name__)

#: Display time of each frame of ``handover.gif`` (ms).
GIF_FRAME_MS = 600

#: Overview camera: beside the table, seeing the robot, the object and the human.
OVERVIEW_EYE = (0.35, -0.95, 0.65)
OVERVIEW_TARGET = (0.1, 0.0, 0.18)


class FrameRecorder:
    """Collects labelled RGB frames; the first ("scene") frame is rendered from the scene's camera."""

    def __init__(self, config: SimulationConfig, cam2world: np.ndarray | None = None, intrinsics: Any = None):
        self.config = config
        self.cam2world = None if cam2world is None else np.asarray(cam2world, float)
        self.intrinsics = intrinsics
        self.frames: list[tuple[str, np.ndarray]] = []
        self._body: Any = None
        self._ghosts: dict[str, int] = {}

    def attach(self, body: Any, ghosts: Mapping[str, int]) -> None:
        """Render the object through per-part visual bodies that follow ``body`` (an ObjectBody)."""
        self._body = body
        self._ghosts = dict(ghosts)

    def _matrices(self, scene_camera: bool) -> tuple[list[float], list[float]]:
        from llm_handover.simulation.world import pybullet

        pb = pybullet()
        w, h = self.config.frame_width, self.config.frame_height
        if scene_camera and self.cam2world is not None:
            eye = self.cam2world[:3, 3]
            fwd = self.cam2world[:3, 2]
            up = -self.cam2world[:3, 1]  # OpenCV y points down
            view = pb.computeViewMatrix(eye.tolist(), (eye + fwd).tolist(), up.tolist())
            fy = getattr(self.intrinsics, "fy", None)
            ih = getattr(self.intrinsics, "height", None)
            fov = float(np.degrees(2 * np.arctan(ih / 2 / fy))) if fy and ih else 55.0
        else:
            view = pb.computeViewMatrix(OVERVIEW_EYE, OVERVIEW_TARGET, [0, 0, 1])
            fov = 55.0
        proj = pb.computeProjectionMatrixFOV(fov=fov, aspect=w / h, nearVal=0.05, farVal=5.0)
        return view, proj

    def capture(self, client: int, label: str, scene_camera: bool = False) -> None:
        if len(self.frames) >= max(self.config.n_frames, 1) + 1:
            return
        from llm_handover.simulation.world import pybullet

        pb = pybullet()
        if self._body is not None and self._ghosts:
            from llm_handover.simulation.world import object_pose, quat_from_matrix

            T = object_pose(client, self._body)
            for gid in self._ghosts.values():
                pb.resetBasePositionAndOrientation(gid, T[:3, 3].tolist(), quat_from_matrix(T[:3, :3]),
                                                  physicsClientId=client)
        view, proj = self._matrices(scene_camera)
        w, h = self.config.frame_width, self.config.frame_height
        img = pb.getCameraImage(w, h, view, proj, renderer=pb.ER_TINY_RENDERER, physicsClientId=client)
        rgb = np.reshape(np.asarray(img[2], np.uint8), (h, w, 4))[..., :3].copy()
        self.frames.append((label, rgb))

    def save(self, out_dir: Path) -> Path | None:
        """Write ``handover_strip.png`` (frames side by side) and ``handover.gif``; returns the strip path."""
        if not self.frames:
            return None
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        from PIL import Image

        strip = np.concatenate([f for _, f in self.frames], axis=1)
        strip_path = out_dir / "handover_strip.png"
        Image.fromarray(strip).save(strip_path)
        gif = [Image.fromarray(f) for _, f in self.frames]
        # GIF frame delays are stored in 1/100 s; Pillow takes milliseconds
        gif[0].save(out_dir / "handover.gif", save_all=True, append_images=gif[1:], duration=GIF_FRAME_MS,
                    loop=0)
        return strip_path


def run_and_record(
    scene_or_generated: Any,
    grasp_world: Any = None,
    plan: HandoverPlan | None = None,
    human_part: str | None = None,
    out_dir: Path | str | None = None,
    part_points_world: Mapping[str, np.ndarray] | None = None,
    config: SimulationConfig | None = None,
    *,
    robot_part: str | None = None,
    upright_axis_object: np.ndarray | None = None,
    sharp_parts: Sequence[str] = (),
) -> dict[str, Any]:
    """Simulate one handover, write ``handover_strip.png`` + ``handover.gif`` into ``out_dir`` (when given)
    and return ``{"simulation": {success, failure_cause, held_s, clearance_m, facing_angle_deg, ...},
    "artifacts": {...}}``.

    Two call forms:

    * ``run_and_record(pipeline_result, scene, run_dir)`` -- what ``llm-handover run --simulate`` uses:
      the grasp (``grasp2cam``, mapped to the world with the scene's ``cam2world``), the handover plan,
      the human/robot parts and the applied constraints come from the
      :class:`~llm_handover.pipeline.PipelineResult`; the object comes from ``scene`` (a generated scene,
      a scene folder with ``meshes/``, or -- for a real capture -- the perceived part point clouds).
    * ``run_and_record(scene, grasp_world, plan, human_part, out_dir, ...)`` -- explicit inputs.
    """
    from llm_handover.simulation.execute import simulate_handover

    if hasattr(scene_or_generated, "grasp") and hasattr(scene_or_generated, "reasoning"):
        return _run_pipeline_result(scene_or_generated, grasp_world, plan if out_dir is None else out_dir, config)
    if grasp_world is None or plan is None or human_part is None:
        raise InputError("run_and_record needs grasp_world, plan and human_part (or a PipelineResult first)")
    res = simulate_handover(
        scene_or_generated, grasp_world, plan, human_part, part_points_world, config,
        record=None if out_dir is None else Path(out_dir),
        robot_part=robot_part, upright_axis_object=upright_axis_object, sharp_parts=sharp_parts,
    )
    return _wrap(res)


def _wrap(res: Any) -> dict[str, Any]:
    arts: dict[str, str] = {}
    if res.frames_path is not None:
        arts["handover_strip"] = str(res.frames_path)
        gif = Path(res.frames_path).with_name("handover.gif")
        if gif.exists():
            arts["handover_gif"] = str(gif)
    return {"simulation": res.to_json(), "artifacts": arts}


def _run_pipeline_result(result: Any, scene: Any, run_dir: Any, config: SimulationConfig | None) -> dict[str, Any]:
    from llm_handover.core.transforms import invert_transform, transform_points
    from llm_handover.simulation.execute import as_sim_object, simulate_handover

    frame = getattr(scene, "frame", None) or getattr(getattr(scene, "scene", None), "frame", None) or scene
    cam2world = getattr(frame, "cam2world", None)
    if cam2world is None:
        raise SimulationError(
            "the scene has no cam2world (camera_pose.json); the simulation needs the camera pose to place "
            "the grasp and the object in the robot's world"
        )
    if result.handover is None:
        raise SimulationError("the pipeline produced no handover pose (no cam2world?); nothing to simulate")
    cam2world = np.asarray(cam2world, float)
    grasp_world = result.grasp.transformed(cam2world, "world")
    human = str(result.extras.get("human_part") or result.reasoning.human_grasp_part)
    robot = str(result.reasoning.robot_grasp_part)
    pts_cam = dict(result.extras.get("part_points_cam", {}) or {})
    pts_world = {k: transform_points(cam2world, v) for k, v in pts_cam.items()}
    try:
        obj = as_sim_object(scene)
    except (InputError, SimulationError, HandoverError):
        obj = sim_object_from_points(pts_world, result.object_name)
        # a real capture's world frame need not be the work cell's: when the object lies out of the
        # Panda's reach, move it (and its grasp) onto the cell's table in front of the robot; the handover
        # pose is relative to the robot and stays
        cfg = config or SimulationConfig()
        allp = np.vstack([np.asarray(v, float) for v in pts_world.values()])
        base = np.asarray(cfg.robot_base_xyz, float)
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
            up_est = result.extras.get("up_axis_world")
            upright = invert_transform(obj.object2world)[:3, :3] @ (
                np.asarray(up_est, float) if up_est is not None else np.array([0.0, 0.0, 1.0]))
    sharp = tuple(n.split(":", 1)[1] for n in names if n.startswith("sharp_away:"))
    res = simulate_handover(
        obj, grasp_world, result.handover, human, pts_world, config,
        record=None if run_dir is None else Path(run_dir), robot_part=robot,
        upright_axis_object=upright, sharp_parts=sharp,
    )
    return _wrap(res)


def sim_object_from_points(part_points_world: Mapping[str, np.ndarray], object_name: str | None = None) -> Any:
    """An object for simulation from perceived part point clouds (world frame) -- for real captures
    without meshes: each part's convex hull, extended down to the table (the camera sees only the top)."""
    import trimesh
    from scipy.spatial import QhullError

    from llm_handover.simulation.execute import SimObject

    meshes = {}
    for name, pts in part_points_world.items():
        p = np.asarray(pts, float)
        if len(p) < 8:
            continue
        floor = p.copy()
        floor[:, 2] = np.maximum(0.0, min(p[:, 2].min(), 0.002))
        try:
            meshes[name] = trimesh.convex.convex_hull(np.vstack([p, floor]))
        except (QhullError, ValueError):  # degenerate cloud
            continue
    if not meshes:
        raise SimulationError("no part has enough 3D points to build a simulated object; nothing to simulate")
    return SimObject(part_meshes=meshes, object2world=np.eye(4), object_class=object_name, scene_id="capture")
