"""Analytic test objects for the grasping and selection stages (boxes, a cylinder, a two-box "hammer").

Each builder returns an :class:`AnalyticScene`: the object's visible surface points and normals in the
camera frame (ray cast from a virtual camera, so a single view as a depth camera sees it), its part
labels, the complete surface points per part (ground truth for metrics), and the table plane. Used by
tests and benchmarks; it needs no dataset.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from llm_handover.core.geometry import ray_hits
from llm_handover.core.transforms import invert_transform, look_at, transform_points
from llm_handover.core.types import TablePlane


@dataclass(frozen=True)
class AnalyticScene:
    points_cam: np.ndarray  # visible object points (N, 3)
    normals_cam: np.ndarray  # outward unit normals (N, 3)
    labels: np.ndarray  # (N,) index into part_names
    part_names: tuple[str, ...]
    gt_points_cam: Mapping[str, np.ndarray]  # complete surface samples per part
    table_cam: TablePlane
    cam2world: np.ndarray

    def part_points(self) -> dict[str, np.ndarray]:
        return {n: self.points_cam[self.labels == i] for i, n in enumerate(self.part_names) if np.any(self.labels == i)}


def _render(meshes: list, names: tuple[str, ...], eye, target, n_rays: int = 160, seed: int = 0) -> AnalyticScene:
    import trimesh

    cam2world = look_at(np.asarray(eye, float), np.asarray(target, float))
    world2cam = invert_transform(cam2world)
    combined = trimesh.util.concatenate(meshes)
    face_label = np.concatenate([np.full(len(m.faces), i) for i, m in enumerate(meshes)])
    # pinhole rays over a field of view that covers the object
    fov = np.radians(40.0)
    u = np.linspace(-np.tan(fov / 2), np.tan(fov / 2), n_rays)
    uu, vv = np.meshgrid(u, u)
    dirs_cam = np.column_stack([uu.ravel(), vv.ravel(), np.ones(uu.size)])
    dirs_cam /= np.linalg.norm(dirs_cam, axis=1, keepdims=True)
    dirs_w = dirs_cam @ cam2world[:3, :3].T
    origins = np.repeat(cam2world[:3, 3][None], len(dirs_w), 0)
    locs, ray_idx, tri = ray_hits(combined.vertices, combined.faces, origins, dirs_w)
    rng = np.random.default_rng(seed)
    pts_w = locs + rng.normal(0.0, 0.0003, locs.shape)
    nrm_w = combined.face_normals[tri]
    gt = {}
    for i, (m, n) in enumerate(zip(meshes, names)):
        s, _ = trimesh.sample.sample_surface_even(m, 1500, seed=seed + i)
        gt[n] = transform_points(world2cam, np.asarray(s))
    n_table = world2cam[:3, :3] @ np.array([0.0, 0.0, 1.0])
    # table z = 0 in world: the plane through the world origin with normal n_table (camera frame)
    p0_cam = transform_points(world2cam, np.zeros((1, 3)))[0]
    offset = -float(n_table @ p0_cam)
    return AnalyticScene(
        points_cam=transform_points(world2cam, pts_w),
        normals_cam=nrm_w @ world2cam[:3, :3].T,
        labels=face_label[tri],
        part_names=names,
        gt_points_cam=gt,
        table_cam=TablePlane(normal=n_table / np.linalg.norm(n_table), offset=offset, frame="cam"),
        cam2world=cam2world,
    )


_EYE = (0.0, -0.45, 0.55)


def box_scene(extents=(0.05, 0.12, 0.06), eye=_EYE, seed: int = 0) -> AnalyticScene:
    """A box standing on the table (z = 0), centred at the world origin."""
    import trimesh

    m = trimesh.creation.box(extents=extents)
    m.apply_translation([0, 0, extents[2] / 2])
    return _render([m], ("box",), eye, (0, 0, extents[2] / 2), seed=seed)


def cylinder_scene(radius=0.02, length=0.16, eye=_EYE, seed: int = 0) -> AnalyticScene:
    """A cylinder lying on the table along world x."""
    import trimesh

    m = trimesh.creation.cylinder(radius=radius, height=length, sections=48)
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    m.apply_translation([0, 0, radius])
    return _render([m], ("cylinder",), eye, (0, 0, radius), seed=seed)


def hammer_scene(eye=_EYE, seed: int = 0, yaw_rad: float = 0.0) -> AnalyticScene:
    """A "hammer" of two boxes lying on the table: handle (0.2 x 0.025 x 0.025) along x and a head
    (0.03 x 0.10 x 0.03) at its +x end."""
    import trimesh

    handle = trimesh.creation.box(extents=(0.20, 0.025, 0.025))
    handle.apply_translation([-0.015, 0, 0.0125])
    head = trimesh.creation.box(extents=(0.03, 0.10, 0.03))
    head.apply_translation([0.10, 0, 0.015])
    R = trimesh.transformations.rotation_matrix(yaw_rad, [0, 0, 1])
    for m in (handle, head):
        m.apply_transform(R)
    return _render([handle, head], ("handle", "head"), eye, (0, 0, 0.015), seed=seed)
