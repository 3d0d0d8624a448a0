"""The PyBullet work cell: headless client, table, Panda, the object as one rigid body, human marker.

``pybullet`` prints a banner on file descriptor 1 when imported; it is imported lazily here, with fd 1
redirected, so ``llm-handover run --json`` keeps stdout pure JSON and importing the package stays free.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from dataclasses import dataclass
from typing import Any, Iterator, Mapping

import numpy as np

from llm_handover.core.geometry import cast_rays, points_in_convex_hull
from llm_handover.core.transforms import check_transform
from llm_handover.errors import BackendUnavailableError, InputError, SimulationError
from llm_handover.simulation.config import SimulationConfig

log = logging.getLogger(__name__)

_PB: Any = None


@contextlib.contextmanager
def _stdout_to_stderr() -> Iterator[None]:
    """Redirect OS-level fd 1 to fd 2 (C code writes there directly, bypassing sys.stdout)."""
    try:
        sys.stdout.flush()
    except Exception:  # pragma: no cover - closed stdout
        pass
    try:
        saved = os.dup(1)
    except OSError:  # pragma: no cover - no fd 1
        yield
        return
    try:
        os.dup2(2, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def pybullet() -> Any:
    """The ``pybullet`` module, imported on first use with its banner kept off stdout."""
    global _PB
    if _PB is None:
        try:
            with _stdout_to_stderr():
                import pybullet as pb
        except ImportError as e:  # pragma: no cover - pybullet is a declared dependency
            raise BackendUnavailableError(
                f"simulation needs pybullet ({e}); install it with `python3 -m pip install pybullet`"
            ) from None
        _PB = pb
    return _PB


def panda_urdf_path() -> str:
    try:
        import pybullet_data
    except ImportError:  # pragma: no cover
        raise BackendUnavailableError("pybullet_data is missing; reinstall pybullet") from None
    path = os.path.join(pybullet_data.getDataPath(), "franka_panda", "panda.urdf")
    if not os.path.exists(path):  # pragma: no cover
        raise BackendUnavailableError(f"{path} not found; this pybullet_data has no Franka Panda model")
    return path


# ------------------------------------------------------------------------------------------ object body
@dataclass(frozen=True)
class ObjectBody:
    """The object in the simulation. ``com_object``: centre of mass in the object frame."""

    body_id: int
    mass_kg: float
    com_object: np.ndarray
    part_names: tuple[str, ...]


_PIECES_CACHE: dict[tuple, list[np.ndarray]] = {}


def convex_pieces(mesh: Any) -> list[np.ndarray]:
    """:func:`_convex_pieces`, memoised on the mesh's vertex and face bytes (the same object is simulated
    several times in an evaluation)."""
    import hashlib

    h = hashlib.sha1(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    key = (h.hexdigest(),)
    if key not in _PIECES_CACHE:
        if len(_PIECES_CACHE) > 256:
            _PIECES_CACHE.clear()
        _PIECES_CACHE[key] = _convex_pieces(mesh)
    return _PIECES_CACHE[key]


def _convex_pieces(mesh: Any, max_pieces: int = 6, concave_pieces: int = 20) -> list[np.ndarray]:
    """Convex-hull vertex arrays approximating a part mesh (a cheap convex decomposition).

    One hull per connected component (largest first); a concave component (more than 12 % of the
    points inside its hull see out of it: a mug's or pan's inside, a handle loop) is split into
    ``concave_pieces`` spatial clusters of its faces (k-means on face centres), each replaced by its hull
    (flat clusters thickened to 3 mm plates), so a finger can go inside a mug's rim.
    """
    import trimesh
    from scipy.spatial import QhullError

    verts = np.asarray(mesh.vertices, float)
    if len(verts) < 4:
        raise InputError(f"part mesh has {len(verts)} vertices; a part needs a 3-D mesh with >= 4 vertices")
    pieces: list[np.ndarray] = []
    comps = mesh.split(only_watertight=False) if len(mesh.faces) else [mesh]  # scipy's connected components
    comps = sorted(comps, key=lambda m: -len(m.vertices)) or [mesh]
    rest = comps[max_pieces:]
    comps = comps[:max_pieces]
    if rest:  # many small components (a toothbrush's tufts, rivets): hulls of spatial groups of them, so
        # the body still rests on them (dropping them tipped toothbrushes lying on their bristles)
        comps += _grouped_components(rest, max_groups=max_pieces)
    for comp in comps:
        v = np.asarray(comp.vertices, float)
        if len(v) < 4 or np.linalg.matrix_rank(v - v.mean(0), tol=1e-6) < 3:
            continue
        groups = [v]
        if len(comp.faces) >= 4 * concave_pieces and _concave_fraction(comp) > 0.12:
            groups = _cluster_face_vertices(comp, concave_pieces)
        for g in groups:
            if len(g) < 3:
                continue
            g = _thicken_if_flat(g)
            try:
                pieces.append(np.asarray(trimesh.convex.convex_hull(g).vertices, float))
            except (QhullError, ValueError):  # pragma: no cover - degenerate point set
                pieces.append(g)
    if not pieces:
        pieces.append(verts)
    return pieces


def _grouped_components(comps: list, max_groups: int) -> list:
    """Merge small mesh components into at most ``max_groups`` spatial groups (k-means on their centres);
    each group becomes one point set whose hull stands in for the components."""
    import trimesh
    from scipy.cluster.vq import kmeans2

    centres = np.array([np.asarray(c.vertices, float).mean(0) for c in comps])
    k = min(max_groups, len(comps))
    if k <= 1:
        labels = np.zeros(len(comps), int)
    else:
        _, labels = kmeans2(centres, k, seed=0, minit="++")
    out = []
    for i in range(k):
        members = [c for c, lab in zip(comps, labels) if lab == i]
        if members:
            out.append(trimesh.Trimesh(np.vstack([np.asarray(c.vertices, float) for c in members]), process=False))
    return out


def _concave_fraction(mesh: Any, n: int = 160, seed: int = 0) -> float:
    """Fraction of points inside a mesh's convex hull that see out of the mesh along an axis direction
    (a mug's or pan's inside, a handle loop's hole): 0 for a solid convex part. Works on open meshes."""

    hull = mesh.convex_hull
    rng = np.random.default_rng(seed)
    lo, hi = hull.bounds
    pts = rng.uniform(lo, hi, size=(n * 3, 3))
    pts = pts[points_in_convex_hull(hull.vertices, hull.faces, hull.face_normals, pts)][:n]
    if len(pts) < 10:
        return 0.0
    dirs = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    origins = np.repeat(pts, len(dirs), axis=0)
    rays = np.tile(dirs, (len(pts), 1))
    hit = cast_rays(mesh.vertices, mesh.faces, origins, rays)[1] >= 0
    escapes = (~hit.reshape(len(pts), len(dirs))).any(axis=1)
    return float(escapes.mean())


def _thicken_if_flat(v: np.ndarray, half_thickness: float = 0.0015) -> np.ndarray:
    """A flat (or linear) point set gets +-``half_thickness`` along its thinnest direction, so its hull
    is a thin solid plate instead of a degenerate polygon."""
    c = v - v.mean(0)
    _, s, vt = np.linalg.svd(c, full_matrices=False)
    if len(s) == 3 and s[2] > 1e-5 * max(s[0], 1e-12) and np.ptp(c @ vt[2]) > 2 * half_thickness:
        return v
    n = vt[-1]
    return np.vstack([v + half_thickness * n, v - half_thickness * n])


def _cluster_face_vertices(mesh: Any, k: int) -> list[np.ndarray]:
    """Vertices of ``k`` spatially compact face clusters (seeded k-means on face centres)."""
    from scipy.cluster.vq import kmeans2

    faces = np.asarray(mesh.faces)
    v = np.asarray(mesh.vertices, float)
    centres = v[faces].mean(axis=1)
    _, labels = kmeans2(centres, k, seed=0, minit="++")
    out = []
    for i in range(k):
        f = faces[labels == i]
        if len(f):
            out.append(v[np.unique(f.ravel())])
    return out


def _hull_volume(vertices: np.ndarray) -> float:
    from scipy.spatial import ConvexHull, QhullError

    try:
        return float(ConvexHull(vertices).volume)
    except (QhullError, ValueError):
        ext = vertices.max(0) - vertices.min(0)
        return float(np.prod(np.maximum(ext, 1e-3)))


def build_object_body(
    client: int,
    part_meshes: Mapping[str, Any],
    object2world: np.ndarray,
    config: SimulationConfig,
    object_class: str | None = None,
    colors: Mapping[str, tuple[float, float, float, float]] | None = None,
    visual: bool = False,
    com_object: np.ndarray | None = None,
) -> ObjectBody:
    """One rigid body from per-part meshes (object frame): a compound of per-part convex hulls.

    Mass = effective class density x total hull volume, clipped to ``[min_mass_kg, max_mass_kg]``; the
    centre of mass is ``com_object`` when given (e.g. the dataset model's, which its resting poses were
    computed with), else the volume-weighted mean of the hull centroids.
    """
    pb = pybullet()
    if not part_meshes:
        raise InputError("part_meshes is empty; the object needs at least one part mesh (object frame)")
    object2world = check_transform(object2world, "object2world")
    pieces: list[tuple[str, np.ndarray]] = []
    for name, mesh in part_meshes.items():
        for v in convex_pieces(mesh):
            pieces.append((name, v))
    vols = np.array([_hull_volume(v) for _, v in pieces])
    cents = np.array([v.mean(axis=0) for _, v in pieces])
    com = (vols[:, None] * cents).sum(0) / max(vols.sum(), 1e-12)
    if com_object is not None:
        com = np.asarray(com_object, float).reshape(3)
    mass = float(np.clip(config.density_of(object_class) * vols.sum(), config.min_mass_kg, config.max_mass_kg))
    col = _compound_collision_shape(pb, client, [v for _, v in pieces])
    vis = -1
    R = object2world[:3, :3]
    com_world = object2world[:3, 3] + R @ com
    body = pb.createMultiBody(
        baseMass=mass,
        baseCollisionShapeIndex=col,
        baseVisualShapeIndex=vis,
        basePosition=com_world.tolist(),
        baseOrientation=quat_from_matrix(R),
        baseInertialFramePosition=com.tolist(),
        physicsClientId=client,
    )
    pb.changeDynamics(
        body, -1, lateralFriction=config.object_friction, spinningFriction=config.object_spinning_friction,
        rollingFriction=config.object_rolling_friction,
        physicsClientId=client,
    )
    # createMultiBody places the base link frame (not the COM) at basePosition; put the object frame back.
    set_object_pose(client, body, com, object2world)
    return ObjectBody(body_id=body, mass_kg=mass, com_object=com, part_names=tuple(part_meshes))


def _compound_collision_shape(pb: Any, client: int, hulls: list[np.ndarray]) -> int:
    """One collision shape made of convex hulls: an OBJ with one object per hull (PyBullet turns each
    object of a mesh file into a convex hull of a compound shape); the file is deleted once loaded."""
    import tempfile

    from scipy.spatial import ConvexHull, QhullError

    lines: list[str] = []
    offset = 1
    for i, v in enumerate(hulls):
        try:
            faces = ConvexHull(v).simplices
        except QhullError:  # degenerate (flat) piece: thicken it slightly
            v = np.vstack([v, v + 1e-4 * np.ones(3)])
            faces = ConvexHull(v, qhull_options="QJ").simplices
        lines.append(f"o piece_{i}")
        lines.extend(f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v)
        lines.extend(f"f {a + offset} {b + offset} {c + offset}" for a, b, c in faces)
        offset += len(v)
    with tempfile.TemporaryDirectory(prefix="llmh_sim_") as tmp:
        path = os.path.join(tmp, "object_hulls.obj")
        with open(path, "w") as f:
            f.write("\n".join(lines) + "\n")
        col = pb.createCollisionShape(pb.GEOM_MESH, fileName=path, physicsClientId=client)
    if col < 0:  # pragma: no cover
        raise SimulationError("PyBullet could not build the object's collision shape from its part hulls")
    return col


def add_part_visuals(
    client: int, part_meshes: Mapping[str, Any], colors: Mapping[str, tuple[float, float, float, float]] | None
) -> dict[str, int]:
    """Visual-only, collision-free bodies, one per part (moved with the object when rendering)."""
    pb = pybullet()
    out = {}
    for name, mesh in part_meshes.items():
        rgba = list((colors or {}).get(name, (0.7, 0.7, 0.7, 1.0)))
        vis = pb.createVisualShape(
            pb.GEOM_MESH, vertices=np.asarray(mesh.vertices, float).tolist(),
            indices=np.asarray(mesh.faces, int).ravel().tolist(), rgbaColor=rgba, physicsClientId=client,
        )
        if vis >= 0:
            out[name] = pb.createMultiBody(0, -1, vis, [0, 0, -10], physicsClientId=client)
    return out


def set_object_pose(client: int, body: int, com_object: np.ndarray, object2world: np.ndarray) -> None:
    pb = pybullet()
    R = object2world[:3, :3]
    com_world = object2world[:3, 3] + R @ com_object
    pb.resetBasePositionAndOrientation(body, com_world.tolist(), quat_from_matrix(R), physicsClientId=client)


def object_pose(client: int, obj: ObjectBody) -> np.ndarray:
    """``object2world`` of the body now (PyBullet reports the COM frame; shift back to the object frame)."""
    pb = pybullet()
    pos, quat = pb.getBasePositionAndOrientation(obj.body_id, physicsClientId=client)
    R = matrix_from_quat(quat)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(pos) - R @ obj.com_object
    return T


def settle(world: "World", obj: ObjectBody, config: SimulationConfig) -> int:
    """Let the object come to rest: at least ``settle_s``, then in 0.05 s chunks until it moves slower
    than 2 mm/s and 0.02 rad/s, at most ``settle_max_s``. Returns the number of steps taken."""
    pb = pybullet()
    dt = config.time_step
    n = max(1, int(round(config.settle_s / dt)))
    world.step(n)
    chunk = max(1, int(round(0.05 / dt)))
    while n * dt < config.settle_max_s:
        v, w = pb.getBaseVelocity(obj.body_id, physicsClientId=world.client)
        if np.linalg.norm(v) < 0.002 and np.linalg.norm(w) < 0.02:
            break
        world.step(chunk)
        n += chunk
    return n


# ------------------------------------------------------------------------------------------ quaternions
def quat_from_matrix(R: np.ndarray) -> list[float]:
    """PyBullet quaternion (x, y, z, w) of a rotation matrix."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(np.asarray(R, float)).as_quat().tolist()


def matrix_from_quat(q: Any) -> np.ndarray:
    return np.asarray(pybullet().getMatrixFromQuaternion(q), float).reshape(3, 3)


# ------------------------------------------------------------------------------------------ the cell
@dataclass
class World:
    """A connected PyBullet client with the table, the robot and (optionally) the human marker."""

    client: int
    table_id: int
    robot_id: int
    config: SimulationConfig
    human_ids: tuple[int, ...] = ()

    def close(self) -> None:
        pb = pybullet()
        try:
            pb.disconnect(physicsClientId=self.client)
        except Exception:  # pragma: no cover - already gone
            pass

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def step(self, n: int = 1) -> None:
        pb = pybullet()
        for _ in range(n):
            pb.stepSimulation(physicsClientId=self.client)


def connect(config: SimulationConfig) -> int:
    pb = pybullet()
    with _stdout_to_stderr():
        client = pb.connect(pb.DIRECT)
    if client < 0:  # pragma: no cover
        raise SimulationError("could not start a headless PyBullet client (p.connect(p.DIRECT) failed)")
    pb.setGravity(0, 0, -9.81, physicsClientId=client)
    pb.setPhysicsEngineParameter(
        fixedTimeStep=config.time_step, numSolverIterations=config.solver_iterations, physicsClientId=client
    )
    return client


def build_world(config: SimulationConfig, with_human: bool = False) -> World:
    """Connect headless and load the table (top at z = 0), the Panda and, for rendering, the human."""
    pb = pybullet()
    client = connect(config)
    try:
        sx, sy = config.table_size_xy
        th = 0.04
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[sx / 2, sy / 2, th / 2], physicsClientId=client)
        vis = pb.createVisualShape(
            pb.GEOM_BOX, halfExtents=[sx / 2, sy / 2, th / 2], rgbaColor=[0.55, 0.42, 0.3, 1], physicsClientId=client
        )
        cx, cy = config.table_center_xy
        table = pb.createMultiBody(0, col, vis, [cx, cy, -th / 2], physicsClientId=client)
        pb.changeDynamics(table, -1, lateralFriction=0.6, physicsClientId=client)
        base = config.base2world
        with _stdout_to_stderr():
            robot = pb.loadURDF(
                panda_urdf_path(),
                base[:3, 3].tolist(),
                quat_from_matrix(base[:3, :3]),
                useFixedBase=True,
                physicsClientId=client,
            )
        human_ids: tuple[int, ...] = ()
        if with_human:
            human_ids = _human_marker(client, config)
        return World(client=client, table_id=table, robot_id=robot, config=config, human_ids=human_ids)
    except Exception:
        pb.disconnect(physicsClientId=client)
        raise


def _human_marker(client: int, config: SimulationConfig) -> tuple[int, ...]:
    """Visual-only human: a torso capsule at ``human_xyz`` and a hand sphere at the receive point."""
    pb = pybullet()
    hx, hy, _ = config.human_xyz
    torso = pb.createVisualShape(pb.GEOM_CAPSULE, radius=0.18, length=0.7, rgbaColor=[0.9, 0.75, 0.6, 1],
                                 physicsClientId=client)
    head = pb.createVisualShape(pb.GEOM_SPHERE, radius=0.11, rgbaColor=[0.9, 0.75, 0.6, 1], physicsClientId=client)
    hand = pb.createVisualShape(pb.GEOM_SPHERE, radius=0.04, rgbaColor=[0.95, 0.6, 0.5, 1], physicsClientId=client)
    ids = [
        pb.createMultiBody(0, -1, torso, [hx, hy, 0.35], physicsClientId=client),
        pb.createMultiBody(0, -1, head, [hx, hy, 0.90], physicsClientId=client),
        pb.createMultiBody(0, -1, hand, config.receive_point().tolist(), physicsClientId=client),
    ]
    return tuple(ids)
