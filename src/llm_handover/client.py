"""``HandoverClient``: robot-side Python client of ``llm-handover serve`` (httpx).

>>> from llm_handover.client import HandoverClient
>>> with HandoverClient("http://127.0.0.1:8080") as client:            # doctest: +SKIP
...     result = client.handover_scene("path/to/scene", "hand me the mug, I want to drink")
...     grasp2cam = result.grasp.pose                                    # 4x4, gripper frame per DESIGN.md

Answers are the typed models of :mod:`llm_handover.service.models` (the ``run --json`` object for a
handover). An error answer raises :class:`ServiceRequestError` with the server's status, type and
one-line message. The bearer token defaults to ``LLM_HANDOVER_API_TOKEN`` from the environment. Light:
imports httpx and pydantic only (numpy when arrays are passed).
"""

from __future__ import annotations

import io
import json
import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Union

import httpx

from llm_handover.errors import HandoverError
from llm_handover.service.models import HandoverResult, Info, PerceiveResult, ReasonResult
from llm_handover.service.settings import TOKEN_ENV

ImageInput = Union[str, os.PathLike, bytes, Any]  # a file path, encoded bytes, or a numpy array


class ServiceRequestError(HandoverError):
    """The service answered with an error: ``status`` (HTTP), ``type`` and the one-line ``message``."""

    def __init__(self, status: int, type_: str, message: str, retry_after_s: float | None = None,
                 candidates: list[dict[str, Any]] | None = None):
        super().__init__(f"{message} (HTTP {status} {type_})")
        self.status, self.type, self.message, self.retry_after_s = status, type_, message, retry_after_s
        #: AmbiguousTargetError: the objects it could be, each with ``pixel_uv`` to send back as ``target_pixel``
        self.candidates = list(candidates or [])
        self.exit_code = 2 if 400 <= status < 500 else 1


class HandoverClient:
    """A client of one service. ``timeout_s``: per request; ``token``: bearer token (default from env)."""

    def __init__(self, base_url: str = "http://127.0.0.1:8080", token: str | None = None, timeout_s: float = 60.0,
                 transport: httpx.BaseTransport | None = None):
        token = token if token is not None else os.environ.get(TOKEN_ENV)
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._http = httpx.Client(base_url=base_url.rstrip("/"), headers=headers, timeout=timeout_s, transport=transport)

    def __enter__(self) -> HandoverClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    # ------------------------------------------------------------------------------------------- probes
    def health(self) -> dict[str, Any]:
        return self._json(self._http.get("/healthz"))

    def ready(self) -> bool:
        return self._http.get("/readyz").status_code == 200

    def wait_ready(self, timeout_s: float = 120.0, poll_s: float = 0.25) -> None:
        """Block until ``GET /readyz`` answers 200 (every worker warm); raise after ``timeout_s``."""
        end = time.monotonic() + timeout_s
        last = ""
        while time.monotonic() < end:
            try:
                r = self._http.get("/readyz")
                if r.status_code == 200:
                    return
                last = r.text
                if r.json().get("status") == "failed":
                    break
            except httpx.TransportError as e:
                last = str(e)
            time.sleep(poll_s)
        raise ServiceRequestError(503, "NotReady", f"the service was not ready within {timeout_s:g} s ({last})")

    def info(self) -> Info:
        return Info.model_validate(self._json(self._http.get("/v1/info")))

    # ------------------------------------------------------------------------------------------- pipeline
    def handover(self, color: ImageInput, depth: ImageInput, intrinsics: Mapping[str, Any] | str | os.PathLike,
                 task: str, object: str | None = None, camera_pose: Any = None,
                 config: Mapping[str, Any] | None = None, simulate: bool = False,
                 deadline_s: float | None = None, request_id: str | None = None,
                 target_pixel: tuple[int, int] | None = None) -> HandoverResult:
        """``POST /v1/handover``: the whole pipeline. ``depth``: uint16 mm PNG (path/bytes/uint16 array) or
        float32 metres (.npy path, or a float array); ``camera_pose``: cam2world 4x4, a dict or a JSON path;
        ``target_pixel``: (u, v) on the object meant (after an AmbiguousTargetError: a candidate's ``pixel_uv``)."""
        files, data = _frame_parts(color, depth, intrinsics, camera_pose)
        data["task"] = task
        if object:
            data["object"] = object
        if target_pixel is not None:
            data["target_pixel"] = f"{int(target_pixel[0])},{int(target_pixel[1])}"
        if config:
            data["config"] = json.dumps(dict(config))
        if simulate:
            data["simulate"] = "true"
        r = self._http.post("/v1/handover", files=files, data=data, headers=_headers(deadline_s, request_id))
        return HandoverResult.model_validate(self._json(r))

    def handover_scene(self, scene_dir: str | os.PathLike, task: str, object: str | None = None,
                       **kw: Any) -> HandoverResult:
        """:meth:`handover` on a scene folder (color.png, depth.png or depth.npy, intrinsics.json, camera_pose.json)."""
        d = Path(scene_dir)
        depth = d / "depth.npy" if (d / "depth.npy").exists() else d / "depth.png"
        pose = d / "camera_pose.json"
        return self.handover(d / "color.png", depth, d / "intrinsics.json", task, object,
                             camera_pose=pose if pose.exists() else None, **kw)

    def perceive(self, color: ImageInput, depth: ImageInput, intrinsics: Mapping[str, Any] | str | os.PathLike,
                 object: str, parts: list[str] | None = None, camera_pose: Any = None,
                 config: Mapping[str, Any] | None = None, deadline_s: float | None = None) -> PerceiveResult:
        """``POST /v1/perceive``: object and part geometry plus masks (PNG, base64; see :func:`decode_mask`)."""
        files, data = _frame_parts(color, depth, intrinsics, camera_pose)
        data["object"] = object
        if parts:
            data["parts"] = ",".join(parts)
        if config:
            data["config"] = json.dumps(dict(config))
        r = self._http.post("/v1/perceive", files=files, data=data, headers=_headers(deadline_s, None))
        return PerceiveResult.model_validate(self._json(r))

    def reason(self, object: str, task: str, parts: list[str] | None = None) -> ReasonResult:
        """``POST /v1/reason``: Task Reasoning alone."""
        body: dict[str, Any] = {"object": object, "task": task}
        if parts:
            body["parts"] = list(parts)
        return ReasonResult.model_validate(self._json(self._http.post("/v1/reason", json=body)))

    # ------------------------------------------------------------------------------------------- helpers
    @staticmethod
    def _json(r: httpx.Response) -> Any:
        if r.status_code >= 400:
            cands = None
            try:
                err = r.json()["error"]
                type_, msg, cands = err["type"], err["message"], err.get("candidates")
            except (ValueError, KeyError, TypeError, AttributeError):
                type_, msg = "HTTPError", r.text[:200]
            retry = r.headers.get("retry-after")
            raise ServiceRequestError(r.status_code, type_, msg, float(retry) if retry else None, cands)
        return r.json()


def decode_mask(png_b64: str):
    """A mask of ``PerceiveResult.masks`` as a bool (H, W) array."""
    import base64

    import numpy as np
    from PIL import Image

    with Image.open(io.BytesIO(base64.b64decode(png_b64))) as im:
        return np.asarray(im) > 0


def _headers(deadline_s: float | None, request_id: str | None) -> dict[str, str]:
    h = {}
    if deadline_s is not None:
        h["X-Deadline-S"] = f"{deadline_s:g}"
    if request_id:
        h["X-Request-ID"] = request_id
    return h


def _image_bytes(x: ImageInput, what: str) -> tuple[str, bytes, str]:
    """(filename, bytes, content type) of an image given as a path, encoded bytes or a numpy array."""
    if isinstance(x, (bytes, bytearray)):
        kind = ".npy" if bytes(x[:6]) == b"\x93NUMPY" else ".png"
        return what + kind, bytes(x), "application/octet-stream" if kind == ".npy" else "image/png"
    if isinstance(x, (str, os.PathLike)):
        p = Path(x)
        return p.name, p.read_bytes(), "application/octet-stream" if p.suffix == ".npy" else "image/png"
    import numpy as np

    arr = np.asarray(x)
    if what == "depth" and np.issubdtype(arr.dtype, np.floating):  # metres: .npy float32
        buf = io.BytesIO()
        np.save(buf, arr.astype(np.float32), allow_pickle=False)
        return "depth.npy", buf.getvalue(), "application/octet-stream"
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG", compress_level=1)
    return what + ".png", buf.getvalue(), "image/png"


def _json_text(x: Any, key: str | None = None) -> str:
    if isinstance(x, (str, os.PathLike)) and not (isinstance(x, str) and x.lstrip().startswith("{")):
        return Path(x).read_text()
    if isinstance(x, str):
        return x
    if key == "cam2world" and not isinstance(x, Mapping):
        import numpy as np

        return json.dumps({"cam2world": np.asarray(x, float).tolist()})
    return json.dumps(dict(x))


def _frame_parts(color: ImageInput, depth: ImageInput, intrinsics: Any, camera_pose: Any):
    files = {"color": _image_bytes(color, "color"), "depth": _image_bytes(depth, "depth")}
    data = {"intrinsics": _json_text(intrinsics)}
    if camera_pose is not None:
        data["camera_pose"] = _json_text(camera_pose, "cam2world")
    return files, data


__all__ = ["HandoverClient", "ServiceRequestError", "decode_mask"]
