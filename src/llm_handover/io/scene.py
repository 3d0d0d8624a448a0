"""Scene directory I/O, for generated datasets and real captures alike.

Layout (docs/conventions.md)::

    <scene>/
      color.png          RGB uint8, H x W
      depth.png          uint16 millimetres (scaled by intrinsics.depth_scale) -- or depth.npy, float32 metres
      intrinsics.json    {"fx", "fy", "cx", "cy", "width", "height", "depth_scale"}
      camera_pose.json   {"cam2world": 4x4}                       optional
      object_mask.png    ground-truth object mask, 0/255          datasets only
      parts/<part>.png   ground-truth part masks, 0/255           datasets only
      meta.json          {"object": ..., "parts": [...], ...}

A dataset is a folder of scene folders plus ``index.json`` (``{"scenes": ["<rel dir>", ...]}``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from llm_handover.core.text import safe_filename
from llm_handover.core.transforms import check_transform
from llm_handover.core.types import CameraIntrinsics, Mask, RGBDFrame
from llm_handover.errors import InputError, SceneIOError
from llm_handover.io import safe_read
from llm_handover.io.schemas import (
    CameraPoseFile,
    IntrinsicsFile,
    MetaFile,
    check_camera_pose,
    validate_file,
)

#: Plausible tabletop depth range, metres. Values outside it indicate a unit mistake.
MIN_PLAUSIBLE_DEPTH_M = 0.05
MAX_PLAUSIBLE_DEPTH_M = 20.0


@dataclass(frozen=True)
class Scene:
    """A loaded scene: the RGB-D frame, optional ground truth, and its metadata."""

    frame: RGBDFrame
    meta: Mapping[str, Any] = field(default_factory=dict)
    object_mask: Mask | None = None
    part_masks: Mapping[str, Mask] = field(default_factory=dict)
    path: Path | None = None

    @property
    def object_name(self) -> str | None:
        return self.meta.get("object")

    @property
    def name(self) -> str:
        return self.path.name if self.path is not None else str(self.meta.get("id", "scene"))


# ------------------------------------------------------------------------------------------------ reading
# every read goes through io.safe_read (regular files only, bounded, never blocking) and every JSON file
# through its schema in io.schemas (strict types, plausibility)
def _read_json(path: Path) -> Any:
    return safe_read.read_json(path)


def _read_image(path: Path) -> np.ndarray:
    return safe_read.read_image(path)


def read_color(path: Path) -> np.ndarray:
    arr = _read_image(path)
    if arr.ndim == 2:
        arr = np.repeat(arr[..., None], 3, axis=2)
    if arr.ndim != 3 or arr.shape[2] not in (3, 4):
        raise SceneIOError(f"colour image must be RGB (H, W, 3), got shape {arr.shape}", path)
    if arr.dtype != np.uint8:
        raise SceneIOError(f"colour image must be 8-bit, got {arr.dtype}", path)
    return np.ascontiguousarray(arr[..., :3])


def read_depth_m(scene_dir: Path, depth_scale: float) -> np.ndarray:
    """Depth in metres of a scene folder: ``depth.npy`` (float32 m) if present, else ``depth.png``."""
    png, npy = scene_dir / "depth.png", scene_dir / "depth.npy"
    if not safe_read.exists(npy) and not safe_read.exists(png):
        raise SceneIOError(f"no depth.png or depth.npy in {scene_dir}; add one (uint16 mm or float32 m)")
    return read_depth_file(npy if safe_read.exists(npy) else png, depth_scale)


def read_depth_file(path: Path, depth_scale: float) -> np.ndarray:
    """Depth in metres from a .png (uint16, times ``depth_scale``) or a .npy (float32 metres)."""
    if path.suffix == ".npy":
        raw = safe_read.read_npy(path)
        if raw.ndim == 2 and raw.size > safe_read.MAX_IMAGE_PIXELS:
            raise SceneIOError(f"depth is {raw.shape[1]}x{raw.shape[0]}, more pixels than allowed", path)
        if not np.issubdtype(raw.dtype, np.floating):
            raise SceneIOError(f"depth .npy must be float metres, got {raw.dtype}; save uint16 mm as .png", path)
        if raw.ndim != 2:
            raise SceneIOError(f"depth must be (H, W), got shape {raw.shape}", path)
        depth = raw.astype(np.float32)
        unit_hint = "millimetres? a depth .npy must hold metres"
    elif path.suffix == ".png":
        raw = _read_image(path)
        if raw.ndim != 2:
            raise SceneIOError(f"depth png must be single-channel, got shape {raw.shape}", path)
        if raw.dtype not in (np.uint16, np.int32, np.uint32, np.int16):
            raise SceneIOError(
                f"depth png must be 16-bit millimetres, got {raw.dtype}; an 8-bit depth image loses the range", path
            )
        depth = raw.astype(np.float32) * np.float32(depth_scale)
        unit_hint = f"metres stored as integers? with depth_scale {depth_scale} the png must hold millimetres"
    else:
        raise SceneIOError("depth must be a .png (uint16 mm) or .npy (float32 m) file", path)
    valid = np.isfinite(depth) & (depth > 0)
    if not valid.any():
        raise SceneIOError("depth is zero or invalid everywhere; the capture has no depth", path)
    med = float(np.median(depth[valid]))
    if med < MIN_PLAUSIBLE_DEPTH_M or med > MAX_PLAUSIBLE_DEPTH_M:
        raise SceneIOError(
            f"median depth is {med:.4g} m, outside the plausible {MIN_PLAUSIBLE_DEPTH_M}-{MAX_PLAUSIBLE_DEPTH_M} m "
            f"({unit_hint})",
            path,
        )
    return np.where(valid, depth, 0.0).astype(np.float32)


def read_intrinsics(path: Path) -> CameraIntrinsics:
    d = _read_json(path)
    if not isinstance(d, dict):
        raise SceneIOError("must be a JSON object with fx, fy, cx, cy, width, height", path)
    missing = [k for k in ("fx", "fy", "cx", "cy", "width", "height") if k not in d]
    if missing:
        raise SceneIOError(f"is missing keys {missing}; expected fx, fy, cx, cy, width, height", path)
    m = validate_file(IntrinsicsFile, d, path, "expected numbers fx, fy, cx, cy (pixels), integers width, height, "
                      "optional depth_scale (metres per unit)")
    m.check_plausible(path)
    try:
        return CameraIntrinsics.from_dict(m.model_dump())
    except InputError as e:
        raise SceneIOError(str(e), path) from None


def read_cam2world(path: Path) -> np.ndarray:
    d = _read_json(path)
    if not isinstance(d, dict) or "cam2world" not in d:
        raise SceneIOError('must be {"cam2world": 4x4 matrix}', path)
    m = validate_file(CameraPoseFile, d, path, 'expected {"cam2world": a 4x4 matrix, 4 rows of 4 numbers, metres}')
    try:
        mat = np.array(check_transform(m.cam2world, "cam2world"))
    except InputError as e:
        raise SceneIOError(str(e), path) from None
    check_camera_pose(mat, path)
    return mat


def read_meta(path: Path) -> dict[str, Any]:
    """``meta.json``: a JSON object whose known fields (object, parts, instance, pose, object2world) are typed."""
    d = _read_json(path)
    if not isinstance(d, dict):
        raise SceneIOError("must be a JSON object", path)
    validate_file(MetaFile, d, path, 'expected e.g. {"object": "hammer", "parts": ["handle", "head"]}')
    return d


def read_mask(path: Path, shape: tuple[int, int], name: str = "") -> Mask:
    arr = _read_image(path)
    if arr.ndim == 3:
        arr = arr[..., 0]
    if arr.shape != shape:
        raise SceneIOError(f"mask is {arr.shape[1]}x{arr.shape[0]}, image is {shape[1]}x{shape[0]}", path)
    return Mask.from_array(arr, name=name)


def _make_frame(color: np.ndarray, depth: np.ndarray, intr: CameraIntrinsics, cam2world, where: Path) -> RGBDFrame:
    if color.shape[:2] != depth.shape:
        raise SceneIOError(
            f"color is {color.shape[1]}x{color.shape[0]} but depth is {depth.shape[1]}x{depth.shape[0]}; "
            "register depth to colour first",
            where,
        )
    if (intr.height, intr.width) != depth.shape:
        raise SceneIOError(
            f"intrinsics are for {intr.width}x{intr.height} but the images are {depth.shape[1]}x{depth.shape[0]}; "
            "scale the intrinsics to the image size",
            where,
        )
    return RGBDFrame(color=color, depth_m=depth, intrinsics=intr, cam2world=cam2world)


def load_frame(
    color: str | os.PathLike,
    depth: str | os.PathLike,
    intrinsics: str | os.PathLike,
    camera_pose: str | os.PathLike | None = None,
) -> RGBDFrame:
    """Load a frame from explicit file paths (depth: .png uint16 mm or .npy float32 m)."""
    intr = read_intrinsics(Path(intrinsics))
    rgb = read_color(Path(color))
    depth_m = read_depth_file(Path(depth), intr.depth_scale)
    cam2world = read_cam2world(Path(camera_pose)) if camera_pose else None
    return _make_frame(rgb, depth_m, intr, cam2world, Path(color).parent)


def load_scene(scene_dir: str | os.PathLike, load_ground_truth: bool = True) -> Scene:
    """Load a scene directory; ground-truth masks are read when present and ``load_ground_truth``."""
    d = Path(scene_dir)
    if not d.is_dir():
        raise SceneIOError("is not a directory; a scene needs color.png, depth.png and intrinsics.json", d)
    intr = read_intrinsics(d / "intrinsics.json")
    color = read_color(d / "color.png")
    depth = read_depth_m(d, intr.depth_scale)
    pose_p = d / "camera_pose.json"
    cam2world = read_cam2world(pose_p) if safe_read.exists(pose_p) else None
    frame = _make_frame(color, depth, intr, cam2world, d)
    meta_p = d / "meta.json"
    meta = read_meta(meta_p) if safe_read.exists(meta_p) else {}
    object_mask = None
    part_masks: dict[str, Mask] = {}
    if load_ground_truth:
        om = d / "object_mask.png"
        if safe_read.exists(om):
            object_mask = read_mask(om, frame.shape, "object")
        parts_dir = d / "parts"
        if parts_dir.is_dir():
            for p in sorted(parts_dir.glob("*.png"))[:64]:
                part_masks[p.stem] = read_mask(p, frame.shape, p.stem)
    return Scene(frame=frame, meta=meta, object_mask=object_mask, part_masks=part_masks, path=d)


# ------------------------------------------------------------------------------------------------ writing
def _write_png(path: Path, arr: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    Image.fromarray(arr).save(tmp, format="PNG", compress_level=1)
    os.replace(tmp, path)


def _write_json(path: Path, obj: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1))
    os.replace(tmp, path)


def save_scene(scene: Scene, scene_dir: str | os.PathLike, depth_format: str = "png") -> Path:
    """Write a scene in the scene-directory layout. ``depth_format``: "png" (uint16 mm) or "npy" (float32 m)."""
    d = Path(scene_dir)
    d.mkdir(parents=True, exist_ok=True)
    f = scene.frame
    _write_png(d / "color.png", np.asarray(f.color))
    if depth_format == "png":
        scale = f.intrinsics.depth_scale
        q = np.round(np.asarray(f.depth_m, np.float64) / scale)
        if q.max() > np.iinfo(np.uint16).max:
            raise InputError(f"depth up to {f.depth_m.max():.2f} m overflows uint16 at depth_scale {scale}")
        _write_png(d / "depth.png", q.astype(np.uint16))
    elif depth_format == "npy":
        np.save(d / "depth.npy", np.asarray(f.depth_m, np.float32))
    else:
        raise InputError(f"depth_format must be 'png' or 'npy', got {depth_format!r}")
    _write_json(d / "intrinsics.json", f.intrinsics.to_dict())
    if f.cam2world is not None:
        _write_json(d / "camera_pose.json", {"cam2world": np.asarray(f.cam2world).tolist()})
    if scene.object_mask is not None:
        _write_png(d / "object_mask.png", scene.object_mask.to_uint8())
    for name, m in scene.part_masks.items():  # a part's name becomes a file name: one safe path component
        _write_png(d / "parts" / f"{safe_filename(name, 'part name')}.png", m.to_uint8())
    if scene.meta:
        _write_json(d / "meta.json", dict(scene.meta))
    return d


# ------------------------------------------------------------------------------------------------ datasets
def write_dataset_index(dataset_dir: str | os.PathLike, scene_dirs: list[str], extra: Mapping[str, Any] | None = None) -> Path:
    d = Path(dataset_dir)
    obj = {"scenes": list(scene_dirs)}
    if extra:
        obj.update(extra)
    _write_json(d / "index.json", obj)
    return d / "index.json"


def dataset_scene_dirs(dataset_dir: str | os.PathLike) -> list[Path]:
    """Scene directories listed in ``index.json`` (or every sub-folder with a color.png when absent)."""
    d = Path(dataset_dir)
    if not d.is_dir():
        raise SceneIOError("dataset folder not found", d)
    idx = d / "index.json"
    if idx.exists():
        obj = _read_json(idx)
        scenes = obj.get("scenes") if isinstance(obj, dict) else obj
        if not isinstance(scenes, list) or not all(isinstance(s, str) and s.strip() for s in scenes):
            raise SceneIOError('must be {"scenes": [relative scene dirs]}', idx)
        outside = [s for s in scenes if Path(s).is_absolute() or ".." in Path(s).parts]
        if outside:
            raise SceneIOError(f"lists scene folders outside the dataset folder: {outside[:3]}; list relative paths", idx)
        out = [d / s for s in scenes]
        missing = [str(p) for p in out if not p.is_dir()]
        if missing:
            raise SceneIOError(f"lists scene folders that do not exist: {missing[:3]}", idx)
        return out
    out = sorted(p.parent for p in d.glob("*/color.png"))
    if not out:
        raise SceneIOError("has no index.json and no scene folders with color.png", d)
    return out


def load_dataset(dataset_dir: str | os.PathLike, load_ground_truth: bool = True) -> Iterator[Scene]:
    """Yield every scene of a dataset, in index order."""
    for p in dataset_scene_dirs(dataset_dir):
        yield load_scene(p, load_ground_truth=load_ground_truth)
