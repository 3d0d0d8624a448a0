"""Cluttered scenes: the target object plus 1-5 distractors on the table (``dataset generate --clutter``).

One scene holds 2-6 objects: the target (the class the task names) and distractors of other classes,
sometimes (``same_class_p``) one more instance of the target's class. Each distractor is slid toward
the objects already placed along a seeded direction until its footprint is ``gap`` away from theirs:
in about ``touch_p`` of the placements the gap is 0-2 mm (touching), else 5-40 mm. The camera frames the
whole group, so nearer objects occlude farther ones.

The scene folder keeps the single-object layout for the target (``object_mask.png``, ``parts/``,
``meshes/``, ``gt_points.npz``, ``meta.json["object"]``) and adds

* ``instances.png`` -- uint8, 0 table/background, k >= 1 the pixels of instance k (``meta.json``
  ``instances[k-1]``); the target is instance ``meta.json["target_instance"]`` (always 1);
* ``meta.json["instances"]`` -- per instance: ``id``, ``class``, ``parts``, ``pixels`` (visible),
  ``unoccluded_pixels`` (the pixels it covers rendered alone), ``visible_fraction``, ``object2world``,
  ``center_of_mass_object``, ``mesh_dir`` (``meshes`` for the target, ``instances/<k>/meshes`` else);
* ``meta.json["referring"]`` -- with a visible same-class distractor (else null): the ``twins``' ids,
  the qualifiers that truly tell the target apart by ground truth (``holds``: image side as the camera
  sees it, >= 40 px; camera distance, >= 4 cm; size, bounding-box volume >= 1.6x; the colour name most
  of its visible pixels are nearest to, when no twin is mostly that colour and each twin's share of it is
  >= 15 points smaller), the one drawn for the request (``kind``, ``value``; null in ``1 - referring_p``
  of those scenes, which stay ambiguous) and ``noun_phrase`` ("mug on the left", or just "mug");
* ``meta.json["clutter"]`` -- the placement: ``n_objects``, per distractor the gap (m) to its nearest
  neighbour and whether it touches (gap <= 2 mm).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from llm_handover.core.catalog import CLASSES
from llm_handover.core.types import CameraIntrinsics, Mask, RGBDFrame
from llm_handover.datasets import poses as P
from llm_handover.datasets import render as R
from llm_handover.datasets.fastpng import write_png
from llm_handover.datasets.shapes import ObjectModel
from llm_handover.errors import InputError
from llm_handover.io.scene import Scene

log = logging.getLogger(__name__)

#: a distractor whose footprint comes this close (m) to another object's counts as touching it
TOUCH_M = 0.002


@dataclass(frozen=True)
class ClutterConfig:
    """How cluttered scenes are drawn. ``n_objects``: inclusive range of objects per scene (target
    included). ``touch_p``: share of distractors placed touching (gap 0-2 mm) their neighbour;
    ``gap_m``: the range of the other gaps. ``same_class_p``: chance that one distractor is another
    instance of the target's class."""

    n_objects: tuple[int, int] = (2, 6)
    touch_p: float = 0.4
    gap_m: tuple[float, float] = (0.005, 0.04)
    same_class_p: float = 0.2
    frame_radius_m: float = 0.1
    #: share of the scenes with a visible same-class distractor whose task names the target with a referring
    #: phrase ("the mug on the left"); the rest say only "the mug" (ambiguous: the right answer is an error)
    referring_p: float = 0.75

    def __post_init__(self) -> None:
        lo, hi = self.n_objects
        if not 2 <= lo <= hi <= 8:
            raise InputError(f"clutter n_objects must satisfy 2 <= min <= max <= 8, got {self.n_objects}")


@dataclass(frozen=True)
class ClutterScene:
    """A cluttered scene in memory. ``gs``: the target as a :class:`GeneratedScene` (its masks, meshes,
    GT points; ``scene.meta`` holds the instance records). ``instance_image``: (H, W) int, 0 background,
    k the k-th instance. ``models`` / ``object2world``: every instance, the target first."""

    gs: Any
    instance_image: np.ndarray
    models: tuple[ObjectModel, ...]
    object2world: tuple[np.ndarray, ...]


def _surface_xy(model: ObjectModel, object2world: np.ndarray, n: int = 1500, seed: int = 0) -> np.ndarray:
    meshes = list(model.part_meshes().values())
    mesh = trimesh.util.concatenate(meshes) if len(meshes) > 1 else meshes[0]
    pts, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
    pts = np.vstack([pts, np.asarray(mesh.vertices)])
    return (pts @ object2world[:3, :3].T + object2world[:3, 3])[:, :2]


def _slide_in(xy: np.ndarray, placed: cKDTree, direction: np.ndarray, travel: float,
              gap: float) -> tuple[np.ndarray, float]:
    """The shift along ``direction`` (at most ``travel``, from far out moving in) that leaves the
    footprint ``xy`` ``gap`` from ``placed``: bisection between the start (clear) and the end of the
    travel (overlapping)."""
    def dist(t: float) -> float:
        return float(placed.query(xy + t * direction, k=1)[0].min())

    lo, hi = 0.0, travel
    if dist(hi) >= gap:  # clear even at the end of the travel
        return hi * direction, dist(hi)
    for _ in range(30):
        mid = (lo + hi) / 2
        if dist(mid) >= gap:
            lo = mid
        else:
            hi = mid
    return lo * direction, dist(lo)


def _instance_records(models: list, o2w: list[np.ndarray], instance_ids: list[int], inst_img: np.ndarray,
                      intrinsics: CameraIntrinsics, cam2world: np.ndarray) -> list[dict[str, Any]]:
    """Per instance: visible pixels, and the pixels it would cover alone (occlusion by the others)."""
    records = []
    for k, (m, T) in enumerate(zip(models, o2w)):
        solo = R.raycast([(p.mesh.vertices @ T[:3, :3].T + T[:3, 3], p.mesh.faces) for n in m.parts for p in m.parts[n]],
                          intrinsics, cam2world)
        full = int((solo.label > 0).sum())
        seen = int((inst_img == k + 1).sum())
        records.append({
            "id": k + 1, "class": m.object_class, "instance": instance_ids[k], "parts": list(m.parts),
            "pixels": seen, "unoccluded_pixels": full, "visible_fraction": round(seen / max(full, 1), 4),
            "object2world": T.tolist(),
            "center_of_mass_object": [round(float(v), 6) for v in m.center_of_mass()],
            "mesh_dir": "meshes" if k == 0 else f"instances/{k + 1}/meshes",
            "target": k == 0,
        })

    return records


#: a referring phrase must hold clearly: image columns this many pixels apart, camera depths this far
#: apart (m), bounding-box volumes this many times apart
SIDE_MIN_PX, DEPTH_MIN_M, SIZE_MIN_RATIO = 40.0, 0.04, 1.6
#: a colour tells the target apart when it is the name most of the target's visible pixels are nearest
#: to, no twin is mostly that colour, and every twin's share of it is this much smaller
COLOUR_MIN_SHARE_GAP = 0.15


def _box_volume(model: ObjectModel) -> float:
    V = model.all_vertices()
    V = V - V.mean(axis=0)
    _, _, vt = np.linalg.svd(V[:: max(len(V) // 3000, 1)], full_matrices=False)
    lo, hi = np.percentile(V @ vt.T, [2, 98], axis=0)
    return float(np.prod(np.maximum(hi - lo, 0.004)))


def _colour_shares(color: np.ndarray, inst_img: np.ndarray, k: int) -> dict[str, float]:
    """The share of object ``k``'s visible pixels (of the rendered image, as the camera sees them) that
    each colour name is nearest to (:func:`~llm_handover.core.referring.colour_share`)."""
    from llm_handover.core.referring import COLOUR_NAMES, colour_share

    rgb = np.asarray(color, float)[inst_img == k + 1] / 255.0
    return {n: colour_share(rgb, n) for n in COLOUR_NAMES}


def _referring_phrase(models: list, inst_img: np.ndarray, rc: Any, color: np.ndarray,
                      config: ClutterConfig, rng: np.random.Generator) -> dict[str, Any] | None:
    """For a target with a visible (>= 200 px) same-class distractor: a qualifier that truly tells it
    apart from every such twin by ground truth (image side, camera distance, size, colour name), one of
    those that hold drawn at random -- or none in ``1 - referring_p`` of the scenes (``kind`` null). None
    without a visible twin."""
    from llm_handover.core.referring import ReferringPhrase

    twins = [k for k in range(1, len(models)) if models[k].object_class == models[0].object_class
             and (inst_img == k + 1).sum() >= 200]
    if not twins or not (inst_img == 1).any():
        return None
    def col(k: int) -> float:
        return float(np.nonzero(inst_img == k + 1)[1].mean())

    def depth(k: int) -> float:
        return float(np.median(rc.depth[inst_img == k + 1]))

    holds: list[tuple[str, str]] = []
    c0 = col(0)
    if all(col(k) <= c0 - SIDE_MIN_PX for k in twins) or all(col(k) >= c0 + SIDE_MIN_PX for k in twins):
        holds.append(("side", "left" if c0 < col(twins[0]) else "right"))
    d0 = depth(0)
    if all(depth(k) <= d0 - DEPTH_MIN_M for k in twins) or all(depth(k) >= d0 + DEPTH_MIN_M for k in twins):
        holds.append(("distance", "nearer" if d0 < depth(twins[0]) else "farther"))
    v0 = _box_volume(models[0])
    vs = [_box_volume(models[k]) for k in twins]
    if all(v0 >= SIZE_MIN_RATIO * v for v in vs) or all(v >= SIZE_MIN_RATIO * v0 for v in vs):
        holds.append(("size", "bigger" if v0 > vs[0] else "smaller"))
    shares = {k: _colour_shares(color, inst_img, k) for k in [0] + twins}
    name0 = max(shares[0], key=shares[0].get)
    if all(max(shares[k], key=shares[k].get) != name0 and shares[k][name0] <= shares[0][name0] - COLOUR_MIN_SHARE_GAP
           for k in twins):
        holds.append(("colour", name0))
    out: dict[str, Any] = {"twins": [k + 1 for k in twins], "holds": [list(h) for h in holds],
                           "kind": None, "value": None, "noun_phrase": models[0].object_class}
    if holds and rng.random() < config.referring_p:
        kind, value = holds[int(rng.integers(len(holds)))]
        out.update(kind=kind, value=value,
                   noun_phrase=ReferringPhrase(kind, value).noun_phrase(models[0].object_class))
    return out


def _place(models: list, config: ClutterConfig, rng: np.random.Generator) -> tuple[list[np.ndarray], list[dict[str, Any]]]:
    """object2world of every model -- the target near the origin, then each distractor slid in toward
    the group -- and each distractor's placement record."""
    from llm_handover.datasets.generator import _model_poses

    o2w: list[np.ndarray] = []
    placements: list[dict[str, Any]] = []
    footprint = np.zeros((0, 2))
    for k, m in enumerate(models):
        rest = _model_poses(m)
        group = int(rng.integers(len(rest)))
        yaw = rng.uniform(0, 2 * np.pi)
        T = P.place_on_table(rest[group], m.all_vertices(), yaw, rng.uniform(-0.03, 0.03, 2) if k == 0 else np.zeros(2))
        xy = _surface_xy(m, T, seed=int(rng.integers(1 << 20)))
        if k > 0:
            ang = rng.uniform(0, 2 * np.pi)
            d = np.array([np.cos(ang), np.sin(ang)])
            touching = bool(rng.random() < config.touch_p)
            gap = rng.uniform(0.0, TOUCH_M) if touching else rng.uniform(*config.gap_m)
            # start far out along d, slide in until the gap is reached
            start = d * 2.0
            xy = xy + start
            shift, got = _slide_in(xy, cKDTree(footprint), -d, 2.0, gap)
            T[:2, 3] += start + shift
            xy = xy + shift
            placements.append({"instance": k + 1, "class": m.object_class, "gap_m": round(got, 4),
                               "touching": bool(got <= TOUCH_M), "pose_group": group})
        o2w.append(T)
        footprint = np.vstack([footprint, xy])

    return o2w, placements


def make_clutter_scene(index: int, seed: int = 0, classes: Sequence[str] | None = None,
                       config: ClutterConfig = ClutterConfig(),
                       intrinsics: CameraIntrinsics = R.D455_INTRINSICS, alone: bool = False) -> ClutterScene:
    """Cluttered scene ``index`` of the set drawn with ``seed``; deterministic in its arguments.
    ``alone=True``: the same scene with the target only (same object, pose, camera, light and noise
    draws; no distractors) -- the single-object counterpart for side-by-side evaluations."""
    with R.single_threaded_blas():
        return _make_clutter_scene(index, seed, classes, config, intrinsics, alone)


def _make_clutter_scene(index: int, seed: int, classes: Sequence[str] | None, config: ClutterConfig,
                        intrinsics: CameraIntrinsics, alone: bool = False) -> ClutterScene:
    from llm_handover.datasets.generator import GeneratedScene, instance_model

    cls = list(classes) if classes else list(CLASSES)
    rng = np.random.default_rng([int(seed), int(index), 31])
    target_cls = cls[int(rng.integers(len(cls)))]
    n_obj = int(rng.integers(config.n_objects[0], config.n_objects[1] + 1))
    others = [c for c in CLASSES if c != target_cls]
    picks = list(rng.choice(others, size=min(n_obj - 1, len(others)), replace=False))
    if picks and rng.random() < config.same_class_p:
        picks[int(rng.integers(len(picks)))] = target_cls
    instance_ids = [int(rng.integers(0, 1000))] + [int(rng.integers(0, 1000)) for _ in picks]
    models = [instance_model(c, i, seed) for c, i in zip([target_cls, *picks], instance_ids)]

    o2w, placements = _place(models, config, rng)

    # the camera frames the target and what lies within ``frame_radius_m`` of it (farther distractors
    # may be cut by the image border, as on a real table)
    all_w = np.vstack([m.all_vertices() @ T[:3, :3].T + T[:3, 3] for m, T in zip(models, o2w)])
    tv = models[0].all_vertices() @ o2w[0][:3, :3].T + o2w[0][:3, 3]
    c0 = (tv.min(0) + tv.max(0)) / 2
    r = float(np.linalg.norm(np.ptp(tv[:, :2], axis=0))) / 2 + config.frame_radius_m
    near = all_w[np.linalg.norm(all_w[:, :2] - c0[:2], axis=1) <= r]
    cam2world, cam_info = P.camera_for(np.vstack([tv, near]), intrinsics, rng, fill=0.8)

    if alone:
        models, o2w, placements, instance_ids = models[:1], o2w[:1], [], instance_ids[:1]
    geoms, geom_obj, geom_part, geom_piece = [], [], [], []
    for k, (m, T) in enumerate(zip(models, o2w)):
        for pi, name in enumerate(m.parts):
            for piece in m.parts[name]:
                geoms.append((piece.mesh.vertices @ T[:3, :3].T + T[:3, 3], piece.mesh.faces))
                geom_obj.append(k)
                geom_part.append(pi)
                geom_piece.append(piece)
    rc = R.raycast(geoms, intrinsics, cam2world)
    obj_lut = np.array([-1, -1] + geom_obj, np.int32)
    part_lut = np.array([-1, -1] + geom_part, np.int32)
    inst_img = obj_lut[rc.label + 1] + 1  # 0 background/table, k + 1 the k-th object
    part_img = np.where(inst_img == 1, part_lut[rc.label + 1], -1)
    target_names = tuple(models[0].parts)
    object_mask = inst_img == 1
    part_masks = {n: Mask(part_img == i, name=n) for i, n in enumerate(target_names)}

    color, depth = R.shade_scene(rc, geom_piece, geom_obj, o2w, intrinsics, rng)
    H, W = rc.depth.shape

    records = _instance_records(models, o2w, instance_ids, inst_img, intrinsics, cam2world)
    referring = _referring_phrase(models, inst_img, rc, color, config,
                                  np.random.default_rng([int(seed), int(index), 97]))

    # 3D ground truth of the target: the single-object generator's sampling (the same draws from ``rng``)
    from llm_handover.datasets.generator import GENERATOR_VERSION, MIN_VISIBLE_PIXELS, _gt_points

    model, T0 = models[0], o2w[0]
    part_meshes, pts_w, labels, visible = _gt_points(model, tuple(target_names), T0, cam2world, intrinsics, rc,
                                                     part_img, rng)

    pix = {n: int(part_masks[n].area) for n in target_names}
    name = f"{'alone' if alone else 'clutter'}_{index:03d}_{target_cls.replace(' ', '_')}"
    meta = {
        "id": name,
        "object": target_cls,
        "instance": instance_ids[0],
        "pose": 0,
        "seed": int(seed),
        "parts": list(target_names),
        "part_visibility": pix,
        "part_visible_fraction": {n: round(float(visible[labels == i].mean()), 4) for i, n in enumerate(target_names)},
        "visible_parts": [n for n in target_names if pix[n] >= MIN_VISIBLE_PIXELS],
        "object2world": T0.tolist(),
        "center_of_mass_object": records[0]["center_of_mass_object"],
        "params": dict(model.params),
        "source": model.source,
        "camera": cam_info,
        "object_pixels": int(object_mask.sum()),
        "object_depth_valid_fraction": round(float(((depth > 0) & object_mask).sum() / max(int(object_mask.sum()), 1)), 4),
        "target_instance": 1,
        "referring": referring,
        "instances": records,
        "clutter": {"n_objects": len(models), "placements": placements,
                    "n_touching": int(sum(p["touching"] for p in placements))},
        "generator": f"llm_handover.datasets v{GENERATOR_VERSION} clutter",
        "units": "metres; depth.png uint16 mm; meshes/<part>.ply in the object frame; instances.png ids",
    }
    frame = RGBDFrame(color=color, depth_m=depth, intrinsics=intrinsics, cam2world=cam2world)
    scene = Scene(frame=frame, meta=meta, object_mask=Mask(object_mask, "object"), part_masks=part_masks)
    gs = GeneratedScene(scene=scene, part_meshes=part_meshes, object2world=T0, gt_points_world=pts_w.astype(np.float32),
                        gt_labels=labels, gt_label_names=target_names, gt_visible=visible, depth_clean_m=rc.depth,
                        part_label_image=part_img, model=model)
    return ClutterScene(gs=gs, instance_image=inst_img.astype(np.int32), models=tuple(models), object2world=tuple(o2w))


def write_clutter_scene(cs: ClutterScene, scene_dir: str | Path) -> Path:
    """The target's scene folder (:func:`write_generated_scene`) plus ``instances.png`` and every
    distractor's meshes under ``instances/<k>/meshes/``."""
    from llm_handover.datasets.generator import _model_part_meshes, _ply_bytes, write_generated_scene

    d = write_generated_scene(cs.gs, scene_dir)
    if cs.instance_image.max() > 255:
        raise InputError(f"{cs.instance_image.max()} instances do not fit instances.png (uint8)")
    write_png(d / "instances.png", cs.instance_image.astype(np.uint8))
    for k, m in enumerate(cs.models[1:], start=2):
        md = d / "instances" / str(k) / "meshes"
        md.mkdir(parents=True, exist_ok=True)
        meshes, _ = _model_part_meshes(m)
        for name, mesh in meshes.items():
            (md / f"{name}.ply").write_bytes(_ply_bytes(m, name, mesh))
    return d


def read_instance_image(scene_dir: str | Path) -> np.ndarray | None:
    """``instances.png`` of a scene folder as an (H, W) int array, or None when there is none."""
    p = Path(scene_dir) / "instances.png"
    if not p.exists():
        return None
    from PIL import Image

    return np.asarray(Image.open(p)).astype(np.int32)


def _clutter_job(args: tuple) -> tuple[str, dict]:
    out_dir, index, seed, classes, config, alone = args
    cs = make_clutter_scene(index, seed, classes, config, alone=alone)
    m = cs.gs.scene.meta
    write_clutter_scene(cs, Path(out_dir) / m["id"])
    return m["id"], {"object": m["object"], "object_pixels": m["object_pixels"], "visible_parts": m["visible_parts"],
                     "parts": m["parts"], "part_visibility": m["part_visibility"],
                     "n_objects": m["clutter"]["n_objects"], "n_touching": m["clutter"]["n_touching"],
                     "target_visible_fraction": m["instances"][0]["visible_fraction"]}


def generate_clutter_dataset(out_dir: str | Path, n_scenes: int, classes: Sequence[str] | None = None, seed: int = 0,
                             workers: int | None = None, config: ClutterConfig = ClutterConfig(),
                             alone: bool = False) -> list[Path]:
    """``n_scenes`` cluttered scenes into ``out_dir`` plus ``index.json`` (``"clutter": true``);
    ``alone``: their single-object counterparts (see :func:`make_clutter_scene`)."""
    import multiprocessing as mp
    import os

    from llm_handover.datasets.generator import GENERATOR_VERSION, _resolve_classes
    from llm_handover.io.scene import write_dataset_index

    if n_scenes < 1:
        raise InputError(f"the number of cluttered scenes must be >= 1, got {n_scenes}")
    cls = _resolve_classes(classes)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(str(out), i, seed, tuple(cls), config, alone) for i in range(n_scenes)]
    if workers is None:
        workers = min(2, os.cpu_count() or 1)
    R.warm_caches()
    if workers > 1 and len(jobs) > 1:
        ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp.get_context()
        with ctx.Pool(workers) as pool:
            results = pool.map(_clutter_job, jobs, chunksize=1)
    else:
        results = [_clutter_job(j) for j in jobs]
    rels = [r for r, _ in results]
    write_dataset_index(out, rels, {
        "generator": f"llm_handover.datasets v{GENERATOR_VERSION} clutter", "seed": int(seed), "classes": cls,
        "n_scenes": len(rels), "source": "synthetic", "clutter": not alone, "alone": alone,
        "clutter_config": {"n_objects": list(config.n_objects), "touch_p": config.touch_p,
                           "gap_m": list(config.gap_m), "same_class_p": config.same_class_p},
        "scene_stats": dict(results),
    })
    log.info("wrote %d cluttered scenes to %s", len(rels), out)
    return [out / r for r in rels]
