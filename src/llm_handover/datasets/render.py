"""Ray-cast RGB-D renderer with RealSense-D455-like depth artefacts.

:func:`raycast` renders noise-free z-depth, per-pixel geometry labels and normals with Open3D's
``RaycastingScene`` (rays are built here so pixel (row, col) looks along ``K^-1 [col, row, 1]``, the same
convention as :func:`llm_handover.core.geometry.backproject`; ``t_hit`` along such a ray is the z-depth).
:func:`shade` turns that into a colour image (per-material procedural textures, Lambert + Blinn-Phong,
cast shadows), :func:`realsense_depth` into a measured depth image:

* axial noise sigma(z) = 0.0022 z^2 m (D455: subpixel 0.08 px, baseline 95 mm, f ~ 390 px), half of it
  spatially correlated, plus a little lateral jitter; quantised to 1 mm;
* invalid depth at silhouette edges (depth discontinuities), in the stereo occlusion band left of
  foreground objects (the right imager cannot see it), where the incidence angle is steep (> ~75 deg),
  beyond 6 m, and in a few random holes.

Ground-truth masks come from the noise-free label image, never from the noisy depth.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
import open3d as o3d
from scipy import ndimage

from llm_handover.core.transforms import invert_transform
from llm_handover.core.types import CameraIntrinsics

#: RealSense D455 colour-aligned depth at 640x480 (typical factory calibration).
D455_INTRINSICS = CameraIntrinsics(fx=386.6, fy=386.2, cx=321.4, cy=238.7, width=640, height=480, depth_scale=0.001)
#: D455 stereo baseline (m) and depth noise coefficient sigma = K z^2.
D455_BASELINE_M = 0.095
D455_NOISE_K = 0.0022
MAX_RANGE_M = 6.0

BACKGROUND = -1
TABLE = 0

_THREADPOOLS: list = []
_F = TypeVar("_F", bound=Callable[..., Any])


def single_threaded_blas() -> contextlib.AbstractContextManager:
    """A context limiting BLAS to one thread. Rendering does many (N, 3) @ (3, k) products on image-size
    arrays; a threaded OpenBLAS spin-waits on them, which on a loaded 2-core machine cost ~25 ms of CPU
    per 640x480 product instead of ~1 ms. No-op without threadpoolctl (a scikit-learn dependency)."""
    if not _THREADPOOLS:
        try:
            from threadpoolctl import ThreadpoolController
        except ImportError:
            _THREADPOOLS.append(None)
        else:
            _THREADPOOLS.append(ThreadpoolController())
    ctl = _THREADPOOLS[0]
    return contextlib.nullcontext() if ctl is None else ctl.limit(limits=1, user_api="blas")


def _blas1(fn: _F) -> _F:
    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with single_threaded_blas():
            return fn(*args, **kwargs)

    return wrapper  # type: ignore[return-value]


@dataclass
class Raycast:
    """Noise-free render. ``label``: -1 background, 0 table, k >= 1 the k-th added geometry.
    ``depth``: z-depth in metres (0 on background). ``normals``: world-frame unit normals facing the
    camera. ``points``: world-frame hit points. ``rays``: world-frame ray directions (z-depth scaled)."""

    depth: np.ndarray
    label: np.ndarray
    normals: np.ndarray
    points: np.ndarray
    rays: np.ndarray
    origin: np.ndarray
    scene: o3d.t.geometry.RaycastingScene
    primitive_ids: np.ndarray | None = None
    primitive_uvs: np.ndarray | None = None
    #: (H, W) 1 / |rays| (float32); None -> computed where needed.
    ray_inv_norm: np.ndarray | None = None
    #: (2, 3) world min / max corner of everything in ``scene`` (the possible shadow casters); None when
    #: the scene holds no geometry.
    occluder_bounds: np.ndarray | None = None
    #: the camera of the render (lets later stages project world points into it); None when unknown.
    cam2world: np.ndarray | None = None
    intrinsics: CameraIntrinsics | None = None


_RAYS: dict[tuple, np.ndarray] = {}
_RAY_INV_NORM: dict[tuple, np.ndarray] = {}
#: half size of the table slab's top face (m); see :func:`table_mesh`.
TABLE_HALF_SIZE_M = 1.5


def _intr_key(intr: CameraIntrinsics) -> tuple:
    return (intr.fx, intr.fy, intr.cx, intr.cy, intr.width, intr.height)


def pixel_rays_cam(intr: CameraIntrinsics) -> np.ndarray:
    """(H, W, 3) float32 camera-frame ray directions with z = 1 (so the hit distance is the z-depth)."""
    key = _intr_key(intr)
    if key not in _RAYS:
        _RAYS[key] = _pixel_rays(intr).astype(np.float32)
    return _RAYS[key]


def pixel_ray_inv_norm(intr: CameraIntrinsics) -> np.ndarray:
    """(H, W) float32 1 / |ray| of :func:`pixel_rays_cam` (the same in every frame: rotations keep lengths)."""
    key = _intr_key(intr)
    if key not in _RAY_INV_NORM:
        _RAY_INV_NORM[key] = (1.0 / np.linalg.norm(_pixel_rays(intr), axis=-1)).astype(np.float32)
    return _RAY_INV_NORM[key]


def _pixel_rays(intr: CameraIntrinsics) -> np.ndarray:
    cols, rows = np.meshgrid(np.arange(intr.width, dtype=np.float64), np.arange(intr.height, dtype=np.float64))
    return np.stack([(cols - intr.cx) / intr.fx, (rows - intr.cy) / intr.fy, np.ones_like(cols)], -1)


def table_mesh(size: float = 2 * TABLE_HALF_SIZE_M, thickness: float = 0.04) -> tuple[np.ndarray, np.ndarray]:
    """A table slab centred at the world origin, top face at z = 0."""
    h = size / 2
    v = np.array([[x, y, z] for z in (-thickness, 0.0) for y in (-h, h) for x in (-h, h)], float)
    f = np.array([[4, 5, 7], [4, 7, 6], [0, 3, 1], [0, 2, 3], [0, 1, 5], [0, 5, 4], [2, 6, 7], [2, 7, 3],
                  [0, 4, 6], [0, 6, 2], [1, 3, 7], [1, 7, 5]])
    return v, f


def _pixel_box(vertices_world: np.ndarray, intr: CameraIntrinsics, cam2world: np.ndarray,
               margin: int = 2) -> tuple[int, int, int, int] | None:
    """(r0, r1, c0, c1) pixel window that contains every ray that can hit the convex hull of
    ``vertices_world``; None when some vertex is not in front of the camera (then cast every ray)."""
    pc = (np.asarray(vertices_world, float) - cam2world[:3, 3]) @ cam2world[:3, :3]
    if len(pc) == 0:
        return 0, 0, 0, 0
    if pc[:, 2].min() <= 1e-3:
        return None
    u = intr.fx * pc[:, 0] / pc[:, 2] + intr.cx
    v = intr.fy * pc[:, 1] / pc[:, 2] + intr.cy
    c0 = int(np.clip(np.floor(u.min()) - margin, 0, intr.width))
    c1 = int(np.clip(np.ceil(u.max()) + margin + 1, 0, intr.width))
    r0 = int(np.clip(np.floor(v.min()) - margin, 0, intr.height))
    r1 = int(np.clip(np.ceil(v.max()) + margin + 1, 0, intr.height))
    return r0, max(r1, r0), c0, max(c1, c0)


@_blas1
def raycast(geoms_world: list[tuple[np.ndarray, np.ndarray]], intr: CameraIntrinsics, cam2world: np.ndarray,
            table: bool = True) -> Raycast:
    """Render ``geoms_world`` ((vertices, faces) in the world frame) plus the table.

    The table top (z = 0, |x|, |y| <= 1.5 m, seen from above) is intersected analytically; only the
    pixel window around the projected objects is ray-cast (Open3D/Embree, one thread), so the cost
    follows the object's image size, not the image's. The ray-casting scene holds the objects only (the
    table cannot occlude anything lit from above, so shadow rays need not test it)."""
    scene = o3d.t.geometry.RaycastingScene()
    ids = {}
    for k, (v, f) in enumerate(geoms_world):
        gid = scene.add_triangles(o3d.core.Tensor(np.asarray(v, np.float32)), o3d.core.Tensor(np.asarray(f, np.uint32)))
        ids[gid] = k + 1
    R = cam2world[:3, :3].astype(np.float32)
    t = cam2world[:3, 3]
    d_cam = pixel_rays_cam(intr)
    H, W = d_cam.shape[:2]
    d_world = (d_cam.reshape(-1, 3) @ R.T).reshape(H, W, 3)
    depth = np.zeros((H, W), np.float32)
    label = np.full((H, W), BACKGROUND, np.int32)
    normals = np.zeros((H, W, 3), np.float32)
    prim = np.full((H, W), o3d.t.geometry.RaycastingScene.INVALID_ID, np.uint32)
    uvs = np.zeros((H, W, 2), np.float32)
    if table and t[2] > 0:
        dz = d_world[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            th = np.float32(-t[2]) / dz
        down = dz < 0
        th = np.where(down, th, np.float32(0.0))
        x = np.float32(t[0]) + d_world[..., 0] * th
        y = np.float32(t[1]) + d_world[..., 1] * th
        on = down & (np.abs(x) <= TABLE_HALF_SIZE_M) & (np.abs(y) <= TABLE_HALF_SIZE_M)
        depth[on] = th[on]
        label[on] = TABLE
        normals[..., 2] = np.where(on, np.float32(1.0), np.float32(0.0))
        prim[on] = (y[on] > x[on]).astype(np.uint32)  # the top face's two triangles (faces 0 and 1)
    elif table:  # camera at or below the table top: ray-cast the slab like any geometry
        gid = scene.add_triangles(*[o3d.core.Tensor(np.asarray(a, dt)) for a, dt in zip(table_mesh(), (np.float32, np.uint32))])
        ids[gid] = TABLE
    if ids:
        verts = np.vstack([np.asarray(v, float) for v, _ in geoms_world]) if geoms_world else np.zeros((0, 3))
        box = None if (table and t[2] <= 0) else _pixel_box(verts, intr, cam2world)
        r0, r1, c0, c1 = (0, H, 0, W) if box is None else box
        if r1 > r0 and c1 > c0:
            dw = d_world[r0:r1, c0:c1]
            rays = np.empty(dw.shape[:2] + (6,), np.float32)
            rays[..., :3] = t
            rays[..., 3:] = dw
            ans = scene.cast_rays(o3d.core.Tensor(rays), nthreads=1)
            thit = ans["t_hit"].numpy()
            win = (slice(r0, r1), slice(c0, c1))
            # an object hit counts unless the analytic table top is nearer (a mesh poking below z = 0)
            hit = np.isfinite(thit) & ((label[win] != TABLE) | (thit <= depth[win]))
            gid = ans["geometry_ids"].numpy().astype(np.int64)
            lut = np.full(max(ids) + 2, BACKGROUND, np.int32)
            for g, k in ids.items():
                lut[g] = k
            n = ans["primitive_normals"].numpy()
            flip = np.einsum("ijk,ijk->ij", n, dw) > 0
            n[flip] *= -1
            depth[win] = np.where(hit, thit, depth[win])
            label[win] = np.where(hit, lut[np.clip(gid, 0, len(lut) - 1)], label[win])
            normals[win] = np.where(hit[..., None], n, normals[win])
            prim[win] = np.where(hit, ans["primitive_ids"].numpy(), prim[win])
            uvs[win] = np.where(hit[..., None], ans["primitive_uvs"].numpy(), uvs[win])
    pts = np.empty((H, W, 3), np.float32)
    for ch in range(3):  # t + d depth, channel by channel (no (H, W, 1) broadcasting)
        np.multiply(d_world[..., ch], depth, out=pts[..., ch])
        pts[..., ch] += np.float32(t[ch])
    bounds = None
    if ids:
        allv = np.vstack([np.asarray(v, float) for v, _ in geoms_world] + ([table_mesh()[0]] if TABLE in ids.values() else []))
        bounds = np.stack([allv.min(0), allv.max(0)])
    return Raycast(depth=depth, label=label, normals=normals, points=pts, rays=d_world, origin=t, scene=scene,
                   primitive_ids=prim, primitive_uvs=uvs, ray_inv_norm=pixel_ray_inv_norm(intr), occluder_bounds=bounds,
                   cam2world=np.asarray(cam2world, float), intrinsics=intr)


def interpolate_vertex_colors(rc: Raycast, sel: np.ndarray, faces: np.ndarray, colors: np.ndarray) -> np.ndarray:
    """Barycentric interpolation of per-vertex colours at the pixels ``sel`` that hit this geometry."""
    prim = rc.primitive_ids[sel].astype(np.int64)
    uv = rc.primitive_uvs[sel]
    f = faces[np.clip(prim, 0, len(faces) - 1)]
    w0 = 1.0 - uv[:, 0] - uv[:, 1]
    return colors[f[:, 0]] * w0[:, None] + colors[f[:, 1]] * uv[:, 0:1] + colors[f[:, 2]] * uv[:, 1:2]


# ------------------------------------------------------------------------------------------------ textures
def _hash(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, seed: int) -> np.ndarray:
    h = (ix.astype(np.int64) * 73856093) ^ (iy.astype(np.int64) * 19349663) ^ (iz.astype(np.int64) * 83492791) ^ (seed * 2654435761)
    h = (h ^ (h >> 13)) * 1274126177
    h = h ^ (h >> 16)
    return (h & 0xFFFFFF).astype(np.float64) / float(0xFFFFFF)


def value_noise(p: np.ndarray, freq: float, seed: int = 0) -> np.ndarray:
    """Smooth 3D value noise in [0, 1] at points ``p`` (N, 3) with ``freq`` cells per metre."""
    q = np.asarray(p, float) * freq
    i = np.floor(q)
    f = q - i
    f = f * f * (3 - 2 * f)
    i = i.astype(np.int64)
    out = np.zeros(len(q))
    for dx in (0, 1):
        wx = f[:, 0] if dx else 1 - f[:, 0]
        for dy in (0, 1):
            wy = f[:, 1] if dy else 1 - f[:, 1]
            for dz in (0, 1):
                wz = f[:, 2] if dz else 1 - f[:, 2]
                out += wx * wy * wz * _hash(i[:, 0] + dx, i[:, 1] + dy, i[:, 2] + dz, seed)
    return out


def value_noise2d(x: np.ndarray, y: np.ndarray, freq: float, seed: int = 0) -> np.ndarray:
    """Smooth 2D value noise in [0, 1]."""
    qx, qy = x * freq, y * freq
    ix, iy = np.floor(qx), np.floor(qy)
    fx, fy = qx - ix, qy - iy
    fx, fy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
    ix, iy = ix.astype(np.int64), iy.astype(np.int64)
    z = np.zeros_like(ix)
    a = _hash(ix, iy, z, seed)
    b = _hash(ix + 1, iy, z, seed)
    c = _hash(ix, iy + 1, z, seed)
    d = _hash(ix + 1, iy + 1, z, seed)
    return (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy


def fbm2d(x: np.ndarray, y: np.ndarray, freq: float, seed: int = 0, octaves: int = 3) -> np.ndarray:
    out, amp, tot = np.zeros(x.shape), 1.0, 0.0
    for o in range(octaves):
        out += amp * value_noise2d(x, y, freq * 2**o, seed + 17 * o)
        tot += amp
        amp *= 0.5
    return out / tot


def fbm(p: np.ndarray, freq: float, seed: int = 0, octaves: int = 3) -> np.ndarray:
    out, amp, tot = np.zeros(len(p)), 1.0, 0.0
    for o in range(octaves):
        out += amp * value_noise(p, freq * 2**o, seed + 17 * o)
        tot += amp
        amp *= 0.5
    return out / tot


def material_albedo(kind: str, rgb: np.ndarray, p_obj: np.ndarray, seed: int) -> np.ndarray:
    """Per-point albedo (N, 3) in linear [0, 1] for a material ``kind`` at object-frame points."""
    base = np.asarray(rgb, float) ** 2.2
    n = len(p_obj)
    if n == 0:
        return np.zeros((0, 3))
    if kind == "wood":
        warp = fbm(p_obj, 40.0, seed, 2)
        rings = 0.5 + 0.5 * np.sin(2 * np.pi * (np.hypot(p_obj[:, 1], p_obj[:, 2]) * 220.0 + 4.0 * warp))
        f = 0.78 + 0.3 * rings**3 + 0.1 * (value_noise(p_obj * np.array([3, 60, 60]), 30.0, seed + 3) - 0.5)
    elif kind == "brushed":
        streak = value_noise(p_obj * np.array([0.02, 1.0, 1.0]), 900.0, seed)
        f = 0.9 + 0.18 * (streak - 0.5) + 0.06 * (fbm(p_obj, 60.0, seed + 1, 2) - 0.5)
    elif kind == "metal":
        f = 0.92 + 0.12 * (fbm(p_obj, 120.0, seed, 2) - 0.5)
    elif kind == "rubber":
        f = 0.9 + 0.2 * (value_noise(p_obj, 1500.0, seed) - 0.5) + 0.1 * (fbm(p_obj, 80.0, seed + 1, 2) - 0.5)
    elif kind == "label":
        zc = np.floor(p_obj[:, 2] * 260).astype(np.int64)
        ac = np.floor((np.arctan2(p_obj[:, 1], p_obj[:, 0]) + np.pi) * 28).astype(np.int64)
        row_text = _hash(zc, np.zeros_like(zc), np.zeros_like(zc), seed) < 0.35
        glyph = _hash(ac, zc // 1, np.ones_like(zc), seed + 1) < 0.5
        band = (np.floor(p_obj[:, 2] * 45).astype(np.int64) % 5) == 0
        f = np.where(row_text & glyph, 0.25, 1.0)
        f = np.where(band, 0.55, f)
    elif kind == "bristle":
        f = 0.8 + 0.35 * (value_noise(p_obj * np.array([1, 1, 0.1]), 2500.0, seed) - 0.5)
    else:  # plastic, ceramic, anything else: a faint mottling
        f = 0.96 + 0.08 * (fbm(p_obj, 70.0, seed, 2) - 0.5)
    return np.clip(base[None, :] * f[:, None], 0, 1)


TABLE_TEX_SIZE = 1024
TABLE_TEX_M_PER_PX = 0.002


def _table_texture_raw(style: int, seed: int) -> np.ndarray:
    """(S, S, 3) linear albedo tile covering TABLE_TEX_SIZE * TABLE_TEX_M_PER_PX metres."""
    n = TABLE_TEX_SIZE
    rng = np.random.default_rng(seed)
    g = (np.arange(n) + 0.5) * TABLE_TEX_M_PER_PX
    y = g[:, None]  # the row coordinate (planks run along x): row-only terms broadcast over the columns
    m = n // 8
    gc = (np.arange(m) + 0.5) * TABLE_TEX_M_PER_PX * 8
    xc, yc = [a.ravel() for a in np.meshgrid(gc, gc)]
    if style in (0, 1):
        base = np.array([[0.62, 0.43, 0.26], [0.78, 0.62, 0.44]][style])
        plank_w = n * TABLE_TEX_M_PER_PX / 14
        k = np.floor(y / plank_w).astype(np.int64)
        tone = 0.86 + 0.26 * _hash(k, np.zeros_like(k), np.zeros_like(k), seed)
        kc = np.floor(yc / plank_w)
        warp = ndimage.zoom(fbm2d(xc * 0.12 + kc * 3.7, yc, 30.0, seed, 3).reshape(m, m), 8, order=1)
        grain = 0.5 + 0.5 * np.sin(2 * np.pi * (y * 160.0 + 5.0 * warp))
        fine = ndimage.uniform_filter1d(rng.random((n, n)), 15, axis=1)
        dist = np.abs(y / plank_w - np.round(y / plank_w)) * plank_w
        seam = np.where(dist < 0.0012, 0.6, 1.0)
        f = tone * (0.9 + 0.1 * grain**3 + 0.2 * (fine - 0.5)) * seam
    else:
        base = np.array([[0.85, 0.85, 0.82], [0.55, 0.56, 0.58]][style - 2])
        blotch = ndimage.zoom(fbm2d(xc, yc, 30.0, seed, 3).reshape(m, m), 8, order=1)
        f = 0.95 + 0.1 * (blotch - 0.5) + 0.04 * (rng.random((n, n)) - 0.5)
    out = np.empty((n, n, 3), np.float32)
    for ch, b in enumerate(base**2.2):  # channel by channel: no (n, n, 1) x (3,) broadcasting
        out[..., ch] = np.clip(b * f, 0, 1)
    return out


_TABLE_CACHE: dict[int, tuple[np.ndarray, np.ndarray]] = {}
_TABLE_PACKED: dict[int, np.ndarray] = {}


def table_texture(style: int) -> tuple[np.ndarray, np.ndarray]:
    """(sharp, blurred) tiles of a table style; the blurred one stands in for a coarser mip level."""
    if style not in _TABLE_CACHE:
        sharp = _table_texture_raw(style, 1234 + style)
        blurred = np.empty_like(sharp)
        for ch in range(3):  # = gaussian_filter(sharp, sigma=(2.5, 2.5, 0)), one contiguous plane at a time
            blurred[..., ch] = ndimage.gaussian_filter(np.ascontiguousarray(sharp[..., ch]), sigma=2.5, mode="wrap")
        _TABLE_CACHE[style] = (sharp, blurred)
    return _TABLE_CACHE[style]


def _table_packed(style: int) -> np.ndarray:
    """(S * S, 8) float32 texels [sharp rgb, 0, blurred rgb, 0]: one gather fetches both levels."""
    if style not in _TABLE_PACKED:
        sharp, blurred = table_texture(style)
        packed = np.zeros((TABLE_TEX_SIZE * TABLE_TEX_SIZE, 8), np.float32)
        packed[:, 0:3] = sharp.reshape(-1, 3)
        packed[:, 4:7] = blurred.reshape(-1, 3)
        _TABLE_PACKED[style] = packed
    return _TABLE_PACKED[style]


def table_albedo(p_world: np.ndarray, style: int, seed: int, footprint_m: np.ndarray | None = None) -> np.ndarray:
    """Table top texture (wooden planks, light wood, white laminate, grey linoleum): a cached tile,
    rotated and shifted per scene by ``seed``, sampled at the world x-y of each point (``p_world``: (N, 2)
    or (N, 3); only x and y are read). ``footprint_m``: the size of each pixel on the table; where it
    exceeds a texel the blurred tile is blended in, so far and grazing table regions do not alias into
    moire. Returns (N, 3) float32 linear albedo (a view of the channel-planar
    :func:`table_albedo_planar`)."""
    return table_albedo_planar(p_world[:, 0], p_world[:, 1], style, seed, footprint_m).T


def table_albedo_planar(x_world: np.ndarray, y_world: np.ndarray, style: int, seed: int,
                        footprint_m: np.ndarray | None = None) -> np.ndarray:
    """:func:`table_albedo` at world coordinates ``x_world``, ``y_world`` (any equal shapes, N elements), as a
    (3, N) array."""
    packed = _table_packed(style)
    rng = np.random.default_rng(seed)
    a = rng.uniform(0, np.pi)
    c, s = np.float32(np.cos(a)), np.float32(np.sin(a))
    px = np.asarray(x_world, np.float32)
    py = np.asarray(y_world, np.float32)
    inv = np.float32(1.0 / TABLE_TEX_M_PER_PX)
    mask = TABLE_TEX_SIZE - 1  # the tile size is a power of two: & mask == % size, also below zero
    x = (c * px - s * py + np.float32(rng.uniform(0, 2))) * inv
    y = (s * px + c * py + np.float32(rng.uniform(0, 2))) * inv
    flat = (np.floor(y).astype(np.int32) & mask) * TABLE_TEX_SIZE + (np.floor(x).astype(np.int32) & mask)
    flat = flat.reshape(-1)
    both = np.take(packed, flat, axis=0).T  # (8, N) view: sharp rgb, 0, blurred rgb, 0
    out = np.empty((3, len(flat)), np.float32)
    if footprint_m is None:
        out[:] = both[0:3]
        return out
    w = np.clip((np.asarray(footprint_m, np.float32).reshape(-1) / np.float32(TABLE_TEX_M_PER_PX) - np.float32(0.7))
                / np.float32(1.5), 0, 1)
    for ch in range(3):  # sharp + (blurred - sharp) w, channel by channel (no (N, 3) broadcasting)
        np.subtract(both[4 + ch], both[ch], out=out[ch])
        out[ch] *= w
        out[ch] += both[ch]
    return out


# ------------------------------------------------------------------------------------------------ shading
@dataclass(frozen=True)
class Lighting:
    light_dir: np.ndarray  # unit, world frame, from the surface toward the light
    ambient: float = 0.35
    diffuse: float = 0.8
    table_style: int = 0


def random_lighting(rng: np.random.Generator) -> Lighting:
    el = np.radians(rng.uniform(45, 75))
    az = rng.uniform(0, 2 * np.pi)
    d = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    return Lighting(d, ambient=float(rng.uniform(0.28, 0.42)), diffuse=float(rng.uniform(0.7, 0.9)),
                    table_style=int(rng.integers(4)))


_VIGNETTE: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}


def _vignette_and_wall(H: int, W: int) -> tuple[np.ndarray, np.ndarray]:
    if (H, W) not in _VIGNETTE:
        yy, xx = np.mgrid[0:H, 0:W]
        vign = 1.0 - 0.09 * (((xx - W / 2) / (W / 2)) ** 2 + ((yy - H / 2) / (H / 2)) ** 2)
        rows = np.linspace(0.0, 1.0, H)[:, None, None]
        wall = np.broadcast_to((0.32 + 0.1 * rows) * np.array([1.0, 0.97, 0.92]), (H, W, 3)) ** 2.2
        _VIGNETTE[(H, W)] = (vign.astype(np.float32), np.ascontiguousarray(wall, dtype=np.float32))
    return _VIGNETTE[(H, W)]


def _vignette_and_wall_planar(H: int, W: int) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) vignette and the (3, H * W) channel-planar wall colour."""
    key = ("planar", H, W)
    if key not in _VIGNETTE:
        vign, wall = _vignette_and_wall(H, W)
        _VIGNETTE[key] = (vign, np.ascontiguousarray(wall.reshape(-1, 3).T))  # type: ignore[index]
    return _VIGNETTE[key]  # type: ignore[index]


_BANKS: dict[tuple, np.ndarray] = {}


def _bank(kind: str, shape: tuple[int, ...]) -> np.ndarray:
    """A fixed, process-wide field of random numbers twice the image size; scenes take seeded windows of
    it (drawing 300k fresh normals per image costs more than the rest of the shading)."""
    key = (kind, shape)
    if key not in _BANKS:
        g = np.random.default_rng(20240611 + len(kind))
        big = (shape[0] * 2, shape[1] * 2) + tuple(shape[2:])
        _BANKS[key] = (g.standard_normal(big, dtype=np.float32) if kind == "normal"
                       else g.random(big, dtype=np.float32))
    return _BANKS[key]


def warm_caches(intr: CameraIntrinsics = D455_INTRINSICS) -> None:
    """Build the process-wide tables (table tiles, noise banks, pixel rays, vignette) now, e.g. before
    forking workers, so the workers share them instead of each building its own."""
    H, W = intr.height, intr.width
    for style in range(4):
        _table_packed(style)
    _bank("normal", (H, W, 3))
    _bank("normal", (H, W))
    _bank("uniform", (H, W))
    pixel_rays_cam(intr)
    pixel_ray_inv_norm(intr)
    _vignette_and_wall_planar(H, W)


def random_field(rng: np.random.Generator, kind: str, shape: tuple[int, ...]) -> np.ndarray:
    """A (H, W[, C]) window of the normal/uniform bank at a seeded offset (optionally flipped)."""
    b = _bank(kind, shape)
    r0 = int(rng.integers(0, shape[0]))
    c0 = int(rng.integers(0, shape[1]))
    w = b[r0 : r0 + shape[0], c0 : c0 + shape[1]]
    f = int(rng.integers(4))
    if f & 1:
        w = w[::-1]
    if f & 2:
        w = w[:, ::-1]
    return w


_GAMMA_LUT = (np.linspace(0.0, 1.0, 4096, dtype=np.float32) ** np.float32(1 / 2.2) * 255.0).astype(np.float32)


def _inv_norm(rc: Raycast) -> np.ndarray:
    if rc.ray_inv_norm is not None:
        return rc.ray_inv_norm
    r = rc.rays
    return (1.0 / np.sqrt(r[..., 0] ** 2 + r[..., 1] ** 2 + r[..., 2] ** 2)).astype(np.float32)


def _shadow_candidates(rc: Raycast, light_dir: np.ndarray, lit: np.ndarray) -> np.ndarray:
    """Flat indices of the lit pixels whose shadow ray may hit an occluder: every lit non-table pixel,
    and the lit table pixels inside the (conservative) x-y box of the occluders' bounding box projected
    along the light onto the table. The others cannot be shadowed."""
    lab = rc.label.ravel()
    if rc.occluder_bounds is None:
        return np.zeros(0, np.int64)
    lo, hi = rc.occluder_bounds
    L = np.asarray(light_dir, float)
    if L[2] <= 1e-6:  # light at or below the horizon: test everything
        return np.flatnonzero(lit)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    proj = corners[:, :2] - (corners[:, 2:3] / L[2]) * L[None, :2]
    m = 0.01  # the ray origin offset, tnear and float slack
    bx0, by0 = proj.min(0) - m
    bx1, by1 = proj.max(0) + m
    H, W = rc.depth.shape
    r0, r1, c0, c1 = 0, H, 0, W
    if rc.cam2world is not None and rc.intrinsics is not None:  # only the pixels that can see the box
        box = np.array([[x, y, 0.0] for x in (bx0, bx1) for y in (by0, by1)])
        win = _pixel_box(box, rc.intrinsics, rc.cam2world, margin=1)
        if win is not None:
            r0, r1, c0, c1 = win
    near = np.zeros((H, W), bool)
    px = rc.points[r0:r1, c0:c1, 0]
    py = rc.points[r0:r1, c0:c1, 1]
    near[r0:r1, c0:c1] = (px >= bx0) & (px <= bx1) & (py >= by0) & (py <= by1)
    return np.flatnonzero(lit & ((lab != TABLE) | near.ravel()))


@_blas1
def shade(rc: Raycast, albedo: np.ndarray, specular: np.ndarray, shininess: np.ndarray, light: Lighting,
          rng: np.random.Generator) -> np.ndarray:
    """Colour image (H, W, 3) uint8 from per-pixel linear albedo (H, W, 3) and specular parameters
    (``specular``/``shininess`` are used on object pixels; the table gets a faint fixed highlight)."""
    H, W = rc.depth.shape
    lab = rc.label.ravel()
    hit = lab != BACKGROUND
    n = rc.normals.reshape(-1, 3)
    p = rc.points.reshape(-1, 3)
    d = rc.rays.reshape(-1, 3)
    inv = _inv_norm(rc).ravel()
    L = light.light_dir.astype(np.float32)
    fl = np.array([-L[0], -L[1], 0.6], np.float32)
    fl /= np.linalg.norm(fl)
    n_dots = n @ np.stack([L, fl], 1)  # (N, 2): n.L and n.fill, one (single-threaded) BLAS product
    ndl = np.clip(n_dots[:, 0], 0, 1)
    ndl[~hit] = 0
    # cast shadows: occlusion test from each lit point toward the light (only where a caster can be)
    lit = ndl > 0
    vis = lit.astype(np.float32)
    cand = _shadow_candidates(rc, L, lit)
    if len(cand):
        rays = np.empty((len(cand), 6), np.float32)
        rays[:, :3] = np.take(p, cand, axis=0) + np.take(n, cand, axis=0) * np.float32(1e-3)
        rays[:, 3:] = L
        occ = rc.scene.test_occlusions(o3d.core.Tensor(rays), tnear=1e-4, tfar=10.0, nthreads=1).numpy()
        vis[cand] = ~occ
    fill = np.float32(0.15) * np.clip(n_dots[:, 1], 0, 1)
    shade_f = np.float32(light.ambient) + fill + np.float32(light.diffuse) * ndl * vis
    # view direction v = -ray / |ray| (the hit point lies on the ray), half vector h = (v + L) / |v + L|
    d_dots = d @ np.stack([np.array([0, 0, 1], np.float32), L], 1)  # (N, 2): d_z and d.L
    vz = d_dots[:, 0] * -inv
    vl = d_dots[:, 1] * -inv
    # the table (normal +z): a faint, broad highlight, n.h = h_z = (v_z + L_z) / sqrt(2 + 2 v.L)
    hz = np.clip((vz + L[2]) / np.sqrt(np.maximum(2.0 + 2.0 * vl, 1e-12)), 0, 1)
    hz2 = hz * hz
    hz4 = hz2 * hz2
    spec = np.where(lab == TABLE, np.float32(0.06) * hz4 * hz4 * hz4 * vis, np.float32(0.0))
    obj = np.flatnonzero(lab > 0)
    if len(obj):
        no = np.take(n, obj, axis=0)
        v = np.take(d, obj, axis=0) * -inv[obj, None]
        h = v + L
        h /= np.sqrt((h * h).sum(1, keepdims=True))
        ndh = np.clip((no * h).sum(1), 0, 1)
        spec[obj] = specular.ravel()[obj] * ndh ** shininess.ravel()[obj] * vis[obj]
        # soft ambient occlusion: object points close to the table are a little darker
        shade_f[obj] -= np.float32(0.25 * light.ambient) * np.exp(-np.clip(p[obj, 2], 0, None) / np.float32(0.01))
    # compose channel-planar (3, H * W): no (N, 3) x (N, 1) broadcasting
    vign, wall_p = _vignette_and_wall_planar(H, W)
    rad = albedo.reshape(-1, 3).T * shade_f
    rad += spec * np.float32(0.8)
    img = np.where(hit, rad, wall_p)
    img *= np.float32(4095)
    # gamma by table; mode="clip" clamps the index, i.e. the radiance to [0, 1]
    img = np.take(_GAMMA_LUT, img.astype(np.int32), mode="clip").reshape(3, H, W)
    img *= vign
    # slight optical blur (half of a 2x2 box: 0.5 img + 0.125 (sum of the 2x2), in place) and sensor noise
    s4 = img[:, :-1, :-1] + img[:, 1:, :-1]
    s4 += img[:, :-1, 1:]
    s4 += img[:, 1:, 1:]
    s4 *= np.float32(0.25)
    s4 += img[:, :-1, :-1]
    s4 *= np.float32(0.5)
    out = img
    out[:, :-1, :-1] = s4
    out += random_field(rng, "normal", (H, W, 3)).transpose(2, 0, 1) * np.float32(1.4)
    out += np.float32(0.5)
    np.clip(out, 0, 255, out=out)
    return np.ascontiguousarray(out.astype(np.uint8).transpose(1, 2, 0))


# ------------------------------------------------------------------------------------------------ depth
_UPSAMPLE: dict[tuple[int, int], np.ndarray] = {}


def _linear_upsample_matrix(n_in: int, factor: int, n_keep: int) -> np.ndarray:
    """(n_keep, n_in) matrix doing what ``ndimage.zoom(order=1)`` does along one axis (output o samples
    input o (n_in - 1) / (n_in factor - 1)), cropped to the first n_keep outputs."""
    key = (n_in, factor, n_keep)
    if key not in _UPSAMPLE:
        x = np.arange(n_keep) * ((n_in - 1) / (n_in * factor - 1))
        i0 = np.clip(np.floor(x).astype(np.int64), 0, max(n_in - 2, 0))
        f = x - i0
        A = np.zeros((n_keep, n_in))
        r = np.arange(n_keep)
        A[r, i0] = 1.0 - f
        A[r, np.minimum(i0 + 1, n_in - 1)] += f
        _UPSAMPLE[key] = A
    return _UPSAMPLE[key]


@_blas1
def realsense_depth(rc: Raycast, intr: CameraIntrinsics, rng: np.random.Generator,
                    baseline: float = D455_BASELINE_M, noise_k: float = D455_NOISE_K) -> np.ndarray:
    """Measured depth (H, W) float32 metres, 0 = invalid, from a noise-free render."""
    z = rc.depth.astype(np.float32, copy=False)
    H, W = z.shape
    valid = (z > 0) & (z < MAX_RANGE_M)
    zf = np.where(valid, z, np.float32(MAX_RANGE_M))
    # 1. stereo occlusion band: pixel u is hidden from the right imager if a pixel right of it maps
    #    further left there (u_r = u - f b / z).
    ur = np.arange(W, dtype=np.float32)[None, :] - np.float32(intr.fx * baseline) / zf
    suffix_min = np.minimum.accumulate(ur[:, ::-1], axis=1)[:, ::-1]
    occluded = np.zeros((H, W), bool)
    occluded[:, :-1] = suffix_min[:, 1:] < ur[:, :-1] - np.float32(0.5)
    # 2. depth discontinuities (silhouette edges): the largest step to a 4-neighbour, widened by 0-2 px
    g = np.zeros((H, W), np.float32)
    dy = np.abs(zf[1:] - zf[:-1])
    g[1:] = dy
    np.maximum(g[:-1], dy, out=g[:-1])
    dx = np.abs(zf[:, 1:] - zf[:, :-1])
    np.maximum(g[:, 1:], dx, out=g[:, 1:])
    np.maximum(g[:, :-1], dx, out=g[:, :-1])
    jump = g > np.float32(0.012) + np.float32(0.02) * zf
    u1 = random_field(rng, "uniform", (H, W))
    u2 = random_field(rng, "uniform", (H, W))
    grown = jump.copy()  # binary dilation with the 4-neighbour cross
    grown[1:] |= jump[:-1]
    grown[:-1] |= jump[1:]
    grown[:, 1:] |= jump[:, :-1]
    grown[:, :-1] |= jump[:, 1:]
    edge = grown & (u1 < 0.75)
    edge |= jump & (u2 < 0.95)
    # 3. steep incidence: drop probability ramps from 0 at 72 deg to 1 at 84 deg
    r, nrm = rc.rays, rc.normals
    cosang = np.abs(r[..., 0] * nrm[..., 0] + r[..., 1] * nrm[..., 1] + r[..., 2] * nrm[..., 2]) * _inv_norm(rc)
    steep = np.zeros((H, W), bool)
    k = np.flatnonzero(cosang.ravel() < np.float32(np.cos(np.radians(72.0))))
    if len(k):
        ang = np.degrees(np.arccos(np.clip(cosang.ravel()[k], 0, 1)))
        steep.ravel()[k] = u2.ravel()[k] < np.clip((ang - 72.0) / 12.0, 0, 1)
    # 4. random holes and speckle
    holes = u1 > 0.998
    for _ in range(int(rng.integers(0, 4))):
        cy, cx = rng.integers(0, H), rng.integers(0, W)
        ry, rx = rng.integers(2, 8), rng.integers(2, 10)
        y0, y1, x0, x1 = max(cy - ry, 0), min(cy + ry + 1, H), max(cx - rx, 0), min(cx + rx + 1, W)
        yy, xx = np.ogrid[y0 - cy : y1 - cy, x0 - cx : x1 - cx]
        holes[y0:y1, x0:x1] |= (yy / ry) ** 2 + (xx / rx) ** 2 <= 1
    # noise: correlated (low-frequency) + white axial noise, then lateral jitter
    sigma = np.float32(noise_k) * zf * zf
    coarse = rng.normal(0, 1, (H // 16 + 1, W // 16 + 1))
    low = (_linear_upsample_matrix(coarse.shape[0], 16, H) @ coarse @ _linear_upsample_matrix(coarse.shape[1], 16, W).T)
    zn = zf + sigma * (np.float32(0.7) * random_field(rng, "normal", (H, W)) + np.float32(0.7) * low.astype(np.float32))
    jit = (u1 > 0.4) & (u1 < 0.52)
    if jit.any():
        rr, cc = np.nonzero(jit)
        r2 = np.clip(rr + rng.integers(-1, 2, len(rr)), 0, H - 1)
        c2 = np.clip(cc + rng.integers(-1, 2, len(cc)), 0, W - 1)
        zn[rr, cc] = zn[r2, c2]
    ok = valid & ~occluded & ~edge & ~steep & ~holes & (zn > 0.1) & (zn < MAX_RANGE_M)
    zq = np.round(zn / np.float32(intr.depth_scale)) * np.float32(intr.depth_scale)
    return np.where(ok, zq, np.float32(0.0)).astype(np.float32)


def shade_scene(rc: Raycast, pieces: list, piece_object: list[int], object2world: list[np.ndarray],
                intr: CameraIntrinsics, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Colour and measured depth of a ray-cast scene: the table texture everywhere, then each piece's
    material (vertex colours, or its procedural texture in the frame of its object
    ``object2world[piece_object[i]]``), shaded under a random light, and the RealSense depth. Piece
    ``i`` is ray-cast label ``i + 1``. The generator's single objects and the cluttered scenes share it
    (the random draws, in order: lighting, texture seed, shading, depth)."""
    light = random_lighting(rng)
    H, W = rc.depth.shape
    tex_seed = int(rng.integers(1 << 20))
    lab_flat = rc.label.ravel()
    pts_flat = rc.points.reshape(-1, 3)
    # pixel footprint on the table: z / f, stretched by 1 / cos(incidence) (the table normal is +z)
    cos_inc = np.abs(rc.rays[..., 2]) * rc.ray_inv_norm
    foot = rc.depth / np.float32(intr.fx) / np.maximum(cos_inc, np.float32(0.05))
    albedo = table_albedo_planar(rc.points[..., 0], rc.points[..., 1], light.table_style, tex_seed, foot)  # (3, H*W)
    spec = np.full(H * W, 0.08, np.float32)
    shin = np.full(H * W, 12.0, np.float32)
    obj_flat = np.flatnonzero(lab_flat > 0)
    obj_lab = lab_flat[obj_flat]
    order = np.argsort(obj_lab, kind="stable")
    bounds = np.searchsorted(obj_lab[order], np.arange(1, len(pieces) + 2))
    world2obj = [invert_transform(T) for T in object2world]
    for gi, piece in enumerate(pieces):
        flat = obj_flat[order[bounds[gi] : bounds[gi + 1]]]
        if len(flat) == 0:
            continue
        if piece.vertex_colors is not None:
            sel = np.unravel_index(flat, (H, W))
            albedo[:, flat] = (interpolate_vertex_colors(rc, sel, np.asarray(piece.mesh.faces),
                                                         np.asarray(piece.vertex_colors)) ** 2.2).T
        else:
            w2o = world2obj[piece_object[gi]]
            p_obj = pts_flat[flat] @ w2o[:3, :3].T + w2o[:3, 3]
            albedo[:, flat] = material_albedo(piece.material.kind, np.array(piece.material.rgb), p_obj, tex_seed + gi).T
        spec[flat] = piece.material.specular
        shin[flat] = piece.material.shininess
    color = shade(rc, albedo.T.reshape(H, W, 3), spec.reshape(H, W), shin.reshape(H, W), light, rng)
    depth = realsense_depth(rc, intr, rng)
    return color, depth
