"""Scene generation: object model -> resting pose -> camera -> RGB-D render + ground truth.

Public API (re-exported by :mod:`llm_handover.datasets`):

* :func:`make_scene` ``(object_class, instance=0, pose=0, seed=0) -> GeneratedScene`` — one synthetic
  scene in memory (~0.08 CPU-s once the process has its tables), deterministic in its arguments.
* :func:`render_model` ``(model, pose=0, seed=0, ...)`` — the same for any :class:`ObjectModel`
  (procedural or imported with :func:`llm_handover.datasets.importer.import_mesh`).
* :func:`write_generated_scene` ``(gs, scene_dir)`` — writes the scene-directory layout plus
  ``meshes/<part>.ply`` (object frame) and ``gt_points.npz``.
* :func:`generate_dataset` ``(out_dir, classes=None, instances=5, poses=3, seed=0, workers=None)`` —
  the whole dataset plus ``index.json``; returns the scene folders.
"""

from __future__ import annotations

import json
import logging
import multiprocessing as mp
import os
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from llm_handover.core.progress import progress as progress_bar
from llm_handover.core.catalog import CLASS_PARTS, CLASSES
from llm_handover.core.types import CameraIntrinsics, Mask, RGBDFrame
from llm_handover.datasets import poses as P
from llm_handover.datasets import render as R
from llm_handover.datasets.fastpng import write_png
from llm_handover.datasets.shapes import ObjectModel, build_model
from llm_handover.errors import InputError
from llm_handover.io.scene import Scene, write_dataset_index

log = logging.getLogger(__name__)

GENERATOR_VERSION = "1"
#: A part counts as visible when at least this many pixels of it are seen.
MIN_VISIBLE_PIXELS = 20
#: Points sampled on the surface of all parts together (each part gets at least MIN_POINTS_PER_PART).
GT_POINTS_TOTAL = 4000
MIN_POINTS_PER_PART = 300


#: class -> (object-frame direction that should point down in pose 0, max distinct resting groups).
#: Upright objects stand in pose 0; a pan or a stapler only rests on its base (poses differ in yaw and view).
POSE_PREFERENCES: dict[str, tuple[tuple[float, float, float] | None, int | None]] = {
    "mug": ((0, 0, -1), 2),
    "bottle": ((0, 0, -1), 2),
    "spraying bottle": ((0, 0, -1), 2),
    "pan": ((0, 0, -1), 1),
    "stapler": ((0, 0, -1), 1),
    "knife": (None, 2),  # on either flat side, never on its spine
}


@dataclass(frozen=True)
class GeneratedScene:
    """One generated scene in memory.

    ``scene``: the :class:`llm_handover.io.scene.Scene` (frame with noisy depth, GT object and part
    masks, meta). ``part_meshes``: part -> mesh in the OBJECT frame; ``object2world`` places them.
    ``gt_points_world`` (N, 3) / ``gt_labels`` (N,) index into ``gt_label_names``; ``gt_visible`` (N,)
    says which points the camera sees. ``depth_clean_m``: the noise-free z-depth. ``part_label_image``:
    (H, W) int, -1 background/table, else the index of the part in ``gt_label_names``.
    """

    scene: Scene
    part_meshes: dict[str, trimesh.Trimesh]
    object2world: np.ndarray
    gt_points_world: np.ndarray
    gt_labels: np.ndarray
    gt_label_names: tuple[str, ...]
    gt_visible: np.ndarray
    depth_clean_m: np.ndarray
    part_label_image: np.ndarray
    model: ObjectModel

    @property
    def meta(self) -> dict[str, Any]:
        return dict(self.scene.meta)

    @property
    def cam2world(self) -> np.ndarray:
        return np.asarray(self.scene.frame.cam2world)

    def sim_object(self):
        """The object as the simulation builds it (:class:`llm_handover.simulation.SimObject`): its part
        meshes, pose, centre of mass and upright axis (a generated scene's canonical pose is upright)."""
        from llm_handover.simulation import SimObject

        meta, frame = self.meta, self.scene.frame
        try:
            com = np.asarray(self.model.center_of_mass(), float)
        except Exception:  # pragma: no cover - fall back to the hulls' centroid
            com = None
        return SimObject(
            part_meshes=dict(self.part_meshes), object2world=np.asarray(self.object2world, float),
            object_class=meta.get("object"),
            cam2world=None if frame.cam2world is None else np.asarray(frame.cam2world),
            intrinsics=frame.intrinsics, scene_id=str(meta.get("id") or self.scene.name), com_object=com,
            up_object=np.array([0.0, 0.0, 1.0]),
        )


# ------------------------------------------------------------------------------------------------ seeds
def _key(text: str) -> int:
    return zlib.crc32(text.encode("utf-8")) & 0x7FFFFFFF


def check_class(object_class: str) -> str:
    if object_class not in CLASS_PARTS:
        raise InputError(f"unknown object class {object_class!r}; choose one of: {', '.join(CLASSES)}")
    return object_class


def scene_id(object_class: str, instance: int, pose: int) -> str:
    return f"{object_class.replace(' ', '_')}_{instance:02d}_p{pose}"


@lru_cache(maxsize=32)
def instance_model(object_class: str, instance: int = 0, seed: int = 0) -> ObjectModel:
    """The procedural model of one instance (cached: the poses of an instance share it)."""
    check_class(object_class)
    rng = np.random.default_rng([int(seed), _key(object_class), int(instance), 1])
    return build_model(object_class, rng)


def _model_poses(model: ObjectModel) -> list[P.RestingPose]:
    cached = getattr(model, "_resting_poses", None)
    if cached is None:
        verts = model.all_vertices()
        size = float(np.linalg.norm(np.ptp(verts, axis=0)))
        grid = max(size / 60.0, 1e-4)  # a coarser hull: fewer, equally valid resting facets
        verts = np.unique(np.round(verts / grid), axis=0) * grid
        hull = trimesh.convex.convex_hull(verts)
        prefer, max_groups = POSE_PREFERENCES.get(model.object_class, (None, None))
        cached = P.resting_poses(hull, model.center_of_mass(), prefer_down=prefer, max_groups=max_groups)
        model._resting_poses = cached  # type: ignore[attr-defined]
    return cached


def _model_part_meshes(model: ObjectModel) -> tuple[dict[str, trimesh.Trimesh], np.ndarray]:
    """Part name -> merged part mesh, and their areas (cached on the model: poses share them)."""
    cached = getattr(model, "_part_meshes_cache", None)
    if cached is None:
        meshes = model.part_meshes()
        areas = np.array([max(meshes[n].area, 1e-9) for n in model.parts])
        cached = (meshes, areas)
        model._part_meshes_cache = cached  # type: ignore[attr-defined]
    return dict(cached[0]), cached[1]


# ------------------------------------------------------------------------------------------------ render
def render_model(
    model: ObjectModel,
    pose: int = 0,
    seed: int = 0,
    instance: int | str = 0,
    scene_name: str | None = None,
    intrinsics: CameraIntrinsics = R.D455_INTRINSICS,
) -> GeneratedScene:
    """Render ``model`` in its ``pose``-th resting pose; deterministic in (model, pose, seed, instance)."""
    if pose < 0:
        raise InputError(f"pose must be >= 0, got {pose}")
    with R.single_threaded_blas():
        return _render_model(model, pose, seed, instance, scene_name, intrinsics)


def _gt_points(model: ObjectModel, part_names: tuple[str, ...], object2world: np.ndarray, cam2world: np.ndarray,
               intrinsics: CameraIntrinsics, rc: Any, part_img: np.ndarray, rng: np.random.Generator):
    """3D ground truth: points on every part's surface (world frame), their part labels and per-point
    visibility in the rendered view; with the part meshes (object frame)."""
    H, W = rc.depth.shape
    part_meshes, areas = _model_part_meshes(model)
    counts = np.maximum(MIN_POINTS_PER_PART, np.round(GT_POINTS_TOTAL * areas / areas.sum())).astype(int)
    pts_obj, labels = [], []
    sample_seed = int(rng.integers(1 << 30))
    for i, n in enumerate(part_names):
        pts, _ = trimesh.sample.sample_surface(part_meshes[n], int(counts[i]), seed=sample_seed + i)
        pts_obj.append(pts)
        labels.append(np.full(len(pts), i, np.int32))
    pts_obj = np.vstack(pts_obj)
    labels = np.concatenate(labels)
    pts_w = pts_obj @ object2world[:3, :3].T + object2world[:3, 3]
    pc = (pts_w - cam2world[:3, 3]) @ cam2world[:3, :3]
    uv = intrinsics.project(pc)
    col = np.round(uv[:, 0]).astype(int)
    row = np.round(uv[:, 1]).astype(int)
    inside = (pc[:, 2] > 0) & (col >= 0) & (col < W) & (row >= 0) & (row < H)
    visible = np.zeros(len(pc), bool)
    idx = np.flatnonzero(inside)
    zr = rc.depth[row[idx], col[idx]]
    visible[idx] = (part_img[row[idx], col[idx]] == labels[idx]) & (np.abs(zr - pc[idx, 2]) < np.maximum(0.004, 0.01 * pc[idx, 2]))
    return part_meshes, pts_w, labels, visible


def _render_model(model: ObjectModel, pose: int, seed: int, instance: int | str, scene_name: str | None,
                  intrinsics: CameraIntrinsics) -> GeneratedScene:
    rng = np.random.default_rng([int(seed), _key(model.object_class), _key(str(instance)), int(pose), 2])
    rest = _model_poses(model)
    group = pose % len(rest)
    verts = model.all_vertices()
    yaw = rng.uniform(0, 2 * np.pi) if pose < len(rest) else rng.uniform(0, 2 * np.pi) + np.pi / 3
    object2world = P.place_on_table(rest[group], verts, yaw, rng.uniform(-0.05, 0.05, 2))
    verts_w = verts @ object2world[:3, :3].T + object2world[:3, 3]
    cam2world, cam_info = P.camera_for(verts_w, intrinsics, rng)

    part_names = tuple(model.parts)
    geoms, geom_part, geom_piece = [], [], []
    for pi, name in enumerate(part_names):
        for piece in model.parts[name]:
            v = piece.mesh.vertices @ object2world[:3, :3].T + object2world[:3, 3]
            geoms.append((v, piece.mesh.faces))
            geom_part.append(pi)
            geom_piece.append(piece)
    rc = R.raycast(geoms, intrinsics, cam2world)

    # per-pixel part labels (noise-free) -> masks
    lut = np.array([-1, -1] + geom_part, np.int32)  # label -1 (bg) -> idx 0, table 0 -> idx 1
    part_img = lut[rc.label + 1]
    object_mask = part_img >= 0
    part_masks = {n: Mask(part_img == i, name=n) for i, n in enumerate(part_names)}

    color, depth = R.shade_scene(rc, geom_piece, [0] * len(geom_piece), [object2world], intrinsics, rng)

    part_meshes, pts_w, labels, visible = _gt_points(model, part_names, object2world, cam2world, intrinsics, rc,
                                                     part_img, rng)

    pix = {n: int(part_masks[n].area) for n in part_names}
    vis_frac = {n: round(float(visible[labels == i].mean()), 4) for i, n in enumerate(part_names)}
    visible_parts = [n for n in part_names if pix[n] >= MIN_VISIBLE_PIXELS]
    obj_px = int(object_mask.sum())
    valid_obj = float(((depth > 0) & object_mask).sum() / max(obj_px, 1))
    name = scene_name or scene_id(model.object_class, int(instance) if str(instance).isdigit() else 0, pose)
    meta = {
        "id": name,
        "object": model.object_class,
        "instance": instance,
        "pose": int(pose),
        "seed": int(seed),
        "parts": list(part_names),
        "part_visibility": pix,
        "part_visible_fraction": vis_frac,
        "visible_parts": visible_parts,
        "object2world": object2world.tolist(),
        # the mass distribution the resting pose was computed with (object frame, metres): a simulation
        # that assumed uniform density instead rested a spoon 32 deg from its rendered pose
        "center_of_mass_object": [round(float(v), 6) for v in model.center_of_mass()],
        "params": dict(model.params),
        "source": model.source,
        "resting_pose": {"group": int(group), "n_groups": len(rest), "probability": round(rest[group].probability, 4),
                         "yaw_deg": round(float(np.degrees(yaw)) % 360, 2)},
        "camera": cam_info,
        "object_pixels": obj_px,
        "object_depth_valid_fraction": round(valid_obj, 4),
        "generator": f"llm_handover.datasets v{GENERATOR_VERSION}",
        "units": "metres; depth.png uint16 mm; meshes/<part>.ply in the object frame",
    }
    frame = RGBDFrame(color=color, depth_m=depth, intrinsics=intrinsics, cam2world=cam2world)
    scene = Scene(frame=frame, meta=meta, object_mask=Mask(object_mask, "object"), part_masks=part_masks)
    return GeneratedScene(
        scene=scene,
        part_meshes=part_meshes,
        object2world=object2world,
        gt_points_world=pts_w.astype(np.float32),
        gt_labels=labels,
        gt_label_names=part_names,
        gt_visible=visible,
        depth_clean_m=rc.depth,
        part_label_image=part_img,
        model=model,
    )


def make_scene(object_class: str, instance: int = 0, pose: int = 0, seed: int = 0) -> GeneratedScene:
    """One synthetic scene of ``object_class`` (catalog spelling, e.g. "spraying bottle"), in memory."""
    check_class(object_class)
    if instance < 0:
        raise InputError(f"instance must be >= 0, got {instance}")
    model = instance_model(object_class, int(instance), int(seed))
    return render_model(model, pose=pose, seed=seed, instance=int(instance),
                        scene_name=scene_id(object_class, instance, pose))


# ------------------------------------------------------------------------------------------------ writing
def _write_json(path: Path, obj: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1))
    os.replace(tmp, path)


def _ply_bytes(model: ObjectModel, name: str, mesh: trimesh.Trimesh) -> bytes:
    """Binary PLY of a part mesh, cached on the model (the poses of an instance share the meshes)."""
    cache = model.__dict__.setdefault("_ply_cache", {})
    hit = cache.get(name)
    if hit is None or hit[0] is not mesh:
        hit = cache[name] = (mesh, trimesh.exchange.ply.export_ply(mesh, encoding="binary"))
    return hit[1]


def write_generated_scene(gs: GeneratedScene, scene_dir: str | os.PathLike) -> Path:
    """Write the scene folder: DESIGN.md layout + meshes/<part>.ply (object frame) + gt_points.npz.

    The same files as :func:`llm_handover.io.scene.save_scene` (uint16 mm depth) plus the dataset
    extras; the PNGs go through :mod:`llm_handover.datasets.fastpng` (3x faster than Pillow)."""
    d = Path(scene_dir)
    (d / "parts").mkdir(parents=True, exist_ok=True)
    (d / "meshes").mkdir(exist_ok=True)
    sc, f = gs.scene, gs.scene.frame
    write_png(d / "color.png", np.asarray(f.color))
    scale = f.intrinsics.depth_scale
    q = np.round(np.asarray(f.depth_m, np.float64) / scale)
    if q.max() > np.iinfo(np.uint16).max:
        raise InputError(f"depth up to {f.depth_m.max():.2f} m overflows uint16 at depth_scale {scale}")
    write_png(d / "depth.png", q.astype(np.uint16))
    _write_json(d / "intrinsics.json", f.intrinsics.to_dict())
    if f.cam2world is not None:
        _write_json(d / "camera_pose.json", {"cam2world": np.asarray(f.cam2world).tolist()})
    if sc.object_mask is not None:
        write_png(d / "object_mask.png", sc.object_mask.to_uint8())
    for name, m in sc.part_masks.items():
        write_png(d / "parts" / f"{name}.png", m.to_uint8())
    _write_json(d / "meta.json", dict(sc.meta))
    for name, mesh in gs.part_meshes.items():
        (d / "meshes" / f"{name}.ply").write_bytes(_ply_bytes(gs.model, name, mesh))
    np.savez(d / "gt_points.npz", points_world=gs.gt_points_world, labels=gs.gt_labels,
             label_names=np.array(gs.gt_label_names), visible=gs.gt_visible)
    return d


def _instance_job(args: tuple) -> list[tuple[str, dict]]:
    out_dir, cls, inst, n_poses, seed = args
    out = []
    for p in range(n_poses):
        gs = make_scene(cls, inst, p, seed)
        rel = scene_id(cls, inst, p)
        write_generated_scene(gs, Path(out_dir) / rel)
        m = gs.scene.meta
        out.append((rel, {"object": cls, "object_pixels": m["object_pixels"], "visible_parts": m["visible_parts"],
                          "parts": m["parts"], "part_visibility": m["part_visibility"]}))
    return out


def _resolve_classes(classes: Iterable[str] | None) -> list[str]:
    if classes is None:
        return list(CLASSES)
    out = [c.strip() for c in classes if c.strip()]
    for c in out:
        check_class(c)
    if not out:
        raise InputError("classes is empty; pass class names such as 'hammer,mug' or omit it for all 12")
    return out


def generate_dataset(
    out_dir: str | os.PathLike,
    classes: Sequence[str] | None = None,
    instances: int = 5,
    poses: int = 3,
    seed: int = 0,
    workers: int | None = None,
) -> list[Path]:
    """Generate ``len(classes) x instances x poses`` scenes into ``out_dir`` (+ ``index.json``)."""
    cls = _resolve_classes(classes)
    if instances < 1 or poses < 1:
        raise InputError(f"instances and poses must be >= 1, got instances={instances}, poses={poses}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(str(out), c, i, poses, seed) for c in cls for i in range(instances)]
    if workers is None:
        workers = min(2, os.cpu_count() or 1)
    R.warm_caches()  # table textures, noise banks, rays: built once, before forking, shared by the workers
    if workers > 1 and len(jobs) > 1:
        ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp.get_context()
        with ctx.Pool(workers) as pool:  # imap keeps the jobs' order, so the dataset is the same as map's
            results = list(progress_bar(pool.imap(_instance_job, jobs, chunksize=1), total=len(jobs),
                                    desc="dataset generate", unit="instance"))
    else:
        results = [_instance_job(j) for j in progress_bar(jobs, total=len(jobs), desc="dataset generate",
                                                       unit="instance")]
    rels = [r for res in results for r, _ in res]
    stats = {r: s for res in results for r, s in res}
    write_dataset_index(out, rels, {
        "generator": f"llm_handover.datasets v{GENERATOR_VERSION}",
        "seed": int(seed), "classes": cls, "instances": int(instances), "poses": int(poses),
        "n_scenes": len(rels), "source": "synthetic",
        "scene_stats": stats,
    })
    log.info("wrote %d scenes to %s", len(rels), out)
    return [out / r for r in rels]
