"""Small renders of a simulated handover (ER_TINY_RENDERER, headless) as a PNG strip and a GIF,
and :func:`run_and_record`, the library side of ``llm-handover run --simulate``."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from llm_handover.core.types import HandoverPlan
from llm_handover.errors import InputError, SimulationError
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
    grasp_world: Any,
    plan: HandoverPlan,
    human_part: str,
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
    "artifacts": {...}}``. (A pipeline result is simulated by ``llm_handover.pipeline.simulate_result``.)"""
    from llm_handover.simulation.execute import simulate_handover

    if grasp_world is None or plan is None or human_part is None:
        raise InputError("run_and_record needs grasp_world, plan and human_part")
    res = simulate_handover(
        scene_or_generated, grasp_world, plan, human_part, part_points_world, config,
        record=None if out_dir is None else Path(out_dir),
        robot_part=robot_part, upright_axis_object=upright_axis_object, sharp_parts=sharp_parts,
    )
    return {"simulation": res.to_json(), "artifacts": recording_artifacts(res)}


def recording_artifacts(res: Any) -> dict[str, str]:
    """The files a recorded :class:`SimulationResult` wrote (``handover_strip``, ``handover_gif``)."""
    arts: dict[str, str] = {}
    if res.frames_path is not None:
        arts["handover_strip"] = str(res.frames_path)
        gif = Path(res.frames_path).with_name("handover.gif")
        if gif.exists():
            arts["handover_gif"] = str(gif)
    return arts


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
