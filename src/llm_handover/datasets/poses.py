"""Resting poses on the table and camera placement.

Resting poses come from the object's own geometry: quasi-static stable poses of its convex hull about its
density-weighted centre of mass (:func:`trimesh.poses.compute_stable_poses`), grouped by which object
direction points down (so the 48 rolled variants of a lying bottle count as one pose, "lying"), ranked by
their summed probability. Pose ``k`` of an instance uses the k-th group (cycling when an object has fewer
distinct groups) at a seeded yaw.

The camera looks down at the object from 30-60 deg elevation, at a distance chosen so the object fills a
reasonable part of the image (0.40-0.80 m, with a seeded 0-20 % extra distance for scale variety; more
only if needed to keep the whole object in view).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from llm_handover.core.transforms import look_at
from llm_handover.core.types import CameraIntrinsics

MIN_CAM_DIST_M = 0.40
MAX_CAM_DIST_M = 0.80


@dataclass(frozen=True)
class RestingPose:
    object2table: np.ndarray  # 4x4, object frame -> world, resting on z = 0, hull centre over the origin
    probability: float
    down_obj: np.ndarray  # object-frame unit vector that points down (-z world)


def _orient3d(pa: np.ndarray, pb: np.ndarray, pc: np.ndarray, pd: np.ndarray) -> np.ndarray:
    """``trimesh.poses._orient3dfast`` for rows of points (the same arithmetic, elementwise)."""
    adx, bdx, cdx = pa[:, 0] - pd[:, 0], pb[:, 0] - pd[:, 0], pc[:, 0] - pd[:, 0]
    ady, bdy, cdy = pa[:, 1] - pd[:, 1], pb[:, 1] - pd[:, 1], pc[:, 1] - pd[:, 1]
    adz, bdz, cdz = pa[:, 2] - pd[:, 2], pb[:, 2] - pd[:, 2], pc[:, 2] - pd[:, 2]
    return adx * (bdy * cdz - bdz * cdy) + bdx * (cdy * adz - cdz * ady) + cdx * (ady * bdz - adz * bdy)


def _static_prob(tri: np.ndarray, com: np.ndarray) -> float:
    """Probability that triangle ``tri`` (3, 3) is the first to touch the ground when the object is dropped
    in a uniformly random orientation: the spherical area it subtends from ``com`` over 4 pi (L'Huilier's
    formula). trimesh's private ``poses._compute_static_prob`` (MIT), copied operation for operation so
    the probabilities and the ties between them stay the same, and no private trimesh API is needed."""
    sv = [(v - com) / np.linalg.norm(v - com) for v in tri]
    a = np.arccos(min(1, max(-1, np.dot(sv[0], sv[1]))))
    b = np.arccos(min(1, max(-1, np.dot(sv[1], sv[2]))))
    c = np.arccos(min(1, max(-1, np.dot(sv[2], sv[0]))))
    s = (a + b + c) / 2.0
    with np.errstate(invalid="ignore"):
        return 1.0 / np.pi * np.arctan(np.sqrt(np.tan(s / 2) * np.tan((s - a) / 2) * np.tan((s - b) / 2)
                                               * np.tan((s - c) / 2)))


def stable_poses(mesh: trimesh.Trimesh, center_mass: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``trimesh.poses.compute_stable_poses(mesh, center_mass, sigma=0, n_samples=1)``, the same
    (transforms, probabilities) at a fraction of the cost: the topple graph of the convex hull is built
    with arrays instead of networkx and cached-property lookups per face, and the resting height from the
    transformed hull vertices instead of a transformed mesh copy. The per-face landing probabilities use
    trimesh's formula (:func:`_static_prob`), and the propagation repeats trimesh's loop step by step, so ties between
    equally probable faces break the same way (tests compare the two)."""
    cvh = mesh.convex_hull
    com = np.asarray(center_mass, float)
    tris = np.asarray(cvh.triangles)
    normals = np.asarray(cvh.face_normals)
    centers = np.asarray(cvh.triangles_center)
    verts = np.asarray(cvh.vertices)
    n_f = len(tris)
    prob = np.array([_static_prob(tri, com) for tri in tris], float)
    # neighbours of each face in networkx's adjacency order (first appearance), edge vertices of the last
    nbrs: list[dict[int, int]] = [{} for _ in range(n_f)]
    for k, (a, b) in enumerate(np.asarray(cvh.face_adjacency).tolist()):
        nbrs[a][b] = k
        nbrs[b][a] = k
    edge_verts = verts[np.asarray(cvh.face_adjacency_edges)]  # (E, 2, 3)
    proj_dists = trimesh.util.diagonal_dot(normals, com - tris[:, 0])
    proj_coms = com - proj_dists[:, None] * normals
    barys = trimesh.triangles.points_to_barycentric(tris, proj_coms)
    unstable = np.where(np.any(barys < 0, axis=1))[0]
    succ = np.full(n_f, -1, np.int64)
    if len(unstable):
        # every (unstable face, neighbour slot) pair at once; a face topples over the first edge whose
        # wedge holds the projected COM, else toward its last neighbour (trimesh's loop fall-through)
        rows, slots, cand, eidx = [], [], [], []
        for fi in unstable.tolist():
            for j, (tfi, k) in enumerate(nbrs[fi].items()):
                rows.append(fi)
                slots.append(j)
                cand.append(tfi)
                eidx.append(k)
        rows_a = np.asarray(rows)
        v1 = edge_verts[eidx, 0]
        v2 = edge_verts[eidx, 1]
        c, nrm, pc = centers[rows_a], normals[rows_a], proj_coms[rows_a]
        swap = np.einsum("ij,ij->i", np.cross(v1 - c, v2 - c), nrm) < 0
        v1, v2 = np.where(swap[:, None], v2, v1), np.where(swap[:, None], v1, v2)
        ok = (_orient3d(c, v1, v1 + nrm, pc) >= 0) & (_orient3d(c, v2 + nrm, v2, pc) >= 0)
        for fi_, tfi_, ok_ in zip(rows, cand, ok.tolist()):  # first ok per face, else the last candidate
            if succ[fi_] <= -2:  # already toppled over an earlier edge
                continue
            succ[fi_] = tfi_
            if ok_:
                succ[fi_] = -2 - tfi_  # mark as final (decoded below)
        final = succ <= -2
        succ[final] = -2 - succ[final]
    # propagate probability to the sinks exactly as trimesh's breadth-first loop does
    has_out = succ >= 0
    in_deg = np.bincount(succ[has_out], minlength=n_f)
    p = prob.tolist()
    nodes = [n for n in range(n_f) if in_deg[n] == 0]
    succ_l = succ.tolist()
    n_iters = 0
    while len(nodes) > 0 and n_iters <= len(mesh.faces):
        new_nodes = []
        for node in nodes:
            s = succ_l[node]
            if s < 0:
                continue
            p[s] += p[node]
            p[node] = 0.0
            new_nodes.append(s)
        nodes = new_nodes
        n_iters += 1
    norms_to_probs: dict[tuple, dict] = {}
    for node in range(n_f):
        if p[node] > 0.0:
            normal = normals[node]
            key = tuple(np.around(normal, decimals=3))
            if key in norms_to_probs:
                norms_to_probs[key]["prob"] += 1.0 / 1 * p[node]
            else:
                norms_to_probs[key] = {"prob": 1.0 / 1 * p[node], "normal": normal}
    hull_v = verts[cvh.referenced_vertices]
    transforms, probs = [], []
    for entry in norms_to_probs.values():
        pr = entry["prob"]
        if pr > 0.0:
            tf = np.eye(4)
            z = -1.0 * entry["normal"]
            x = np.array([-z[1], z[0], 0])
            if np.linalg.norm(x) == 0.0:
                x = np.array([1, 0, 0])
            else:
                x = x / np.linalg.norm(x)
            y = np.cross(z, x)
            y = y / np.linalg.norm(y)
            tf[:3, :3] = np.array([x, y, z])
            tf[:3, 3] = np.array([0, 0, -trimesh.transformations.transform_points(hull_v, tf)[:, 2].min()])
            transforms.append(tf)
            probs.append(pr)
    transforms_a, probs_a = np.array(transforms), np.array(probs)
    inds = np.argsort(-probs_a)
    return transforms_a[inds], probs_a[inds]


def resting_poses(hull_source: trimesh.Trimesh, center_mass: np.ndarray, height_tol: float = 0.03, link_deg: float = 50.0,
                  prefer_down: np.ndarray | None = None, max_groups: int | None = None) -> list[RestingPose]:
    """Distinct stable resting poses, most probable first (one representative per group).

    Poses are grouped by single linkage: same height of the centre of mass above the table (within
    ``height_tol`` of the object's size) and a down direction within ``link_deg`` of a member's, so the
    rolled variants of a lying cylinder are one group ("lying"). ``prefer_down``: an object-frame direction; the group resting closest to it comes first
    (a mug or stapler stands upright in pose 0). ``max_groups`` keeps only the first groups.
    """
    T, prob = stable_poses(hull_source, center_mass)
    if len(T) == 0:  # degenerate: keep the object as built
        T, prob = np.eye(4)[None], np.array([1.0])
    downs = np.array([t[:3, :3].T @ np.array([0.0, 0.0, -1.0]) for t in T])
    com_h = np.array([(t[:3, :3] @ center_mass + t[:3, 3])[2] for t in T])
    size = float(np.linalg.norm(np.ptp(hull_source.vertices, axis=0)))
    order = np.argsort(-prob)
    n = len(T)
    group = -np.ones(n, int)
    cos_th = np.cos(np.radians(link_deg))
    reps: list[int] = []
    members: list[list[int]] = []
    for i in order:  # single linkage: same COM height and a down direction close to a member's
        if group[i] >= 0:
            continue
        g = len(reps)
        reps.append(i)
        group[i] = g
        stack, mem = [i], [i]
        while stack:
            j = stack.pop()
            near = np.flatnonzero((group < 0) & (np.abs(com_h - com_h[j]) < height_tol * size) & (downs @ downs[j] > cos_th))
            group[near] = g
            stack.extend(near.tolist())
            mem.extend(near.tolist())
        members.append(mem)
    out = [RestingPose(T[r], float(prob[m].sum()), downs[r]) for r, m in zip(reps, members)]
    out.sort(key=lambda r: -r.probability)
    kept = [r for r in out if r.probability >= 0.03] or out[:1]
    # a tool (no preferred upright pose) does not stand on its end: drop poses in which the object is
    # taller than 60% of the longest footprint it has when lying
    if prefer_down is None and len(kept) > 1:
        hv = np.asarray(hull_source.vertices)
        heights, foot = [], []
        for r in kept:
            w = hv @ r.object2table[:3, :3].T
            heights.append(np.ptp(w[:, 2]))
            foot.append(max(np.ptp(w[:, 0]), np.ptp(w[:, 1]), np.linalg.norm(np.ptp(w[:, :2], axis=0))))
        longest = max(foot)
        lowest = min(heights)
        # ... nor balance on an edge in a narrow basin (a plier on its side, a hammer on its head's edge)
        lying = [r for r, h in zip(kept, heights)
                 if h <= 0.6 * longest and not (h > 2.5 * lowest and r.probability < 0.12)]
        kept = lying or kept
    if prefer_down is not None:  # the preferred (upright) group even when it is a narrow basin
        d = np.asarray(prefer_down, float) / np.linalg.norm(prefer_down)
        best = max(out, key=lambda r: float(r.down_obj @ d))
        if float(best.down_obj @ d) > np.cos(np.radians(20)):
            kept = [best] + [r for r in kept if r is not best]
    return kept[:max_groups] if max_groups else kept


def _principal_extents(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Extents (descending) and axes (columns) of the minimum-volume oriented bounding box."""
    to_origin, ext = trimesh.bounds.oriented_bounds(np.asarray(v, float))
    order = np.argsort(ext)[::-1]
    axes = to_origin[:3, :3].T[:, order]
    return np.asarray(ext)[order], axes


def place_on_table(pose: RestingPose, vertices_obj: np.ndarray, yaw: float, offset_xy: np.ndarray) -> np.ndarray:
    """object2world: the resting pose, turned by ``yaw`` about world z and moved so its footprint centre
    sits at ``offset_xy`` with its lowest point exactly on z = 0."""
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    T = Rz @ pose.object2table
    v = vertices_obj @ T[:3, :3].T + T[:3, 3]
    lo, hi = v.min(0), v.max(0)
    T[:3, 3] += np.array([offset_xy[0] - (lo[0] + hi[0]) / 2, offset_xy[1] - (lo[1] + hi[1]) / 2, -lo[2]])
    return T


def camera_for(vertices_world: np.ndarray, intr: CameraIntrinsics, rng: np.random.Generator,
               elevation_deg: tuple[float, float] = (30.0, 60.0), fill: float = 0.7,
               margin_px: int = 12) -> tuple[np.ndarray, dict]:
    """cam2world looking at the object from a seeded elevation/azimuth; returns (cam2world, info)."""
    lo, hi = vertices_world.min(0), vertices_world.max(0)
    center = (lo + hi) / 2
    size = float(np.linalg.norm(hi - lo))
    el = np.radians(rng.uniform(*elevation_deg))
    az = rng.uniform(0, 2 * np.pi)
    shift = rng.uniform(-0.12, 0.12, 2) * size
    target = center + np.array([shift[0], shift[1], 0.0])
    dist = np.clip(intr.fx * size / (fill * intr.height) * rng.uniform(1.0, 1.2), MIN_CAM_DIST_M, MAX_CAM_DIST_M)
    view = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    for _ in range(30):
        eye = target + dist * view
        cam2world = look_at(eye, target)
        pc = (vertices_world - cam2world[:3, 3]) @ cam2world[:3, :3]
        uv = intr.project(pc)
        inside = (
            (pc[:, 2] > 0.1).all()
            and uv[:, 0].min() >= margin_px and uv[:, 0].max() <= intr.width - 1 - margin_px
            and uv[:, 1].min() >= margin_px and uv[:, 1].max() <= intr.height - 1 - margin_px
        )
        if inside:
            break
        if dist < MAX_CAM_DIST_M * 1.25:
            dist *= 1.06
        else:  # aim at the centre instead of the shifted target
            target = center
    info = {"elevation_deg": round(float(np.degrees(el)), 2), "azimuth_deg": round(float(np.degrees(az)), 2),
            "distance_m": round(float(dist), 4)}
    return cam2world, info
