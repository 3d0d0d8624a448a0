"""Point-set geometry shared by every stage: back-projection and part/object geometry by PCA."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from llm_handover.core.transforms import check_points, transform_points
from llm_handover.core.types import CameraIntrinsics, Mask, PartGeometry
from llm_handover.errors import EmptyMaskError, InputError


def backproject(
    depth_m: np.ndarray, intrinsics: CameraIntrinsics, mask: Mask | np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points of every valid-depth pixel (inside ``mask`` when given).

    Returns ``(points_cam (N, 3) float64, pixels (N, 2) int32 as (row, col))``; the pixel array keeps the
    point <-> pixel correspondence so 3D labels map back to image masks.
    """
    depth = np.asarray(depth_m)
    if depth.shape != intrinsics.shape:
        raise InputError(f"depth is {depth.shape} but intrinsics are for {intrinsics.shape}")
    valid = np.isfinite(depth) & (depth > 0)
    if mask is not None:
        m = mask.data if isinstance(mask, Mask) else np.asarray(mask, bool)
        if m.shape != depth.shape:
            raise InputError(f"mask is {m.shape} but depth is {depth.shape}")
        valid &= m
    rows, cols = np.nonzero(valid)
    return points_at_pixels(rows, cols, depth[rows, cols], intrinsics), np.column_stack([rows, cols]).astype(np.int32)


def points_at_pixels(rows: np.ndarray, cols: np.ndarray, z_m: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """(N, 3) camera-frame points of the full-resolution pixels (``rows``, ``cols``) at depths ``z_m``
    (a strided image's pixel k is full-resolution pixel k * stride)."""
    z = np.asarray(z_m).astype(np.float64)
    return np.column_stack([(cols - intrinsics.cx) * z / intrinsics.fx, (rows - intrinsics.cy) * z / intrinsics.fy, z])


def pixels_of(points_cam: np.ndarray, intrinsics: CameraIntrinsics, shape: tuple[int, ...],
              min_z_m: float = 1e-6) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(row, col, valid) of (N, 3) camera-frame points projected into an image of ``shape`` (H, W, ...):
    the nearest pixel; ``valid`` where the point is more than ``min_z_m`` in front of the camera and its
    pixel inside the image (row and col are 0 elsewhere)."""
    P = np.asarray(points_cam, float).reshape(-1, 3)
    row = np.zeros(len(P), int)
    col = np.zeros(len(P), int)
    valid = P[:, 2] > min_z_m
    if valid.any():
        uv = intrinsics.project(P[valid])
        c, r = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
        inside = (c >= 0) & (c < shape[1]) & (r >= 0) & (r < shape[0])
        idx = np.flatnonzero(valid)
        valid[idx[~inside]] = False
        row[idx[inside]], col[idx[inside]] = r[inside], c[inside]
    return row, col, valid


def observed_depth_at(points_cam: np.ndarray, depth_m: np.ndarray, intrinsics: CameraIntrinsics
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(depth, row, col): the depth image's value (m) at each camera-frame point's pixel -- 0 where the
    point is behind the camera, outside the image or on a pixel without depth -- and that pixel."""
    D = np.asarray(depth_m, float)
    row, col, valid = pixels_of(points_cam, intrinsics, D.shape)
    d = np.zeros(len(row))
    d[valid] = D[row[valid], col[valid]]
    return d, row, col


def pca(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(centre (3,), variances (3,), axes (3, 3))`` of (N, D) points: the eigen-decomposition of their
    covariance (``numpy.linalg.eigh``), variances ascending and ``axes[:, i]`` the i-th axis, signs as
    LAPACK returns them. The one PCA of the package; :func:`pca_axes` orders and orients it."""
    pts = np.asarray(points, float)
    centre = pts.mean(axis=0)
    centered = pts - centre
    cov = centered.T @ centered / max(len(pts) - 1, 1)
    evals, evecs = np.linalg.eigh(cov)
    return centre, evals, evecs


def pca_axes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal axes (columns of a proper rotation, largest variance first) and variances."""
    _, evals, evecs = pca(check_points(points))
    order = np.argsort(evals)[::-1]
    evals, evecs = evals[order], evecs[:, order]
    for i in range(3):  # deterministic sign: largest-magnitude component positive
        if evecs[np.argmax(np.abs(evecs[:, i])), i] < 0:
            evecs[:, i] *= -1
    if np.linalg.det(evecs) < 0:
        evecs[:, 2] *= -1
    return evecs, evals


def geometry_from_points(points: np.ndarray, name: str, frame: str = "cam") -> PartGeometry:
    """Center, axis-aligned bounds, PCA dominant axis and its length, and the PCA oriented box."""
    pts = check_points(points, f"points of {name!r}")
    if len(pts) == 0:
        raise EmptyMaskError(f"part {name!r} has no 3D points; cannot compute its geometry")
    center = pts.mean(axis=0)
    if len(pts) < 3:
        R = np.eye(3)
    else:
        R, _ = pca_axes(pts)
    local = (pts - center) @ R
    lo, hi = local.min(axis=0), local.max(axis=0)
    obb_center = center + R @ ((lo + hi) / 2)
    return PartGeometry(
        name=name,
        center=center,
        bounds_min=pts.min(axis=0),
        bounds_max=pts.max(axis=0),
        axis=R[:, 0],
        length=float(hi[0] - lo[0]),
        n_points=len(pts),
        obb_center=obb_center,
        obb_rotation=R,
        obb_extent=hi - lo,
        frame=frame,
    )


def geometry_in_frame(points_cam: np.ndarray, name: str, cam2world: np.ndarray | None) -> PartGeometry:
    """Geometry in the world frame when ``cam2world`` is known, else in the camera frame."""
    if cam2world is None:
        return geometry_from_points(points_cam, name, "cam")
    return geometry_from_points(transform_points(cam2world, points_cam), name, "world")


def largest_extent_m(points: np.ndarray, max_points: int | None = None) -> float:
    """A cloud's largest extent along its own (PCA box) axes, metres: the size the pipeline's size check and
    grounding's size rule compare with a class's range. ``max_points``: every k-th point, at most about
    that many (a faster estimate on large clouds)."""
    P = np.asarray(points, float)
    if max_points:
        P = P[:: max(len(P) // max_points, 1)]
    return float(np.max(geometry_from_points(P, "object", "cam").obb_extent))


def extrude_along_view(
    points_cam: np.ndarray,
    depth_m: float,
    step_m: float = 0.003,
    table: object | None = None,
    voxel_m: float = 0.003,
    shell_only: bool = True,
) -> np.ndarray:
    """Conservative completion of a single-view surface: every camera-frame point repeated along its
    viewing ray (away from the camera at the origin) every ``step_m`` up to ``depth_m`` -- the volume a
    part may occupy behind what the camera sees. Points below ``table`` (a ``TablePlane`` in the camera
    frame) are dropped; the result is voxel-averaged at ``voxel_m`` (0: not). Used where missing the
    hidden side is unsafe (the hand's clearance from the person's part)."""
    P = check_points(points_cam, "points_cam")
    if depth_m < 0 or step_m <= 0:
        raise InputError(f"depth_m must be >= 0 and step_m > 0, got {depth_m}, {step_m}")
    if not len(P) or depth_m == 0:
        return P.copy()
    if voxel_m > 0 and len(P) > 1:
        P, _ = voxel_mean(P, voxel_m)
    n = np.linalg.norm(P, axis=1, keepdims=True)
    d = P / np.maximum(n, 1e-9)
    ts = np.arange(step_m, depth_m + 1e-9, step_m)
    if not len(ts):  # thinner than one step (0 < depth_m < step_m): one layer at depth_m
        ts = np.array([float(depth_m)])
    if shell_only and len(P) >= 8:
        # the volume's interior never holds the point nearest to anything outside it: keep its boundary --
        # the back layer of every point, the side walls swept by the surface's rim points only
        rim = _rim_points(P, d, max(2.0 * voxel_m, 2.0 * step_m))
        Q = np.vstack([(P[rim][None] + ts[:-1, None, None] * d[rim][None]).reshape(-1, 3), P + ts[-1] * d])
    else:
        Q = (P[None, :, :] + ts[:, None, None] * d[None, :, :]).reshape(-1, 3)
    if table is not None:
        Q = Q[np.asarray(table.signed_distance(Q)) >= 0.0]
    out = np.vstack([P, Q])
    return voxel_mean(out, voxel_m)[0] if voxel_m > 0 and len(out) > 1 else out


def _rim_points(P: np.ndarray, rays: np.ndarray, radius: float, k: int = 12) -> np.ndarray:
    """Boolean mask of the rim of a surface seen along ``rays``: points whose neighbours (within
    ``radius``), projected across the ray, lie to one side (mean offset > 0.35 x radius)."""
    from scipy.spatial import cKDTree

    k = min(k, len(P))
    dist, idx = cKDTree(P).query(P, k=k, distance_upper_bound=radius)
    ok = np.isfinite(dist)
    idx = np.where(ok, idx, 0)
    off = P[idx] - P[:, None, :]
    off -= np.sum(off * rays[:, None, :], axis=-1, keepdims=True) * rays[:, None, :]
    off *= ok[..., None]
    cnt = np.maximum(ok.sum(1) - 1, 1)
    mean = off.sum(1) / cnt[:, None]
    return (np.linalg.norm(mean, axis=1) > 0.35 * radius) | (ok.sum(1) < 4)


def voxel_index(points: np.ndarray, voxel_m: float, anchor: str = "origin"
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The package's one voxel hash: ``(first, inverse, counts)`` for the occupied ``voxel_m`` cubes of
    (N, 3) points, voxels in the lexicographic order of their integer coordinates -- ``first[j]`` the index
    of voxel j's first point, ``inverse[i]`` point i's voxel, ``counts[j]`` its number of points. The grid
    is aligned to the frame's origin (``anchor="origin"``) or starts at the points' minimum corner
    (``"min"``); one integer key per voxel, so a 1-D unique."""
    pts = np.asarray(points, np.float64)
    if len(pts) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64)
    if not voxel_m > 0:
        raise InputError(f"voxel size must be > 0 metres, got {voxel_m!r}")
    if anchor == "origin":
        keys = np.floor(pts / voxel_m).astype(np.int64)
        keys -= keys.min(axis=0)
    elif anchor == "min":
        keys = np.floor((pts - pts.min(axis=0)) / voxel_m).astype(np.int64)
    else:
        raise InputError(f"voxel anchor must be 'origin' or 'min', got {anchor!r}")
    dims = keys.max(axis=0) + 1
    flat = (keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2]
    _, first, inverse, counts = np.unique(flat, return_index=True, return_inverse=True, return_counts=True)
    return first, inverse.reshape(-1), counts


def voxel_mean(points: np.ndarray, voxel: float, normals: np.ndarray | None = None):
    """``(points, normals)``: the mean point (and renormalised mean normal, None without normals) of each
    occupied ``voxel`` cube (:func:`voxel_index`, grid aligned to the origin)."""
    _, inv, counts = voxel_index(points, voxel)
    m = len(counts)
    out = np.zeros((m, 3))
    np.add.at(out, inv, points)
    out /= counts[:, None]
    if normals is None:
        return out, None
    nrm = np.zeros((m, 3))
    np.add.at(nrm, inv, normals)
    ln = np.linalg.norm(nrm, axis=1, keepdims=True)
    bad = ln[:, 0] < 1e-9
    nrm = np.where(bad[:, None], 0.0, nrm / np.maximum(ln, 1e-12))
    if bad.any():  # opposite normals cancelled: take any member's normal
        first = np.full(m, -1)
        first[inv[::-1]] = np.arange(len(points))[::-1]
        nrm[bad] = normals[first[bad]]
    return out, nrm


def estimate_normals(points: np.ndarray, knn: int = 16, voxel_m: float = 0.0,
                     viewpoint: tuple[float, float, float] | np.ndarray | None = (0.0, 0.0, 0.0)) -> np.ndarray:
    """Unit normals of (N, 3) points, oriented toward ``viewpoint`` (the camera origin for camera-frame
    points; None: as estimated). The package's one normals function; backend: open3d's legacy
    ``PointCloud.estimate_normals`` with ``knn`` nearest neighbours (a few ms on an object; the tensor API
    is ~10x slower on CPU). With ``voxel_m`` > 0 they are estimated on a voxel subsample (the first point
    of each voxel, grid at the points' minimum corner) and copied to every point of its voxel."""
    import open3d as o3d

    pts = np.asarray(points, np.float64).reshape(-1, 3)
    if len(pts) == 0:
        raise EmptyMaskError("cannot estimate normals of an empty cloud")
    if voxel_m > 0:
        rep, inverse, _ = voxel_index(pts, voxel_m, anchor="min")
    else:
        rep = inverse = np.arange(len(pts))
    sub = pts[rep]
    vp = None if viewpoint is None else np.asarray(viewpoint, float)
    if len(sub) < 3:
        n = (vp if vp is not None else np.zeros(3)) - sub
        n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)
        return n[inverse]
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(sub))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(int(min(knn, len(sub)))))
    n = np.asarray(pc.normals)
    if vp is not None:
        flip = np.einsum("ij,ij->i", n, sub - vp) > 0  # normals point back toward the viewpoint
        n[flip] *= -1
    return n[inverse]


def farthest_point_sampling(points: np.ndarray, k: int, start: int = 0, chosen: Sequence[int] = ()) -> np.ndarray:
    """The package's one furthest point sampling (greedy, numpy, O(N k)): indices of ``k`` of (N, D)
    ``points``, starting at index ``start``, or continuing from the indices already ``chosen`` (they come
    first and count toward ``k``)."""
    c = np.asarray(points, float)
    k = min(int(k), len(c))
    idx = np.empty(k, dtype=np.int64)
    if k == 0:
        return idx
    first = [int(i) for i in chosen][:k] or [int(start)]
    idx[: len(first)] = first
    d = np.min(np.linalg.norm(c[:, None] - c[first][None], axis=-1), axis=1)
    for i in range(len(first), k):
        j = int(np.argmax(d))
        idx[i] = j
        d = np.minimum(d, np.linalg.norm(c - c[j], axis=1))
    return idx


def _unit_normals(normals: np.ndarray) -> np.ndarray:
    """(N, 3) unit normals without the zero ones; :class:`InputError` with fewer than 3."""
    N = np.asarray(normals, float).reshape(-1, 3)
    if len(N) < 3:
        raise InputError(f"need at least 3 normals to estimate a cylinder axis, got {len(N)}")
    n = np.linalg.norm(N, axis=1)
    N = N[n > 1e-9] / n[n > 1e-9, None]
    if len(N) < 3:
        raise InputError("the normals are all zero; estimate normals before the cylinder axis")
    return N


def cylinder_axis_from_normals(normals: np.ndarray) -> tuple[np.ndarray, float, float]:
    """The axis of a cylinder-like surface from its normals, which are perpendicular to it: the
    eigenvector of the normals' scatter matrix with the smallest eigenvalue (a classic estimate that
    needs only part of the surface seen). Returns (unit axis, wall fraction, eigenvalue ratio): the share
    of normals within ~11 deg of perpendicular to the axis (a single view of a mug body gives 0.7-0.95; a
    view dominated by flat end faces much less), and the smallest over the middle eigenvalue (near 0 for
    a cylinder, 1 when no direction is singled out, e.g. a box's faces). The axis sign is arbitrary."""
    N = _unit_normals(normals)
    vals, vecs = np.linalg.eigh(N.T @ N / len(N))
    axis = vecs[:, 0] / np.linalg.norm(vecs[:, 0])
    return axis, float(np.mean(np.abs(N @ axis) < 0.2)), float(vals[0] / max(vals[1], 1e-12))


def cylinder_axis_with_end_faces(normals: np.ndarray, face_deg: float = 15.0,
                                  min_face_share: float = 0.1) -> tuple[np.ndarray, float, float, float]:
    """:func:`cylinder_axis_from_normals` for a view that may show a flat end face (a lying mug seen
    from its bottom): the face's normals, all along the axis, then swamp the smallest eigenvector. Three
    axes are tried -- the plain estimate, the largest flat face's mean normal (the face's normals within
    ``face_deg`` of each other, at least ``min_face_share`` of the view) and the plain estimate on the
    normals off that face -- and the one that explains the most normals as wall (perpendicular to it)
    or end face (along it) is kept; a face's axis only when the wall normals fan out around it (not a
    box's two side faces). Returns (unit axis, wall fraction, eigenvalue ratio, end-face fraction); with
    a face's axis the wall fraction and ratio are those of the normals off the end face. The axis sign
    is arbitrary."""
    N = _unit_normals(normals)
    plain = cylinder_axis_from_normals(N)
    axes = [plain[0]]
    cos_face = np.cos(np.radians(face_deg))
    seeds = N[np.linspace(0, len(N) - 1, min(len(N), 300)).astype(int)]
    counts = (np.abs(seeds @ N.T) >= cos_face).sum(axis=1)
    best = int(np.argmax(counts))
    if counts[best] >= min_face_share * len(N):
        on_face = np.abs(N @ seeds[best]) >= cos_face
        face = N[on_face] * np.sign(N[on_face] @ seeds[best])[:, None]
        axes.append(face.mean(axis=0) / np.linalg.norm(face.mean(axis=0)))
        if (~on_face).sum() >= 3:
            axes.append(cylinder_axis_from_normals(N[~on_face])[0])

    def explained(a: np.ndarray) -> float:
        c = np.abs(N @ a)
        return float(np.mean((c < 0.2) | (c > 0.94)))

    def round_wall(a: np.ndarray) -> bool:
        # a cylinder's wall normals fan out around the axis; a box's side faces give one or two directions
        w = N[np.abs(N @ a) < 0.2]
        if len(w) < 3:
            return False
        e1, e2 = plane_basis(a)
        az = np.degrees(np.arctan2(w @ e2, w @ e1)) % 360.0
        hist = np.bincount((az // 10).astype(int), minlength=36)
        return int((hist >= 0.01 * len(w)).sum()) >= 6

    axis = max([axes[0]] + [a for a in axes[1:] if round_wall(a)], key=explained)
    c = np.abs(N @ axis)
    end = c > 0.94
    if axis is axes[0]:  # no end face changes the estimate: the plain one's wall fraction and ratio
        return axis, plain[1], plain[2], float(end.mean())
    rest = N[~end] if (~end).sum() >= 3 else N
    vals = np.linalg.eigvalsh(rest.T @ rest / len(rest))
    return axis, float(np.mean(np.abs(rest @ axis) < 0.2)), float(vals[0] / max(vals[1], 1e-12)), float(end.mean())


def fit_circle(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """The package's one circle fit: Taubin's algebraic fit (Chernov's SVD form) through (N >= 3, 2)
    points, ``(centre (2,), radius)``. Unlike Kasa's fit (least squares on x^2 + y^2 + D x + E y + F),
    which shrinks the radius on the partial arcs one view sees (a 4 cm mug seen over 90-120 deg: 2.5-7.6 mm
    too small), Taubin's is nearly unbiased there (tests/core/test_core_geometry_circle.py). Collinear
    points have no finite circle: their Kasa solution (a large circle) is returned."""
    P = np.asarray(xy, float).reshape(-1, 2)
    if len(P) < 3:
        raise InputError(f"a circle needs at least 3 points, got {len(P)}")
    mean = P.mean(axis=0)
    X, Y = P[:, 0] - mean[0], P[:, 1] - mean[1]
    Z = X * X + Y * Y
    z_mean = float(Z.mean())
    if z_mean <= 0.0:
        return mean, 0.0
    z_scale = 2.0 * np.sqrt(z_mean)
    _, _, vt = np.linalg.svd(np.column_stack([(Z - z_mean) / z_scale, X, Y]), full_matrices=False)
    a, b, c = vt[2]
    a = a / z_scale
    if abs(a) < 1e-12 * max(abs(b), abs(c), 1e-300):  # collinear: no finite circle
        return _kasa_circle(P)
    d = -z_mean * a
    centre = mean - np.array([b, c]) / (2.0 * a)
    return centre, float(np.sqrt(max(b * b + c * c - 4.0 * a * d, 0.0)) / (2.0 * abs(a)))


def _kasa_circle(P: np.ndarray) -> tuple[np.ndarray, float]:
    A = np.column_stack([2.0 * P, np.ones(len(P))])
    sol, *_ = np.linalg.lstsq(A, (P ** 2).sum(axis=1), rcond=None)
    c = sol[:2]
    return c, float(np.sqrt(max(sol[2] + c @ c, 0.0)))


def _mad_cutoff(median_dev: float) -> float:
    return 3.0 * 1.4826 * median_dev + 1e-4


def robust_circle(xy: np.ndarray, iterations: int = 6, cutoff: Callable[[float], float] = _mad_cutoff,
                  until_settled: bool = True) -> tuple[np.ndarray, float, np.ndarray]:
    """:func:`fit_circle` through (N >= 3, 2) points, refitted without the points farther off the circle
    than ``cutoff(median distance off it of the kept points)`` -- by default 3 robust deviations
    (1.4826 x MAD) -- (a handle's or a trigger's points beside a round body). ``until_settled``: stop when
    the kept set stops changing (or would keep < 3 points); else run all ``iterations``. Returns
    ``(centre, radius, kept)``, ``kept`` the inliers of the returned circle."""
    P = np.asarray(xy, float).reshape(-1, 2)
    if len(P) < 3:
        raise InputError(f"a circle needs at least 3 points, got {len(P)}")
    keep = np.ones(len(P), bool)
    for _ in range(iterations):
        c, rad = fit_circle(P[keep])
        dev = np.abs(np.linalg.norm(P - c, axis=1) - rad)
        new = dev <= cutoff(float(np.median(dev[keep])))
        if new.sum() < 3 or (until_settled and np.array_equal(new, keep)):
            break
        keep = new
    return c, rad, keep


def box_distance(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Distance of (..., 3) points to the axis-aligned box [lo, hi] (0 inside)."""
    p = np.asarray(points, float)
    d = np.maximum(np.maximum(np.asarray(lo, float) - p, 0.0), p - np.asarray(hi, float))
    return np.linalg.norm(d, axis=-1)


def plane_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two orthonormal vectors spanning the plane perpendicular to ``normal`` (e.g. a table's in-plane
    axes: ``np.column_stack([P @ e1, P @ e2])`` are points' coordinates seen from above)."""
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    e1 = np.cross(n, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 1e-6:
        e1 = np.cross(n, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


# --- ray queries against triangle meshes ---------------------------------------------------------------
# open3d's RaycastingScene (Embree inside, float32) for every mesh ray query, so ray casting needs no
# ``embreex`` (which has no aarch64 wheel) and gives the same answers whether or not it is installed.


def _raycasting_scene(vertices: np.ndarray, faces: np.ndarray):
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(vertices, np.float32)),
                        o3d.core.Tensor(np.ascontiguousarray(faces, np.uint32)))
    return scene


def cast_rays(vertices: np.ndarray, faces: np.ndarray, origins: np.ndarray, directions: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """First hit of each ray on the triangle mesh ``(vertices (V, 3), faces (F, 3))``: ``(t (N,), tri (N,))``
    with ``t`` the distance along the (normalised) direction, ``inf`` and tri ``-1`` where a ray misses."""
    import open3d as o3d

    O = np.asarray(origins, float).reshape(-1, 3)
    D = np.asarray(directions, float).reshape(-1, 3)
    if len(O) != len(D):
        raise InputError(f"cast_rays: {len(O)} origins but {len(D)} directions; give one direction per origin")
    D = D / np.maximum(np.linalg.norm(D, axis=1, keepdims=True), 1e-12)
    if len(O) == 0 or len(faces) == 0:
        return np.full(len(O), np.inf), np.full(len(O), -1, np.int64)
    rays = o3d.core.Tensor(np.hstack([O, D]).astype(np.float32))
    ans = _raycasting_scene(vertices, faces).cast_rays(rays)
    t = ans["t_hit"].numpy().astype(np.float64)
    tri = ans["primitive_ids"].numpy().astype(np.int64)
    miss = ~np.isfinite(t)
    tri[miss] = -1
    t[miss] = np.inf
    return t, tri


def ray_hits(vertices: np.ndarray, faces: np.ndarray, origins: np.ndarray, directions: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(locations (M, 3), ray_index (M,), tri (M,))`` of the rays that hit the mesh, first hit only
    (the answer of trimesh's ``mesh.ray.intersects_location(..., multiple_hits=False)``)."""
    O = np.asarray(origins, float).reshape(-1, 3)
    D = np.asarray(directions, float).reshape(-1, 3)
    t, tri = cast_rays(vertices, faces, O, D)
    idx = np.flatnonzero(tri >= 0)
    Dn = D[idx] / np.maximum(np.linalg.norm(D[idx], axis=1, keepdims=True), 1e-12)
    return O[idx] + t[idx, None] * Dn, idx, tri[idx]


def points_in_convex_hull(vertices: np.ndarray, faces: np.ndarray, face_normals: np.ndarray,
                          points: np.ndarray, tol_m: float = 1e-9) -> np.ndarray:
    """Boolean mask of (N, 3) points inside a convex mesh with outward ``face_normals`` (its half-spaces;
    no ray casting)."""
    P = np.asarray(points, float).reshape(-1, 3)
    Nf = np.asarray(face_normals, float).reshape(-1, 3)
    v0 = np.asarray(vertices, float)[np.asarray(faces)[:, 0]]
    offsets = np.einsum("ij,ij->i", Nf, v0)
    return np.all(P @ Nf.T - offsets[None, :] <= tol_m, axis=1)
