"""Execute a grasp and a handover on a simulated Panda and measure the handover success rule.

Sequence (fixed time step, headless): the object settles on the table; the arm is placed at the
pre-grasp (``approach_distance_m`` back along the grasp's -z) -- free-space transit is not simulated,
only its IK; it moves in a straight line along +z to the grasp, closes the fingers under force control,
lifts ``lift_height_m`` straight up, carries the object in joint space to the handover pose and holds it
there for ``hold_s``. All IK and the approach's collision check (robot vs table and object) run before
any dynamics, so an impossible motion fails fast with a :class:`MotionPlanningError`.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Protocol, Sequence, runtime_checkable

import numpy as np

from llm_handover.core.transforms import (
    angle_between_deg,
    check_transform,
    invert_transform,
    rotation_angle_deg,
    transform_points,
)
from llm_handover.core.types import Grasp, HandoverPlan
from llm_handover.errors import InputError, MotionPlanningError, SceneIOError
from llm_handover.simulation.config import SimulationConfig
from llm_handover.simulation.hsr import ConstraintCheck, FailureCause, HandoverMeasurements, judge_handover

log = logging.getLogger(__name__)

#: Part colours for rendering: the human part green, the robot part blue, others grey.
HUMAN_RGBA = (0.2, 0.8, 0.3, 1.0)
ROBOT_RGBA = (0.25, 0.45, 0.95, 1.0)
OTHER_RGBA = (0.75, 0.75, 0.75, 1.0)


# ------------------------------------------------------------------------------------------ inputs
#: ``meta.json["generator"]`` of this project's dataset scenes (object frame: the canonical upright pose)
GENERATOR_PREFIX = "llm_handover.datasets"


@dataclass(frozen=True)
class SimObject:
    """The object to simulate: per-part meshes in the object frame and where the object is."""

    part_meshes: Mapping[str, Any]
    object2world: np.ndarray
    object_class: str | None = None
    cam2world: np.ndarray | None = None
    intrinsics: Any = None
    scene_id: str = "scene"
    com_object: np.ndarray | None = None
    #: the object's up axis in its own frame when known: +z for scenes of this project's generator
    #: (its canonical pose stands a container upright); None for other sources
    up_object: np.ndarray | None = None
    #: the other objects of the scene (a cluttered scene's distractors), simulated as free bodies
    neighbours: tuple["SimNeighbour", ...] = ()

    def __post_init__(self) -> None:
        if not self.part_meshes:
            raise InputError("SimObject.part_meshes is empty; give at least one part mesh (object frame)")
        object.__setattr__(self, "object2world", np.array(check_transform(self.object2world, "object2world")))


@dataclass(frozen=True)
class SimNeighbour:
    """Another object of the scene: per-part meshes (its object frame) and where it is."""

    part_meshes: Mapping[str, Any]
    object2world: np.ndarray
    object_class: str | None = None
    com_object: np.ndarray | None = None
    instance_id: int = 0


def read_neighbours(scene_dir: Path, meta: Mapping[str, Any]) -> tuple[SimNeighbour, ...]:
    """The distractors of a cluttered scene folder (``meta["instances"]`` other than the target, their
    meshes under ``instances/<k>/meshes``); () for a single-object scene."""
    out = []
    for rec in meta.get("instances") or ():
        if rec.get("target"):
            continue
        md = Path(scene_dir) / rec["mesh_dir"]
        if not md.is_dir():
            raise SceneIOError(f"instance {rec.get('id')} ({rec.get('class')}) has no mesh folder {rec['mesh_dir']}", scene_dir)
        com = rec.get("center_of_mass_object")
        out.append(SimNeighbour(_read_part_meshes(md), np.asarray(rec["object2world"], float), rec.get("class"),
                                None if com is None else np.asarray(com, float), int(rec.get("id", 0))))
    return tuple(out)


def _read_part_meshes(mesh_dir: Path) -> dict[str, Any]:
    import trimesh

    out: dict[str, Any] = {}
    for p in sorted(mesh_dir.iterdir()):
        if p.suffix.lower() in (".ply", ".obj", ".stl"):
            try:
                out[p.stem] = trimesh.load(p, force="mesh", process=False)
            except Exception as e:
                raise SceneIOError(f"is not a readable mesh ({e})", p) from None
    return out


@runtime_checkable
class SimObjectSource(Protocol):
    """Anything that knows its object as the simulation needs it (a generated scene does)."""

    def sim_object(self) -> SimObject: ...


def as_sim_object(scene_or_generated: Any) -> SimObject:
    """Accept a :class:`SimObject`, a :class:`SimObjectSource` (a generated scene), an
    :class:`~llm_handover.io.scene.Scene` with a path, or a scene folder with ``meshes/<part>.ply|.obj``
    and ``meta.json["object2world"]``."""
    if isinstance(scene_or_generated, SimObject):
        return scene_or_generated
    if isinstance(scene_or_generated, SimObjectSource):  # e.g. a generated scene (datasets.make_scene)
        return scene_or_generated.sim_object()
    path = getattr(scene_or_generated, "path", None) if not isinstance(scene_or_generated, (str, Path)) else scene_or_generated
    if path is None:
        raise InputError(
            f"cannot simulate a {type(scene_or_generated).__name__}: give a scene folder with meshes/, a "
            "generated scene (datasets.make_scene) or a SimObject"
        )
    d = Path(path)
    mesh_dir = d / "meshes"
    if not mesh_dir.is_dir():
        raise SceneIOError(
            "has no meshes/ folder; simulation needs the object's per-part meshes (generated datasets write "
            "them; for a real capture build a SimObject from your own meshes)", d
        )
    meta_p = d / "meta.json"
    meta = json.loads(meta_p.read_text()) if meta_p.exists() else {}
    if "object2world" not in meta:
        raise SceneIOError('meta.json has no "object2world"; the simulation needs the object pose', meta_p)
    cam2world = None
    intr = None
    pose_p = d / "camera_pose.json"
    if pose_p.exists():
        cam2world = np.asarray(json.loads(pose_p.read_text())["cam2world"], float)
    intr_p = d / "intrinsics.json"
    if intr_p.exists():
        from llm_handover.core.types import CameraIntrinsics

        intr = CameraIntrinsics.from_dict(json.loads(intr_p.read_text()))
    com = meta.get("center_of_mass_object") or meta.get("com_object")
    return SimObject(
        com_object=None if com is None else np.asarray(com, float),
        part_meshes=_read_part_meshes(mesh_dir),
        object2world=np.asarray(meta["object2world"], float),
        object_class=meta.get("object"),
        cam2world=cam2world,
        intrinsics=intr,
        scene_id=str(meta.get("id") or d.name),
        up_object=np.array([0.0, 0.0, 1.0]) if str(meta.get("generator", "")).startswith(GENERATOR_PREFIX) else None,
        neighbours=read_neighbours(d, meta),
    )


def settled_object(scene_or_generated: Any, config: SimulationConfig | None = None) -> SimObject:
    """The object where it comes to rest in the simulated cell (:func:`world.settle`): a scene's
    resting pose can tip or roll on the convex-hull body (its support differs from the mesh's by a few
    millimetres). Evaluations with full knowledge (GT mode) plan on this pose."""
    from dataclasses import replace as _replace

    from llm_handover.simulation import world as W

    obj = as_sim_object(scene_or_generated)
    cfg = config or SimulationConfig()
    world = W.build_world(cfg)
    try:
        body = W.build_object_body(world.client, obj.part_meshes, obj.object2world, cfg, obj.object_class,
                                   com_object=obj.com_object)
        W.settle(world, body, cfg)
        return _replace(obj, object2world=W.object_pose(world.client, body))
    finally:
        world.close()


# ------------------------------------------------------------------------------------------ result
@dataclass(frozen=True)
class SimulationResult:
    """Outcome of one simulated handover (see :mod:`llm_handover.simulation.hsr` for the rule)."""

    success: bool
    failure_cause: str | None
    held_s: float
    clearance_m: float
    facing_angle_deg: float
    constraints: tuple[ConstraintCheck, ...] = field(default_factory=tuple)
    slip_m: float = 0.0
    mass_kg: float = 0.0
    message: str = ""
    frames_path: Path | None = None
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    scene_id: str = ""
    #: how far the object turned between its placement and the grasp (settling), degrees
    settle_rotation_deg: float = 0.0
    #: slip (m) at the end of each phase reached: ``lift``, ``carry``, ``handover`` (after settling at the
    #: pose) and ``hold`` -- where a dropped object was lost
    slip_by_phase_m: Mapping[str, float] = field(default_factory=dict)
    #: the grasp check after closing failed (a finger does not touch the object, as a Franka Hand's
    #: ``is_grasped`` would report) and the object has not moved: the robot can open, back off along the
    #: approach and try another grasp on the scene it perceived, as after a motion failure
    retryable: bool = False
    #: the largest move (m) and turn (deg) of another object of the scene during the handover (0: none)
    neighbour_shift_m: float = 0.0
    neighbour_turn_deg: float = 0.0
    n_neighbours: int = 0
    #: the largest neighbour move (m) and turn (deg) so far at the end of each phase reached: ``approach``,
    #: ``close``, ``lift``, ``carry``, ``hold`` -- where a neighbour was disturbed
    neighbour_by_phase: Mapping[str, tuple[float, float]] = field(default_factory=dict)

    #: the first of those phases at whose end a neighbour had moved or turned past the configured limits
    neighbour_disturbed_in: str | None = None
    #: per phase, what touched a neighbour (read every step): ``hand`` (hand or fingers), ``arm``
    #: (another moving link of the robot), ``object`` (the grasped object, held), ``dropped object`` (the
    #: object after it left the grip: not counted as the robot's collision)
    neighbour_touched_by: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    #: cluttered scenes: the carry's clearance check ("clear", "lifted to 0.25 m (...)", ...)
    carry_check: str = ""
    #: neighbours still moving when the robot started (fell off the table while settling): not measured
    neighbours_not_at_rest: int = 0

    def to_json(self) -> dict[str, Any]:
        """The ``simulation`` object of ``llm-handover run --simulate --json``."""
        out: dict[str, Any] = {
            "success": bool(self.success),
            "failure_cause": self.failure_cause,
            "held_s": round(float(self.held_s), 3),
            "clearance_m": None if not np.isfinite(self.clearance_m) else round(float(self.clearance_m), 4),
            "facing_angle_deg": None if not np.isfinite(self.facing_angle_deg) else round(float(self.facing_angle_deg), 2),
            "constraints": [c.to_dict() for c in self.constraints],
            "message": self.message,
        }
        if self.retryable:
            out["retryable"] = True
        if self.n_neighbours:
            out["neighbours"] = {"n": self.n_neighbours, "max_shift_m": round(float(self.neighbour_shift_m), 4),
                                 "max_turn_deg": round(float(self.neighbour_turn_deg), 2),
                                 "by_phase": {k: [round(float(a), 4), round(float(b), 2)]
                                              for k, (a, b) in self.neighbour_by_phase.items()}}
            if self.neighbour_disturbed_in:
                out["neighbours"]["disturbed_in"] = self.neighbour_disturbed_in
            if self.carry_check:
                out["neighbours"]["carry_check"] = self.carry_check
            if self.neighbours_not_at_rest:
                out["neighbours"]["not_at_rest"] = self.neighbours_not_at_rest
            if self.neighbour_touched_by:
                out["neighbours"]["touched_by"] = {k: list(v) for k, v in self.neighbour_touched_by.items()}
        if self.slip_by_phase_m:
            out["slip_by_phase_m"] = {k: round(float(v), 4) for k, v in self.slip_by_phase_m.items()}
        if self.frames_path is not None:
            out["frames"] = str(self.frames_path)
        return out


# ------------------------------------------------------------------------------------------ geometry
def _sample_part_points(mesh: Any, n: int = 400, seed: int = 0) -> np.ndarray:
    import trimesh

    v = np.asarray(mesh.vertices, float)
    if len(getattr(mesh, "faces", [])) == 0:
        return v
    pts, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return np.vstack([np.asarray(pts, float), v[:: max(1, len(v) // 100)]])


def part_points_object(
    obj: SimObject, names: str | Sequence[str], fallback_world: Mapping[str, np.ndarray] | None = None
) -> np.ndarray:
    """Object-frame surface points of a part; ``"a+b"`` merged labels are the union of their parts."""
    wanted = names.split("+") if isinstance(names, str) else list(names)
    chunks = []
    for name in wanted:
        if name in obj.part_meshes:
            chunks.append(_sample_part_points(obj.part_meshes[name]))
        elif fallback_world and name in fallback_world:
            chunks.append(transform_points(invert_transform(obj.object2world), np.asarray(fallback_world[name], float)))
    if not chunks:
        raise InputError(
            f"part {names!r} is neither among the object's meshes {sorted(obj.part_meshes)} nor in the given "
            "part points; name a part of this object"
        )
    return np.vstack(chunks)


#: Bounding boxes (link frame, lo, hi) of the Panda hand and finger meshes, for
#: :func:`gripper_box_clearance`, a lower bound of the mesh clearance (the tapered finger is 14.4 mm
#: thick at its tip and 26.4 mm at its root; its bounding box is 26.4 mm thick everywhere).
_HAND_BOX = (np.array([-0.0316, -0.104, -0.026]), np.array([0.0316, 0.1004, 0.066]))
_FINGER_BOX = (np.array([-0.0105, 0.0, 0.0]), np.array([0.0105, 0.0264, 0.0538]))
#: surface samples per mesh for the clearance measurement (mean spacing ~0.5 mm on a finger, ~1.2 mm
#: on the hand: a measured clearance exceeds the true one by at most about half that)
_FINGER_SAMPLES = 24000
_HAND_SAMPLES = 50000


def _box_distance(points_local: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    c = (lo + hi) / 2
    h = (hi - lo) / 2
    q = np.abs(points_local - c) - h
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(q.max(axis=1), 0.0)
    return outside + inside


_HAND_SURFACE: tuple[Any, Any] | None = None


def panda_surface_trees() -> tuple[Any, Any]:
    """KD-trees of surface samples of the Panda hand and finger meshes (``pybullet_data``'s visual
    meshes, the true shape; the collision meshes are coarser) in their link frames: (hand, finger).
    The right finger's mesh is the left one turned 180 deg about z. Sampled once per process with a
    fixed seed."""
    global _HAND_SURFACE
    if _HAND_SURFACE is None:
        import os

        import trimesh
        from scipy.spatial import cKDTree

        from llm_handover.simulation.world import panda_urdf_path

        root = os.path.join(os.path.dirname(panda_urdf_path()), "meshes", "visual")
        out = []
        for name, n in (("hand", _HAND_SAMPLES), ("finger", _FINGER_SAMPLES)):
            path = os.path.join(root, f"{name}.obj")
            try:
                mesh = trimesh.load(path, force="mesh")
            except Exception as e:  # pragma: no cover - a broken pybullet_data install
                raise SceneIOError(f"cannot read the Panda {name} mesh {path}: {e}; reinstall pybullet") from None
            pts, _ = trimesh.sample.sample_surface(mesh, n, seed=0)
            out.append(cKDTree(np.vstack([np.asarray(pts, float), np.asarray(mesh.vertices, float)])))
        _HAND_SURFACE = (out[0], out[1])
    return _HAND_SURFACE


def gripper_clearance(points_world: np.ndarray, hand2world: np.ndarray, finger2world: Sequence[np.ndarray],
                      right_flipped: bool = True) -> float:
    """Smallest distance (m) from points to the surface of the Panda hand and fingers (their meshes at
    the given link poses): the clearance of the success rule. Unsigned: a point inside the hand counts
    by its distance to the surface (an object part cannot be inside the hand, it is pushed out)."""
    P = np.asarray(points_world, float).reshape(-1, 3)
    if not len(P):
        return float("inf")
    hand_tree, finger_tree = panda_surface_trees()
    d = [hand_tree.query(transform_points(invert_transform(np.asarray(hand2world, float)), P), k=1)[0]]
    for i, f2w in enumerate(finger2world):
        local = transform_points(invert_transform(np.asarray(f2w, float)), P)
        if right_flipped and i == 1:  # the right finger's mesh is rotated 180 deg about z
            local = local * np.array([-1.0, -1.0, 1.0])
        d.append(finger_tree.query(local, k=1)[0])
    return float(np.min(np.concatenate(d)))


def gripper_box_clearance(points_world: np.ndarray, hand2world: np.ndarray, finger2world: Sequence[np.ndarray],
                          right_flipped: bool = True) -> float:
    """Smallest distance (m) from points to the bounding boxes of the hand and finger meshes (negative
    inside): a lower bound of :func:`gripper_clearance`, up to 12 mm below it beside the fingertips."""
    d = [_box_distance(transform_points(invert_transform(hand2world), points_world), *_HAND_BOX)]
    for i, f2w in enumerate(finger2world):
        local = transform_points(invert_transform(f2w), points_world)
        if right_flipped and i == 1:  # the right finger's mesh is rotated 180 deg about z
            local = local * np.array([-1.0, -1.0, 1.0])
        d.append(_box_distance(local, *_FINGER_BOX))
    return float(np.min(np.concatenate(d)))


def gripper_clearance_at(points_world: np.ndarray, grasp2world: np.ndarray, width: float) -> float:
    """Clearance (m) of points from the Panda hand and fingers closed to ``width`` at ``grasp2world``
    (:func:`gripper_clearance`, the success rule's measure, with the links placed kinematically instead
    of by running the simulation)."""
    G = np.asarray(grasp2world, float)
    hand = G.copy()
    hand[:3, 3] = G[:3, 3] - G[:3, 2] * 0.1028  # the pad midpoint is 0.1028 m along the hand's +z
    q = float(np.clip(width / 2.0, 0.0, 0.04))
    fingers = []
    for sign in (1.0, -1.0):
        F = hand.copy()
        F[:3, 3] = hand[:3, 3] + hand[:3, :3] @ np.array([0.0, sign * q, 0.0584])
        fingers.append(F)
    return gripper_clearance(np.asarray(points_world, float), hand, fingers)


# ------------------------------------------------------------------------------------------ main entry
def _interp(qa: np.ndarray, qb: np.ndarray, n: int) -> list[np.ndarray]:
    """Minimum-jerk joint interpolation from qa to qb in n steps (excluding qa)."""
    return _path_interp([qa, qb], n)


def _path_interp(path: Sequence[np.ndarray], n: int) -> list[np.ndarray]:
    """``n`` joint targets (excluding the first waypoint) along the piecewise-linear joint path through
    ``path``, its arc parameter following a minimum-jerk profile (at rest at both ends)."""
    P = np.asarray(path, float)
    k = len(P) - 1
    s = np.linspace(0.0, 1.0, n + 1)[1:]
    s = (10 * s**3 - 15 * s**4 + 6 * s**5) * k
    j = np.minimum(s.astype(int), k - 1)
    f = (s - j)[:, None]
    return list(P[j] + (P[j + 1] - P[j]) * f)


#: Peak speed of a minimum-jerk profile over its mean speed (d/ds of 10s^3 - 15s^4 + 6s^5 at s = 1/2).
MIN_JERK_PEAK = 1.875


def timed_duration(path: Sequence[np.ndarray], nominal_s: float) -> float:
    """Duration (s) of a minimum-jerk move along the joint path ``path``: ``nominal_s``, stretched so no
    joint exceeds the Panda's rated velocity (:data:`panda.VELOCITY_LIMITS`) -- as a real controller
    time-scales a trajectory (a fixed duration turned a 5 rad joint move into 16 rad/s)."""
    from llm_handover.simulation.panda import VELOCITY_LIMITS

    P = np.asarray(path, float)
    if len(P) < 2:
        return float(nominal_s)
    k = len(P) - 1  # the arc parameter crosses each segment in 1/k of it
    peak = MIN_JERK_PEAK * k * np.max(np.abs(np.diff(P, axis=0)) / VELOCITY_LIMITS)
    return float(max(nominal_s, peak))


def _offset_along_z(T: np.ndarray, d: float) -> np.ndarray:
    out = np.array(T, float)
    out[:3, 3] = T[:3, 3] + T[:3, 2] * d
    return out


#: ``panda_grasptarget`` in the project's gripper frame: the pad midpoint is at z = 0.1028 m of
#: ``panda_hand`` (measured from finger.obj), the URDF's grasptarget at 0.105 m; same axes.
GRASPTARGET_IN_GRASP = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0.105 - 0.1028], [0, 0, 0, 1.0]])


def grasptarget_from_grasp(grasp2world: np.ndarray) -> np.ndarray:
    """``panda_grasptarget`` pose for a gripper-frame pose (pad midpoint origin)."""
    return np.asarray(grasp2world, float) @ GRASPTARGET_IN_GRASP


def grasp_from_grasptarget(target2world: np.ndarray) -> np.ndarray:
    return np.asarray(target2world, float) @ invert_transform(GRASPTARGET_IN_GRASP)


#: Extra arm configurations the pre-grasp IK is seeded from when the first solution's approach collides
#: (elbow higher / lower, shoulder turned): the Panda is redundant, and PyBullet's IK returns the
#: solution nearest its seed, which near the table can put the elbow or wrist (links 4-7) into it.
PRE_GRASP_SEEDS: tuple[tuple[float, ...], ...] = (
    (0.0, 0.2, 0.0, -1.9, 0.0, 2.1, 0.785),
    (0.0, -0.7, 0.0, -2.6, 0.0, 1.9, 0.785),
    (0.0, 0.5, 0.0, -1.2, 0.0, 1.7, 0.785),
)


def _hold_where_seen(body: Any, object2world: np.ndarray | None, client: int) -> int:
    """A fixed constraint holding the object body at ``object2world`` (None: where it is now, at rest);
    returns the constraint id (removed once the fingers have closed)."""
    from llm_handover.simulation import world as W

    pb = W.pybullet()
    if object2world is not None:
        W.set_object_pose(client, body.body_id, body.com_object, np.asarray(object2world, float))
        pb.resetBaseVelocity(body.body_id, [0, 0, 0], [0, 0, 0], physicsClientId=client)
    pos, orn = pb.getBasePositionAndOrientation(body.body_id, physicsClientId=client)
    cid = pb.createConstraint(body.body_id, -1, -1, -1, pb.JOINT_FIXED, [0, 0, 0], [0, 0, 0], pos,
                              childFrameOrientation=orn, physicsClientId=client)
    pb.changeConstraint(cid, maxForce=1e4, physicsClientId=client)
    return cid


def plan_approach(panda: Any, grasp2world: np.ndarray, width: float, bodies: Mapping[str, int],
                  seeds: Sequence[Any] | None = None) -> tuple[list[np.ndarray], float]:
    """Joint waypoints of the straight approach (pre-grasp -> grasp along +z) that clear ``bodies``, and
    the finger opening (each finger, m) they were checked with; raises :class:`MotionPlanningError`.

    Solved from the default IK seed first and, when its IK fails or an arm link collides on the way,
    from each of :data:`PRE_GRASP_SEEDS`; the gripper poses are the same in every attempt, so a finger
    that enters the object fails every time -- then, with ``approach_full_open``, the jaws fully open.
    ``grasp2world`` is the ``panda_grasptarget`` pose. ``seeds``: the IK seeds to try (default: the
    current state, then :data:`PRE_GRASP_SEEDS`).
    """
    cfg = panda.config
    n = max(cfg.approach_checks, 2)
    pre = _offset_along_z(grasp2world, -cfg.approach_distance_m)
    nominal = float(np.clip(width / 2 + 0.01, 0.005, 0.04))
    openings = [nominal] + ([0.04] if cfg.approach_full_open and nominal < 0.04 - 1e-6 else [])
    err: MotionPlanningError | None = None
    for open_each in openings:
        for seed in ((None,) + PRE_GRASP_SEEDS if seeds is None else tuple(seeds)):
            try:
                q_pre = panda.ik(pre, seed=None if seed is None else np.asarray(seed, float), what="pre-grasp").q
                cand = [q_pre]
                q = q_pre
                for i in range(1, n + 1):
                    T = _offset_along_z(grasp2world, -cfg.approach_distance_m * (1 - i / n))
                    q = panda.ik(T, seed=q, what="grasp" if i == n else "approach").q
                    cand.append(q)
                if np.max(np.abs(cand[-1] - q_pre)) > 1.5:
                    log.debug("approach joint jump %.2f rad", np.max(np.abs(cand[-1] - q_pre)))
                panda.check_path_free(cand, open_each, dict(bodies), "approach to the grasp")
            except MotionPlanningError as e:
                if err is None or "collides" not in str(err):  # keep the first collision message
                    err = e
                if getattr(e, "link", None) in ("panda_leftfinger", "panda_rightfinger", "panda_hand"):
                    break  # the gripper itself collides: the same in every arm configuration
                continue
            return cand, open_each
        if getattr(err, "link", None) == "panda_hand":
            break
    assert err is not None
    raise err


#: Largest joint step (rad) between two lift waypoints (2.5 cm apart) of a continuous lift.
MAX_LIFT_STEP_RAD = 1.0


def _max_step(path: Sequence[np.ndarray]) -> float:
    return float(np.max(np.abs(np.diff(np.asarray(path, float), axis=0)))) if len(path) > 1 else 0.0


def lift_waypoints(panda: Any, q_grasp: np.ndarray, grasp2world: np.ndarray,
                   height_m: float | None = None, path_world: np.ndarray | None = None) -> list[np.ndarray]:
    """Joint waypoints of the lift straight up by ``height_m`` (default ``lift_height_m``) from ``q_grasp`` (``grasp2world``: the
    ``panda_grasptarget`` pose), each IK seeded by the previous one. One IK of the top pose alone can
    land on another arm branch: the joint-space "lift" then swings the hand 0.4 m up and around at
    metres per second and throws the object (scissor_01_p1: 5.2 rad on joint 2 in 0.6 s).
    ``path_world``: the planned lift instead ((P, 3) offsets of the hand from ``grasp2world``, world frame,
    the first 0: the pipeline's lift plan, grasping.lift), followed at the same waypoint spacing; with
    ``height_m`` above its top, its last point is raised to ``height_m`` (a higher carry)."""
    cfg = panda.config
    h = cfg.lift_height_m if height_m is None else float(height_m)
    path = [np.asarray(q_grasp, float)]
    n = max(cfg.approach_checks, 2) * max(1, int(round(h / cfg.lift_height_m)))
    if path_world is not None:
        for off in planned_lift_offsets(path_world, cfg.lift_height_m / max(cfg.approach_checks, 2), height_m):
            T = np.array(grasp2world, float)
            T[:3, 3] += off
            path.append(panda.ik(T, seed=path[-1], what="lift pose").q)
        return path
    for i in range(1, n + 1):
        T = np.array(grasp2world, float)
        T[2, 3] += h * i / n
        path.append(panda.ik(T, seed=path[-1], what="lift pose").q)
    return path


def planned_lift_offsets(path_world: np.ndarray, step_m: float, height_m: float | None = None) -> np.ndarray:
    """The hand's offsets along a planned lift ``path_world`` ((P, 3), the first 0), at most ``step_m``
    apart, without the start; ``height_m`` above the path's top raises its last point to that height."""
    P = np.asarray(path_world, float).reshape(-1, 3).copy()
    if height_m is not None and float(height_m) > P[-1, 2]:
        P[-1, 2] = float(height_m)
    out = []
    for p0, p1 in zip(P[:-1], P[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(p1 - p0) / step_m - 1e-9)))
        out.append(p0 + (p1 - p0) * (np.arange(1, n + 1) / n)[:, None])
    return np.vstack(out) if out else np.zeros((0, 3))


def is_straight_lift(path_world: np.ndarray | None, tol_m: float = 1e-4) -> bool:
    """``path_world`` is None or goes straight up (every offset within ``tol_m`` of the vertical line)."""
    if path_world is None:
        return True
    P = np.asarray(path_world, float).reshape(-1, 3)
    return bool(np.all(np.linalg.norm(P[:, :2], axis=1) <= tol_m))


#: A neighbour faster than this (m/s) when the robot starts is not at rest (it fell off the table while
#: settling) and is left out of the neighbour measurements
NEIGHBOUR_REST_SPEED_M_S = 0.05

#: How often (s) the contacts with the neighbours are read during the motion (what touched them): every
#: step (a knock can last a few steps; ~10 us a neighbour a step)
NEIGHBOUR_WATCH_S = 1.0 / 240.0

#: How far (m) the joint-space lift may leave the vertical line through the grasp and still be a lift.
LIFT_LINE_TOL_M = 0.01


def _direct_lift(panda: Any, q_grasp: np.ndarray, grasp2world: np.ndarray,
                 height_m: float | None = None) -> list[np.ndarray] | None:
    """``[q_grasp, q_top]``: one joint-space move to an IK of the top pose, when that move *is* a lift --
    the hand stays within :data:`LIFT_LINE_TOL_M` of the vertical line through the grasp (and does not
    rise above the top) and no joint exceeds its rated velocity in ``lift_s``; else None (then
    :func:`lift_waypoints`)."""
    cfg = panda.config
    top = np.array(grasp2world, float)
    top[2, 3] += cfg.lift_height_m if height_m is None else float(height_m)
    try:
        q_top = panda.ik(top, seed=q_grasp, what="lift pose").q
    except MotionPlanningError:
        return None
    path = [np.asarray(q_grasp, float), q_top]
    if timed_duration(path, cfg.lift_s) > cfg.lift_s + 1e-9:
        return None
    saved = panda.arm_q()
    try:
        for q in _interp(path[0], path[1], 12):
            panda.set_arm(q)
            p = panda.ee_pose()[:3, 3]
            off = np.linalg.norm(p[:2] - top[:2, 3])
            if off > LIFT_LINE_TOL_M or p[2] > top[2, 3] + LIFT_LINE_TOL_M or p[2] < grasp2world[2][3] - LIFT_LINE_TOL_M:
                return None
    finally:
        panda.set_arm(saved)
    return path


def plan_motion(panda: Any, grasp2world: np.ndarray, handover2world: np.ndarray, width: float,
                bodies: Mapping[str, int], lift_height_m: float | None = None,
                lift_path_world: np.ndarray | None = None) -> dict[str, Any]:
    """All joint targets of the handover (gripper-frame poses in, joint vectors out); raises
    :class:`MotionPlanningError` when no motion exists. The approach: :func:`plan_approach`; the lift
    ``lift_height_m`` (default: the configured one) straight up, or along the planned ``lift_path_world``
    when it is not straight (:func:`lift_waypoints`)."""
    grasp2world = grasptarget_from_grasp(grasp2world)
    handover2world = grasptarget_from_grasp(handover2world)
    approach, open_each = plan_approach(panda, grasp2world, width, bodies)
    err: MotionPlanningError | None = None
    planned = None if is_straight_lift(lift_path_world) else np.asarray(lift_path_world, float)
    lift_path = None if planned is not None else _direct_lift(panda, approach[-1], grasp2world, lift_height_m)
    if lift_path is None:
        lift_path = lift_waypoints(panda, approach[-1], grasp2world, lift_height_m, planned)
    if _max_step(lift_path) > MAX_LIFT_STEP_RAD:
        # the arm configuration at the grasp cannot go straight up without a joint running into its
        # limit (the IK then jumps to another branch): an arm configuration from another seed may
        for seed in PRE_GRASP_SEEDS:
            try:
                app2, open2 = plan_approach(panda, grasp2world, width, bodies, seeds=(seed,))
                lift2 = lift_waypoints(panda, app2[-1], grasp2world, lift_height_m, planned)
            except MotionPlanningError:
                continue
            if _max_step(lift2) <= MAX_LIFT_STEP_RAD:
                approach, open_each, lift_path = app2, open2, lift2
                break
        else:
            log.info("no arm configuration lifts straight up (joint step %.2f rad); the lift swings the arm",
                     _max_step(lift_path))
    q_lift = lift_path[-1]
    q_hand = None
    for seed in (q_lift, None) + PRE_GRASP_SEEDS:  # seeded by the lift first; the reachability check
        try:                                       # of the handover search solves from the ready pose
            q_hand = panda.ik(handover2world, seed=None if seed is None else np.asarray(seed, float),
                              what="handover pose").q
            break
        except MotionPlanningError as e:
            err = e
    if q_hand is None:
        assert err is not None
        raise err
    return {"approach": approach, "lift": lift_path, "q_lift": q_lift, "q_handover": q_hand, "open_each": open_each,
            "lift_height_m": panda.config.lift_height_m if lift_height_m is None else float(lift_height_m),
            "lift_path_world": planned}


def simulate_handover(
    scene_or_generated: Any,
    grasp_world: Grasp,
    plan: HandoverPlan,
    human_part: str,
    part_points_world: Mapping[str, np.ndarray] | None = None,
    config: SimulationConfig | None = None,
    record: Path | str | None = None,
    *,
    robot_part: str | None = None,
    upright_axis_object: np.ndarray | None = None,
    sharp_parts: Sequence[str] = (),
    lift_path_world: np.ndarray | None = None,
) -> SimulationResult:
    """Execute ``grasp_world`` (a world-frame grasp) and hold the object at ``plan.gripper2world``.

    ``lift_path_world``: the planned lift ((P, 3) offsets of the grasp centre from where the fingers
    closed, world frame, the first 0 -- the pipeline's lift plan among neighbours, grasping.lift); None or
    straight: the lift goes ``lift_height_m`` straight up.

    ``upright_axis_object``: when given, the object's up axis (object frame) must stay within
    ``upright_max_deg`` of world +z at the handover. ``sharp_parts``: parts that must point away from the
    human (``sharp_min_deg``). ``record``: a folder for the PNG strip and GIF of the handover.
    A missing motion (IK or approach collision) is reported as ``failure_cause = "motion_failure"`` with the
    :class:`MotionPlanningError` message in ``message``.
    """
    from llm_handover.simulation import world as W

    t_wall = time.perf_counter()
    cfg = config or SimulationConfig()
    obj_in = as_sim_object(scene_or_generated)
    if not isinstance(grasp_world, Grasp):
        raise InputError(f"grasp_world must be a Grasp, got {type(grasp_world).__name__}")
    if grasp_world.frame != "world":
        raise InputError(
            f"grasp_world.frame is {grasp_world.frame!r}; pass the grasp in the world frame "
            "(grasp.transformed(cam2world, 'world'))"
        )
    human_pts_obj = part_points_object(obj_in, human_part, part_points_world)
    sharp = [s for s in sharp_parts if s not in human_part.split("+")]
    sharp_pts = {s: part_points_object(obj_in, s, part_points_world) for s in sharp
                 if s in obj_in.part_meshes or (part_points_world and s in part_points_world)}
    recorder = None
    if record is not None:
        from llm_handover.simulation.record import FrameRecorder

        recorder = FrameRecorder(cfg, obj_in.cam2world, obj_in.intrinsics)
    colors = {}
    for name in obj_in.part_meshes:
        colors[name] = HUMAN_RGBA if name in human_part.split("+") else ROBOT_RGBA if name == robot_part else OTHER_RGBA
    world = W.build_world(cfg, with_human=recorder is not None)
    try:
        ep = _Episode.start(world, obj_in, cfg, recorder, record, colors, t_wall)
        return _execute(ep, grasp_world, plan, human_pts_obj, sharp_pts, upright_axis_object, lift_path_world)
    finally:
        world.close()


class _Episode:
    """One simulated handover in a built world: the object body, the Panda, the step count and the recorder."""

    def __init__(self, world: Any, obj: SimObject, cfg: SimulationConfig, body: Any, recorder: Any,
                 record: Path | str | None, t_wall: float):
        from llm_handover.simulation.panda import Panda

        self.world, self.obj, self.cfg, self.body = world, obj, cfg, body
        self.c = world.client
        self.recorder, self.record, self.t_wall = recorder, record, t_wall
        self.panda = Panda(world)
        self.sim_steps = 0
        self.settle_deg = 0.0
        self.hold_id: int | None = None
        self.grasp_point_obj = np.zeros(3)
        self.neighbours: list[Any] = []  # the scene's other objects' bodies, and their poses at rest
        self.neighbour_rest: list[np.ndarray] = []
        self.neighbour_at_rest: list[bool] = []  # per neighbour: at rest when the robot started
        self.neighbour_by_phase: dict[str, tuple[float, float]] = {}
        self.carry_check = ""  # cluttered scenes: how the carry cleared the neighbours (simulation/carry.py)
        self.neighbour_touched: dict[str, set[str]] = {}  # phase -> what touched a neighbour ("hand", "object", ...)

    @classmethod
    def start(cls, world: Any, obj: SimObject, cfg: SimulationConfig, recorder: Any, record: Path | str | None,
              colors: Mapping[str, Any], t_wall: float) -> _Episode:
        from llm_handover.simulation import world as W

        body = W.build_object_body(world.client, obj.part_meshes, obj.object2world, cfg, obj.object_class,
                                   com_object=obj.com_object)
        if recorder is not None:
            recorder.attach(body, W.add_part_visuals(world.client, obj.part_meshes, colors))
        ep = cls(world, obj, cfg, body, recorder, record, t_wall)
        ep.neighbours = [W.build_object_body(world.client, nb.part_meshes, nb.object2world, cfg, nb.object_class,
                                             com_object=nb.com_object) for nb in obj.neighbours]
        for nb_body in ep.neighbours:  # the other objects come to rest first (their hull bodies may roll)
            ep.sim_steps += W.settle(world, nb_body, cfg)
        return ep

    def neighbour_motion(self) -> tuple[float, float]:
        """The largest move (m) and turn (deg) of another object since it came to rest."""
        from llm_handover.simulation import world as W

        shift, turn = 0.0, 0.0
        for nb_body, T0, ok in zip(self.neighbours, self.neighbour_rest, self.neighbour_at_rest):
            if not ok:  # already moving when the robot started (fell off the table): not the robot's doing
                continue
            T = W.object_pose(self.c, nb_body)
            shift = max(shift, float(np.linalg.norm(T[:3, 3] - T0[:3, 3])))
            turn = max(turn, rotation_angle_deg(T[:3, :3] @ T0[:3, :3].T))
        return shift, turn

    def mark_neighbours(self, phase: str) -> None:
        """Record the neighbours' largest move and turn so far at the end of ``phase``."""
        if self.neighbours:
            self.neighbour_by_phase[phase] = self.neighbour_motion()

    def watch_neighbours(self, phase: str) -> None:
        """Note what is in contact with a neighbour now: the robot's hand or fingers (``hand``), another of
        its links (``arm``) or the grasped object (``object``)."""
        if not self.neighbours:
            return
        from llm_handover.simulation import world as W

        pb = W.pybullet()
        seen = self.neighbour_touched.setdefault(phase, set())
        for nb_body in self.neighbours:
            for ct in pb.getContactPoints(nb_body.body_id, physicsClientId=self.c):
                other, link = ct[2], ct[4]
                if other == self.panda.robot and link >= 0:  # the fixed base (-1) does not move
                    seen.add("hand" if link >= 7 else "arm")
                elif other == self.body.body_id:
                    # after the grasp, an object no longer between the pads fell: its fall is the drop's
                    # consequence (grasp_slip_drop), not a collision of the robot's motion
                    held = phase in ("approach", "close") or self.slip() <= self.cfg.slip_max_m
                    seen.add("object" if held else "dropped object")

    def neighbour_fields(self) -> dict[str, Any]:
        """The result's neighbour fields: the largest move and turn, per phase, and where the limits broke."""
        shift, turn = self.neighbour_motion()
        lim_m, lim_deg = self.cfg.neighbour_max_shift_m, self.cfg.neighbour_max_turn_deg
        first = next((k for k, (sh, tu) in self.neighbour_by_phase.items() if sh > lim_m or tu > lim_deg), None)
        touched = any(v - {"dropped object"} for v in self.neighbour_touched.values())
        return {"neighbour_shift_m": shift, "neighbour_turn_deg": turn, "n_neighbours": len(self.neighbours),
                "neighbour_by_phase": dict(self.neighbour_by_phase), "neighbour_disturbed_in": first,
                "neighbour_touched_by": {k: tuple(sorted(v)) for k, v in self.neighbour_touched.items() if v},
                "carry_check": self.carry_check, "neighbour_touched": touched,
                "neighbours_not_at_rest": self.neighbour_at_rest.count(False)}

    def run(self, n: int) -> None:
        self.world.step(n)
        self.sim_steps += n

    def capture(self, label: str, scene_camera: bool = False) -> None:
        if self.recorder is not None:
            self.recorder.capture(self.c, label, scene_camera=scene_camera)

    def frames(self) -> Path | None:
        return self.recorder.save(Path(self.record)) if self.recorder is not None else None

    def slip(self) -> float:
        """How far the object point that was between the pads has moved away from them (a rotation about
        the grasp point -- the object pivoting in the grip -- is not slip)."""
        from llm_handover.simulation import world as W

        rel = invert_transform(grasp_from_grasptarget(self.panda.ee_pose())) @ W.object_pose(self.c, self.body)
        return float(np.linalg.norm(rel[:3, :3] @ self.grasp_point_obj + rel[:3, 3]))

    def fail(self, cause: FailureCause, msg: str, retryable: bool = False) -> SimulationResult:
        nb = self.neighbour_fields()
        nb.pop("neighbour_touched")
        return SimulationResult(
            **nb,
            success=False, failure_cause=cause.value, held_s=0.0, clearance_m=float("nan"),
            facing_angle_deg=float("nan"), constraints=(), mass_kg=self.body.mass_kg, message=msg,
            frames_path=self.frames(), sim_time_s=self.sim_steps * self.cfg.time_step,
            wall_time_s=time.perf_counter() - self.t_wall, scene_id=self.obj.scene_id,
            settle_rotation_deg=self.settle_deg, retryable=retryable,
        )


def _place_object(ep: _Episode) -> tuple[np.ndarray, np.ndarray]:
    """Where the object is when the robot starts: ``(object2world now, drift from the seen pose)``."""
    from llm_handover.simulation import world as W

    cfg, obj_in, c, body = ep.cfg, ep.obj, ep.c, ep.body
    hold_id = None
    if cfg.hold_object_until_grasp:
        # the object stays where the camera saw it until the fingers have closed: the simulated body
        # (convex hulls) can rest differently from the real object (a lying knife or spoon rolls
        # 14-33 deg on its hulls), and a real object does not move between perception and grasping
        hold_id = _hold_where_seen(body, None, c)
    else:
        # move the arm out of the way while the object settles
        ep.sim_steps += W.settle(ep.world, body, cfg)
    obj_now = W.object_pose(c, body)
    drift = obj_now @ invert_transform(obj_in.object2world)
    ep.settle_deg = rotation_angle_deg(drift)
    if hold_id is None and 0 < cfg.hold_if_settle_deg < ep.settle_deg:
        # the hull body came to rest far from the seen pose (a lying spoon rolls on its hulls): a real
        # object stays where the camera saw it, so it is put back there and held until the grasp
        hold_id = _hold_where_seen(body, obj_in.object2world, c)
        drift = np.eye(4)
    ep.hold_id = hold_id
    ep.neighbour_rest = [W.object_pose(c, nb_body) for nb_body in ep.neighbours]
    # a neighbour still moving after settling (one placed over the table's edge falls off it) is left out
    # of the neighbour measurements: whatever it does is not the robot's doing
    pb = W.pybullet()
    ep.neighbour_at_rest = [float(np.linalg.norm(pb.getBaseVelocity(b.body_id, physicsClientId=c)[0]))
                            <= NEIGHBOUR_REST_SPEED_M_S for b in ep.neighbours]
    if not all(ep.neighbour_at_rest):
        log.info("%d neighbour(s) not at rest when the robot starts (off the table?): not measured",
                 ep.neighbour_at_rest.count(False))
    return obj_now, drift


def _approach_and_close(ep: _Episode, motion: Mapping[str, Any], obj_now: np.ndarray) -> SimulationResult | None:
    """Approach along +z through the checked waypoints and close; a failure when a finger misses."""
    from llm_handover.simulation import world as W

    cfg, panda, c, body = ep.cfg, ep.panda, ep.c, ep.body
    dt = cfg.time_step
    panda.set_arm(motion["approach"][0])
    panda.set_fingers(motion["open_each"])
    panda.command_arm(motion["approach"][0])
    panda.command_fingers_position(motion["open_each"])
    wps = motion["approach"]
    watch = max(1, int(round(NEIGHBOUR_WATCH_S / dt)))
    n_app = max(1, int(cfg.approach_s / dt))
    for i in range(n_app):
        k = (i + 1) / n_app * (len(wps) - 1)
        j = min(int(k), len(wps) - 2)
        q = wps[j] + (wps[j + 1] - wps[j]) * (k - j)
        panda.command_arm(q)
        ep.run(1)
        if i % watch == 0:
            ep.watch_neighbours("approach")
    panda.command_arm(wps[-1])
    ep.run(int(0.1 / dt))
    ep.mark_neighbours("approach")
    ep.capture("grasp")
    panda.command_grip(cfg.grasp_force_n(body.mass_kg))
    n_close = max(1, int(cfg.close_s / dt))
    for i in range(0, n_close, watch):
        ep.run(min(watch, n_close - i))
        ep.watch_neighbours("close")
    if ep.hold_id is not None:  # released: from here on only the fingers hold it
        W.pybullet().removeConstraint(ep.hold_id, physicsClientId=c)
        ep.run(max(1, int(0.05 / dt)))
    ep.mark_neighbours("close")
    grip_obj2gripper = invert_transform(grasp_from_grasptarget(panda.ee_pose())) @ W.object_pose(c, body)
    left, right = panda.finger_contacts(body.body_id)
    if left == 0 or right == 0:
        # retryable when the closing left the object where it rested (the next grasp, planned on the
        # same perception, then meets the same scene)
        after = W.object_pose(c, body)
        shift_m = float(np.linalg.norm(after[:3, 3] - obj_now[:3, 3]))
        turn_deg = rotation_angle_deg(after[:3, :3] @ obj_now[:3, :3].T)
        still = shift_m <= cfg.retry_max_shift_m and turn_deg <= cfg.retry_max_turn_deg
        return ep.fail(FailureCause.GRASP_SLIP_DROP,
                       f"after closing, the {'left' if left == 0 else 'right'} finger does not touch the object"
                       + (f" (it did not move: {shift_m * 1000:.0f} mm, {turn_deg:.0f} deg; another grasp can be tried)"
                          if still else f" (it moved {shift_m * 1000:.0f} mm, {turn_deg:.0f} deg)"),
                       retryable=still)
    ep.grasp_point_obj = invert_transform(grip_obj2gripper)[:3, 3]
    return None


def _lift_carry_hold(ep: _Episode, motion: Mapping[str, Any]) -> tuple[float, dict[str, float]]:
    """Lift, carry to the handover pose (joint space, minimum jerk) and hold: ``(held_s, slip by phase)``."""
    cfg, panda, body = ep.cfg, ep.panda, ep.body
    dt = cfg.time_step
    phase_slip: dict[str, float] = {}
    # (the lift time-scaled to the Panda's joint velocity limits; the carry with carry_velocity_limited)
    lift_path = motion["lift"]
    watch = max(1, int(round(NEIGHBOUR_WATCH_S / dt)))
    for i, q in enumerate(_path_interp(lift_path, max(1, int(timed_duration(lift_path, cfg.lift_s) / dt)))):
        panda.command_arm(q)
        ep.run(1)
        if i % watch == 0:
            ep.watch_neighbours("lift")
    phase_slip["lift"] = ep.slip()
    ep.mark_neighbours("lift")
    ep.capture("lift")
    carry = [motion["q_lift"], motion["q_handover"]]
    carry_time = timed_duration(carry, cfg.carry_s) if cfg.carry_velocity_limited else cfg.carry_s
    n_carry = max(1, int(carry_time / dt))
    for i, q in enumerate(_interp(motion["q_lift"], motion["q_handover"], n_carry)):
        panda.command_arm(q)
        ep.run(1)
        if i % watch == 0:
            ep.watch_neighbours("carry")
        if i == n_carry // 2:
            ep.capture("carry")
    phase_slip["carry"] = ep.slip()
    ep.mark_neighbours("carry")
    ep.run(int(0.15 / dt))  # settle at the handover pose
    phase_slip["handover"] = ep.slip()
    ep.capture("handover")
    held = 0.0
    n_hold = max(1, int(cfg.hold_s / dt))
    check_every = max(1, int(0.1 / dt))
    lost = False
    for i in range(0, n_hold, check_every):
        ep.run(min(check_every, n_hold - i))
        l, r = panda.finger_contacts(body.body_id)
        if (l == 0 and r == 0) or ep.slip() > cfg.slip_max_m:
            lost = True
            break
        held = min(cfg.hold_s, (i + check_every) * dt)
    if ep.slip() > cfg.slip_max_m and not lost:
        lost = True
    if not lost:  # the whole hold ran (the step count rounds hold_s / dt down)
        held = cfg.hold_s
    phase_slip["hold"] = ep.slip()
    ep.mark_neighbours("hold")
    ep.capture("hold")
    return held, phase_slip


def _execute(ep: _Episode, grasp_world: Grasp, plan: HandoverPlan, human_pts_obj: np.ndarray,
             sharp_pts: Mapping[str, np.ndarray], upright_axis_object: np.ndarray | None,
             lift_path_world: np.ndarray | None = None) -> SimulationResult:
    """Plan the motion, execute it, measure the handover at the end of the hold and judge it."""
    from llm_handover.simulation import world as W

    cfg = ep.cfg
    obj_now, drift = _place_object(ep)
    grasp2world = drift @ grasp_world.pose
    ep.capture("scene", scene_camera=True)
    bodies = {"table": ep.world.table_id, "object": ep.body.body_id,
              **{f"neighbour {nb.instance_id} ({nb.object_class})": b.body_id
                 for nb, b in zip(ep.obj.neighbours, ep.neighbours)}}
    # the planned lift, moved with the object's drift from the seen pose (a rotation of the offsets)
    lift_path = None if lift_path_world is None else np.asarray(lift_path_world, float) @ drift[:3, :3].T
    try:
        motion = plan_motion(ep.panda, grasp2world, np.asarray(plan.gripper2world), grasp_world.width, bodies,
                             lift_path_world=lift_path)
        if ep.neighbours:
            from llm_handover.simulation.carry import carry_over_neighbours

            motion = carry_over_neighbours(ep, motion, grasp2world, np.asarray(plan.gripper2world),
                                           grasp_world.width, bodies, obj_now)
            planned = motion.get("lift_path_world")
            ep.carry_check = motion["carry_check"] + ("" if planned is None else
                                                      f"; planned lift slides {np.linalg.norm(planned[-1, :2]) * 1e3:.0f} mm")
    except MotionPlanningError as e:
        log.info("motion failure: %s", e)
        return ep.fail(FailureCause.MOTION_FAILURE, str(e))
    failed = _approach_and_close(ep, motion, obj_now)
    if failed is not None:
        return failed
    held, phase_slip = _lift_carry_hold(ep, motion)
    # measurements at the end of the hold
    receive = cfg.receive_point()
    human_center_obj = human_pts_obj.mean(axis=0)
    obj_T = W.object_pose(ep.c, ep.body)
    ee = grasp_from_grasptarget(ep.panda.ee_pose())
    hand = ep.panda.link_pose(8)
    fingers = [ep.panda.link_pose(9), ep.panda.link_pose(10)]
    human_world = transform_points(obj_T, human_pts_obj)
    clearance = gripper_clearance(human_world, hand, fingers)
    to_human = receive - ee[:3, 3]
    human_center_world = obj_T[:3, :3] @ human_center_obj + obj_T[:3, 3]
    facing = angle_between_deg(human_center_world - ee[:3, 3], to_human)
    checks: list[ConstraintCheck] = []
    if upright_axis_object is not None:
        up = obj_T[:3, :3] @ np.asarray(upright_axis_object, float)
        tilt = angle_between_deg(up, [0.0, 0.0, 1.0])
        checks.append(ConstraintCheck("upright", tilt <= cfg.upright_max_deg, tilt, cfg.upright_max_deg))
    for s, pts in sharp_pts.items():
        s_center = obj_T[:3, :3] @ pts.mean(axis=0) + obj_T[:3, 3]
        ang = angle_between_deg(s_center - human_center_world, receive - human_center_world)
        checks.append(ConstraintCheck(f"sharp_away:{s}", ang >= cfg.sharp_min_deg, ang, cfg.sharp_min_deg))
    nb = ep.neighbour_fields()
    nb_shift, nb_turn = nb["neighbour_shift_m"], nb["neighbour_turn_deg"]
    m = HandoverMeasurements(
        reached=True, held_s=held, slip_m=ep.slip(),
        clearance_m=clearance, facing_angle_deg=facing, constraints=tuple(checks),
        neighbour_shift_m=nb_shift, neighbour_turn_deg=nb_turn, neighbour_touched=nb.pop("neighbour_touched"),
    )
    ok, cause = judge_handover(m, cfg)
    msg = "" if ok else _explain(cause, m, cfg)
    if cause is FailureCause.NEIGHBOUR_DISTURBED and nb["neighbour_disturbed_in"]:
        by = nb["neighbour_touched_by"].get(nb["neighbour_disturbed_in"])
        msg += f", during the {nb['neighbour_disturbed_in']}" + (f" (touched by the {'/'.join(by)})" if by else "")
    if cause is FailureCause.GRASP_SLIP_DROP:
        lost_in = next((k for k, v in phase_slip.items() if v > cfg.slip_max_m), None)
        if lost_in is not None:
            msg += f", lost during the {lost_in}"
    return SimulationResult(
        success=ok, failure_cause=None if cause is None else cause.value, held_s=m.held_s,
        clearance_m=clearance, facing_angle_deg=facing, constraints=tuple(checks), slip_m=m.slip_m,
        mass_kg=ep.body.mass_kg, message=msg, frames_path=ep.frames(), sim_time_s=ep.sim_steps * cfg.time_step,
        wall_time_s=time.perf_counter() - ep.t_wall, scene_id=ep.obj.scene_id, settle_rotation_deg=ep.settle_deg,
        slip_by_phase_m=phase_slip, **nb,
    )


def _explain(cause: FailureCause | None, m: HandoverMeasurements, cfg: SimulationConfig) -> str:
    if cause is FailureCause.NEIGHBOUR_DISTURBED:
        return (f"another object of the scene moved {m.neighbour_shift_m * 1000:.0f} mm / turned "
                f"{m.neighbour_turn_deg:.0f} deg (limits {cfg.neighbour_max_shift_m * 1000:.0f} mm, "
                f"{cfg.neighbour_max_turn_deg:.0f} deg)")
    if cause is FailureCause.GRASP_SLIP_DROP:
        return f"object held {m.held_s:.2f} s of {cfg.held_min_s:.1f} s (slip {m.slip_m * 1000:.0f} mm)"
    if cause is FailureCause.HUMAN_PART_BLOCKED:
        return f"human part only {m.clearance_m * 1000:.0f} mm from the gripper (< {cfg.clearance_min_m * 1000:.0f} mm)"
    if cause is FailureCause.ORIENTATION:
        bad = [f"{c.name} {c.value_deg:.0f} deg (limit {c.limit_deg:.0f})" for c in m.constraints if not c.satisfied]
        if m.facing_angle_deg > cfg.facing_max_deg:
            bad.insert(0, f"human part faces {m.facing_angle_deg:.0f} deg off the human (limit {cfg.facing_max_deg:.0f})")
        return "; ".join(bad)
    return ""
