"""Checks of a run before and while it runs: its settings, the object it segmented, its camera pose.

* :func:`check_run_config` -- seed, candidate count, time limits and every backend name in range before
  anything runs or is written (backend names from each stage's registry, so new backends slot in).
* :func:`check_object_plausible` -- the segmented object can be the named one: its largest extent within
  the class's size range (:data:`llm_handover.core.catalog.CLASS_SIZE_M`, margins included; any handheld
  object for other names) and, with a camera pose, the table it rests on facing up in the world. A depth
  image in the wrong unit, inverted or garbled shows up here as an object of impossible size.
* :func:`import_heavy_modules` -- imports the stages make lazily, done in the caller's thread before the
  task-reasoning worker starts.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from llm_handover.core.geometry import largest_extent_m
from llm_handover.core.types import RGBDFrame
from llm_handover.errors import ConfigError, ImplausibleObjectError, InputError, SceneIOError


@dataclass(frozen=True)
class ObjectCheck:
    """What :func:`check_object_plausible` checked: the size against the class's range (``known_class``
    false: only a handheld object's range), the segmented object's largest extent, and a note."""

    known_class: bool
    size_m: float | None
    expected_size_m: tuple[float, float]
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"known_class": self.known_class, "size_m": self.size_m,
                "expected_size_m": list(self.expected_size_m), "note": self.note}


def check_run_config(config: Any) -> None:
    """The settings of a run in range, or :class:`InputError` / :class:`ConfigError` naming the setting."""
    from llm_handover import grasping
    from llm_handover.llm.chat import ENV_DEADLINE, ENV_LLM_TIMEOUT, check_seconds, env_seconds
    from llm_handover.perception.object_segmentation import OBJECT_SEGMENTERS
    from llm_handover.perception.parts import PART_SEGMENTERS
    from llm_handover.selection.selectors import SELECTORS

    seed = config.seed
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**32:
        raise InputError(f"seed = {seed!r}; it must be an integer from 0 to 2**32 - 1 (e.g. --seed 0)")
    k = config.selection.k_diverse
    if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= 100:
        raise InputError(f"k_diverse = {k!r}; give 1..100 diverse candidates (e.g. --k 10)")
    for what, value, known in (("object segmenter", config.segmentation.backend, OBJECT_SEGMENTERS),
                               ("part segmenter", config.parts.backend, PART_SEGMENTERS),
                               ("grasp backend", config.grasping.backend, grasping.BACKENDS),
                               ("grasp selector", config.selection.selector, SELECTORS)):
        if value not in known:
            raise ConfigError(f"unknown {what} {value!r}; known: {', '.join(sorted(known))}")
    check_seconds(config.deadline_s, "deadline_s")
    check_seconds(config.reasoning.llm_timeout_s, "llm_timeout_s")
    env_seconds(ENV_DEADLINE, None)
    env_seconds(ENV_LLM_TIMEOUT, None)


def import_heavy_modules() -> None:
    """Import what the stages import lazily, in the caller's thread, before the task-reasoning worker
    starts: open3d's import racing the OpenAI SDK's in the worker thread raised "dictionary changed size
    during iteration"."""
    for name in ("open3d", "openai"):
        try:
            importlib.import_module(name)
        except ImportError:  # an optional backend's dependency: its stage says what to install
            continue


def check_object_plausible(obj: str, objseg: Any, frame: RGBDFrame) -> ObjectCheck:
    """The size and camera-pose checks (module docstring); returns what was checked (``object_check`` of
    the result JSON). Raises :class:`ImplausibleObjectError` (the object, exit 1) or :class:`SceneIOError`
    (the pose, exit 2), each saying which check failed."""
    from llm_handover.core.catalog import plausible_size_m

    pts = np.asarray(getattr(objseg, "points_cam", np.zeros((0, 3))))
    lo, hi, known = plausible_size_m(obj)
    size = None
    if len(pts) >= 10:
        ext = largest_extent_m(pts)
        size = round(ext, 4)
        if ext > hi or ext < lo:
            what = f"a {obj} is {lo:.2g}-{hi:.2g} m" if known else f"a handheld object is {lo:.2g}-{hi:.2g} m"
            raise ImplausibleObjectError(
                f"the segmented object is {ext:.3g} m across, but {what} across (size check): the scene shows "
                f"another object, or the depth is in the wrong unit (depth_scale), or the focal length is wrong")
    table = getattr(objseg, "table", None)
    if frame.cam2world is not None and table is not None:
        n_cam = np.asarray(table.normal, float)  # oriented toward the camera (perception.table)
        up = float((np.asarray(frame.cam2world)[:3, :3] @ n_cam)[2])
        if up < 0.5:
            raise SceneIOError(
                f"camera_pose.json: cam2world turns the table's upward normal to world z = {up:.2f} (camera-pose "
                "check: world z must point up out of the table, z > 0.5); the pose is upside down, or it is "
                "world2cam -- invert it")
    note = "" if known else (f"{obj!r} is not one of the known classes: only the size of a handheld object was "
                             "checked (no class-specific shape prior)")
    return ObjectCheck(known, size, (round(lo, 3), round(hi, 3)), note)
