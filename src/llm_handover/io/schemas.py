"""Schemas (pydantic, strict) of the scene directory's JSON files, with plausibility checks.

Strict types: ``"fx": true``, ``"fx": "386.6"``, ``null`` or a list where a number belongs are errors, as
are numeric strings in a pose. Each check says which field failed, the value and what is expected.

* ``intrinsics.json`` -- :class:`IntrinsicsFile`: focal lengths within ``[0.1, 20] x`` the larger image
  side (a 640-pixel RealSense has ~610 px; 1e-9 or 1e9 is a unit or field mistake), the principal point
  inside the image, ``depth_scale`` in ``(0, 1]`` metres per stored unit, images up to 16384 pixels a side.
* ``camera_pose.json`` -- :class:`CameraPoseFile`: a 4x4 rigid ``cam2world`` whose camera lies within
  :data:`MAX_CAMERA_DISTANCE_M` of the world origin (a tabletop robot's base).
* ``meta.json`` -- :class:`MetaFile`: known fields typed (object and part names bounded), others kept.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictFloat,
    StrictInt,
    StrictStr,
    ValidationError,
    field_validator,
)

from llm_handover.errors import SceneIOError

#: a camera farther than this from the world origin (the robot base) cannot see the robot's table
MAX_CAMERA_DISTANCE_M = 10.0
#: focal length in pixels relative to the larger image side: below is a fisheye beyond pinhole, above a telescope
FOCAL_RANGE_REL = (0.1, 20.0)

Num = Annotated[StrictFloat, Field(allow_inf_nan=False)]  # strict: int accepted, bool and "1.0" not
Name = Annotated[StrictStr, Field(min_length=1, max_length=64)]


def _reason(err: ValidationError) -> str:
    out, seen = [], set()
    for e in err.errors():
        loc = ".".join(str(x) for x in e.get("loc", ()) if x not in ("float", "int", "str")) or "file"
        if loc in seen or len(seen) >= 3:
            continue
        seen.add(loc)
        val = e.get("input")
        shown = repr(val)
        if len(shown) > 40:
            shown = shown[:37] + "..."
        msg = str(e.get("msg", "")).replace("Input should be", "should be").replace("Value error, ", "").replace(" after validation", "")
        out.append(f"{loc} = {shown}: {msg}" if e.get("type") != "missing" else f"{loc}: missing")
    return "; ".join(out)


def validate_file(model: type[BaseModel], data: Any, path: Path, fix: str) -> Any:
    """``model.model_validate(data)`` or :class:`SceneIOError` naming the field, the value and ``fix``."""
    try:
        return model.model_validate(data)
    except ValidationError as e:
        raise SceneIOError(f"{_reason(e)} ({fix})", path) from None
    except RecursionError:
        raise SceneIOError("nests too deeply to validate", path) from None


class IntrinsicsFile(BaseModel):
    model_config = ConfigDict(extra="ignore", strict=True)

    fx: Num = Field(gt=0)
    fy: Num = Field(gt=0)
    cx: Num = Field(ge=0)
    cy: Num = Field(ge=0)
    width: StrictInt = Field(gt=0, le=16384)
    height: StrictInt = Field(gt=0, le=16384)
    depth_scale: Num = Field(default=0.001, gt=0, le=1.0)

    @field_validator("width", "height", mode="before")
    @classmethod
    def _integral_float(cls, v: Any) -> Any:  # 640.0 written by some tools is still 640
        if isinstance(v, float) and math.isfinite(v) and v.is_integer():
            return int(v)
        return v

    def check_plausible(self, path: Path) -> None:
        side = max(self.width, self.height)
        lo, hi = FOCAL_RANGE_REL
        for name in ("fx", "fy"):
            f = float(getattr(self, name))
            if not lo * side <= f <= hi * side:
                raise SceneIOError(
                    f"{name} = {f:g} px is implausible for a {self.width}x{self.height} image (expected "
                    f"{lo * side:g}..{hi * side:g} px); focal lengths are in pixels", path)
        if not (0.5 <= float(self.fx) / float(self.fy) <= 2.0):
            raise SceneIOError(f"fx/fy = {float(self.fx) / float(self.fy):.3g}; pixels that far from square "
                               "mean fx or fy is wrong", path)
        for name, limit in (("cx", self.width), ("cy", self.height)):
            v = float(getattr(self, name))
            if v > limit:
                raise SceneIOError(f"{name} = {v:g} lies outside the image (0..{limit}); are width/height or "
                                   "the principal point swapped?", path)


class CameraPoseFile(BaseModel):
    model_config = ConfigDict(extra="ignore", strict=True)

    cam2world: list[Annotated[list[Num], Field(min_length=4, max_length=4)]] = Field(min_length=4, max_length=4)


def check_camera_pose(cam2world: np.ndarray, path: Path) -> None:
    """Plausibility of a rigid ``cam2world`` (already checked rigid): the camera near the robot."""
    d = float(np.linalg.norm(cam2world[:3, 3]))
    if d > MAX_CAMERA_DISTANCE_M:
        raise SceneIOError(
            f"cam2world puts the camera {d:.3g} m from the world origin (at most {MAX_CAMERA_DISTANCE_M:g} m for "
            "a tabletop robot); translations are in metres", path)


class MetaFile(BaseModel):
    model_config = ConfigDict(extra="allow", strict=True)

    object: Name | None = None
    parts: Annotated[list[Name], Field(max_length=32)] | None = None
    instance: StrictStr | StrictInt | None = None
    pose: StrictInt | None = None
    id: StrictStr | None = None
    object2world: list[Annotated[list[Num], Field(min_length=4, max_length=4)]] | None = Field(
        default=None, min_length=4, max_length=4)
