"""The FastAPI application: routes, bounds (body size, image size, deadline, queue, token) and errors.

``create_app(settings)`` builds the app; ``llm-handover serve`` runs it on uvicorn. Every error answers
``{"error": {"type", "message"}}`` (see docs/service.md for the statuses); every request logs one JSON
line (:mod:`llm_handover.service.logs`).
"""

from __future__ import annotations

import hmac
import io
import json
import os
import time
import uuid
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, File, Form, Request, UploadFile
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from starlette.exceptions import HTTPException as StarletteHTTPException

from llm_handover import __version__
from llm_handover.service import logs
from llm_handover.service.models import (
    ErrorBody,
    HandoverResult,
    Health,
    Info,
    PerceiveResult,
    Ready,
    ReasonRequest,
    ReasonResult,
)
from llm_handover.service.settings import TOKEN_ENV, ServiceSettings, threads_per_worker
from llm_handover.service.workers import DeadlineExceeded, WorkerCrashed, WorkerPool

#: Routes open without a token: the probes of an orchestrator and the API docs.
OPEN_PATHS = ("/healthz", "/readyz", "/openapi.json", "/docs", "/docs/oauth2-redirect", "/redoc")
DEADLINE_HEADER = "x-deadline-s"  # a client may ask for a shorter deadline than the server's

_ERRORS = {code: {"model": ErrorBody} for code in (401, 413, 422, 500, 503, 504)}


class ServiceError(Exception):
    """An error answer: HTTP ``status``, ``type`` and one-line ``message``; ``candidates``: the objects an
    ambiguous target could be, each with a pixel to point at it by (``ErrorDetail.candidates``)."""

    def __init__(self, status: int, type_: str, message: str, headers: dict[str, str] | None = None,
                 candidates: list[dict[str, Any]] | None = None):
        super().__init__(message)
        self.status, self.type, self.message, self.headers = status, type_, message, headers or {}
        self.candidates = candidates


def error_response(status: int, type_: str, message: str, headers: dict[str, str] | None = None,
                   candidates: list[dict[str, Any]] | None = None) -> JSONResponse:
    err: dict[str, Any] = {"type": type_, "message": message}
    if candidates:
        err["candidates"] = candidates
    return JSONResponse({"error": err}, status_code=status, headers=headers)


# ------------------------------------------------------------------------------------------------ middleware
class _BodyTooLarge(Exception):
    pass


class ServiceMiddleware:
    """Outermost layer (pure ASGI): request id, the JSON log line, bearer token, body limit, admission."""

    def __init__(self, app: Any, settings: ServiceSettings, token: str | None, state: dict[str, Any]):
        self.app, self.settings, self.token, self.state = app, settings, token, state

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        t0 = time.perf_counter()
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        rid = _request_id(headers.get("x-request-id"))
        st = scope.setdefault("state", {})
        st.update(request_id=rid, timings_ms={}, outcome="ok", error_type=None, bytes_in=0)
        path = scope.get("path", "")
        status_box = {"status": 0}

        async def send_wrapped(message: dict) -> None:
            if message["type"] == "http.response.start":
                status_box["status"] = message["status"]
                message.setdefault("headers", [])
                message["headers"] = list(message["headers"]) + [(b"x-request-id", rid.encode())]
            await send(message)

        async def reply(status: int, type_: str, msg: str, extra: dict[str, str] | None = None) -> None:
            st.update(outcome="rejected", error_type=type_)
            await error_response(status, type_, msg, extra)(scope, receive, send_wrapped)

        admitted = False
        try:
            if self.token is not None and path not in OPEN_PATHS:
                auth = headers.get("authorization", "")
                given = auth[7:].strip() if auth.lower().startswith("bearer ") else ""
                if not hmac.compare_digest(given.encode(), self.token.encode()):
                    await reply(401, "Unauthorized", "missing or wrong bearer token: send 'Authorization: Bearer "
                                f"<token>' with the token the server has in {TOKEN_ENV}",
                                {"WWW-Authenticate": "Bearer"})
                    return
            limit = self.settings.max_body_bytes
            length = headers.get("content-length")
            if length is not None and length.isdigit() and int(length) > limit:
                await reply(413, "PayloadTooLarge", f"request body is {int(length)} bytes, over the service's limit "
                            f"of {limit} bytes (max_body_bytes); send smaller images (PNG compresses depth well)")
                return
            if scope.get("method") == "POST" and path.startswith("/v1/"):  # the pipeline routes
                waiting = self.state["admitted"] - self.settings.workers
                if self.state["admitted"] >= self.settings.workers + self.settings.max_queue:
                    retry = self.state["pool"].retry_after_s(max(waiting, 0))
                    await reply(503, "Overloaded", f"{self.state['admitted']} requests are running or queued, the "
                                f"limit is {self.settings.workers + self.settings.max_queue} (workers + max_queue); "
                                f"retry after {retry} s", {"Retry-After": str(retry)})
                    return
                self.state["admitted"] += 1
                admitted = True
                deadline_s = self.settings.deadline_s
                asked = headers.get(DEADLINE_HEADER)
                if asked:
                    try:
                        deadline_s = min(deadline_s, max(float(asked), 0.0))
                    except ValueError:
                        await reply(422, "InputError", f"header X-Deadline-S must be seconds, got {asked!r}")
                        return
                st["deadline"] = time.monotonic() + deadline_s
                st["deadline_s"] = deadline_s

            received = 0

            async def receive_limited() -> dict:
                nonlocal received
                message = await receive()
                if message["type"] == "http.request":
                    received += len(message.get("body", b""))
                    st["bytes_in"] = received
                    if received > limit:
                        st["body_too_large"] = True
                        raise _BodyTooLarge()
                return message

            await self.app(scope, receive_limited, send_wrapped)
        finally:
            if admitted:
                self.state["admitted"] -= 1
            st["timings_ms"]["total"] = (time.perf_counter() - t0) * 1e3
            logs.log_request(rid, scope.get("method", ""), path, status_box["status"], st)


def _request_id(given: str | None) -> str:
    if given and len(given) <= 64 and all(c.isalnum() or c in "-_." for c in given):
        return given
    return uuid.uuid4().hex[:16]


# ------------------------------------------------------------------------------------------------ inputs
def _image_size(data: bytes, field: str, settings: ServiceSettings) -> None:
    """422 when an image's header says it is larger than the limits (read before decoding anything)."""
    w = h = None
    if data[:6] == b"\x93NUMPY":
        import numpy as np

        try:
            buf = io.BytesIO(data)
            version = np.lib.format.read_magic(buf)
            read_header = {(1, 0): np.lib.format.read_array_header_1_0,
                           (2, 0): np.lib.format.read_array_header_2_0}.get(version)
            shape = read_header(buf)[0] if read_header else ()  # the header only
            if len(shape) == 2:
                h, w = shape
        except Exception:  # noqa: BLE001 - the loader will say what is wrong with it
            return
    else:
        from PIL import Image

        try:
            with Image.open(io.BytesIO(data)) as im:  # reads the header only
                w, h = im.size
        except Exception:  # noqa: BLE001 - not an image: the loader says so with the CLI's message
            return
    if w is None or h is None:
        return
    side, px = settings.max_image_side_px, settings.max_image_pixels
    if max(w, h) > side or w * h > px:
        raise ServiceError(422, "ImageTooLarge", f"{field}: image is {w}x{h} px, over the service's limit of "
                           f"{side} px per side and {px} pixels (max_image_side_px, max_image_pixels); downscale "
                           "the images and the intrinsics together")


async def _frame_job(settings: ServiceSettings, color: UploadFile, depth: UploadFile, intrinsics: str,
                     camera_pose: str | None) -> dict[str, Any]:
    color_b, depth_b = await color.read(), await depth.read()
    if not color_b:
        raise ServiceError(422, "InputError", "color: the uploaded file is empty; send the colour PNG")
    if not depth_b:
        raise ServiceError(422, "InputError", "depth: the uploaded file is empty; send depth.png (uint16 mm) or .npy")
    _image_size(color_b, "color", settings)
    _image_size(depth_b, "depth", settings)
    if depth_b[:6] == b"\x93NUMPY":
        suffix = ".npy"
    elif depth_b[:8] == b"\x89PNG\r\n\x1a\n":
        suffix = ".png"
    else:
        # neither magic: the file name's suffix, which the CLI's loader accepts or rejects with its message
        suffix = os.path.splitext(depth.filename or "")[1].lower() or ".png"
    return {"color": color_b, "depth": depth_b, "depth_suffix": suffix, "intrinsics": intrinsics.encode(),
            "camera_pose": None if camera_pose in (None, "") else camera_pose.encode()}


def _config_overrides(text: str | None) -> dict[str, Any]:
    if text in (None, ""):
        return {}
    try:
        obj = json.loads(text)
    except ValueError as e:
        raise ServiceError(422, "ConfigError", f"config: not valid JSON ({e}); send an object of pipeline "
                           'settings, e.g. {"k_diverse": 5}') from None
    if not isinstance(obj, dict):
        raise ServiceError(422, "ConfigError", f"config must be a JSON object of pipeline settings, got {obj!r:.60}")
    return obj


def _validation_message(exc: RequestValidationError) -> str:
    """FastAPI's validation error as one line naming the form field."""
    errs = exc.errors()
    e = errs[0] if errs else {"loc": (), "msg": "invalid request"}
    loc = [str(x) for x in e.get("loc", ()) if x not in ("body", "query", "header")]
    where = f"form field {'.'.join(loc)!r}" if loc else "request"
    return f"{where}: {e.get('msg', 'invalid')}" + (f" (and {len(errs) - 1} more)" if len(errs) > 1 else "")


def _target_pixel_override(text: str | None) -> dict[str, Any]:
    """The form field ``target_pixel`` ("u,v") as the pipeline setting of that name ({} when absent)."""
    if text in (None, ""):
        return {}
    from llm_handover.core.text import parse_target_pixel
    from llm_handover.errors import InputError

    try:
        return {"target_pixel": list(parse_target_pixel(text, "target_pixel"))}
    except InputError as e:
        raise ServiceError(422, "InputError", str(e)) from None


def _answer_error(answer: dict[str, Any]) -> ServiceError:
    """A worker's error answer as the HTTP error; where the CLI's message says to point with
    ``--target-pixel``, it also says how in this service (with an ambiguous target's candidates)."""
    msg, cands = answer["message"], answer.get("candidates")
    if "--target-pixel" in msg:
        msg += '; here: send the form field target_pixel="u,v"' + (
            " with the pixel_uv of the one meant (error.candidates)" if cands else "")
    return ServiceError(answer["status"], answer["type"], msg, candidates=cands)


# ------------------------------------------------------------------------------------------------ app
def create_app(settings: ServiceSettings | None = None) -> FastAPI:
    """The service's ASGI app. The bearer token is read from ``LLM_HANDOVER_API_TOKEN`` here, once."""
    settings = settings or ServiceSettings()
    token = os.environ.get(TOKEN_ENV) or None
    pool = WorkerPool(settings.workers, {"pipeline": settings.pipeline, "warmup": settings.warmup,
                                         "warmup_simulate": settings.warmup_simulate,
                                         "threads": threads_per_worker(settings)},
                      start_timeout_s=settings.worker_start_timeout_s, kill_grace_s=settings.deadline_grace_s)
    state: dict[str, Any] = {"admitted": 0, "pool": pool}

    @asynccontextmanager
    async def lifespan(_app: FastAPI):
        await pool.start()
        yield
        await pool.stop()

    app = FastAPI(
        title="llm-handover", version=__version__, lifespan=lifespan,
        description="Task-oriented robot-to-human handovers from one RGB-D image: the llm-handover pipeline as a "
                    "stateless HTTP service (docs/service.md).",
    )
    app.state.settings = settings
    app.state.pool = pool
    app.add_middleware(ServiceMiddleware, settings=settings, token=token, state=state)

    # ---------------------------------------------------------------------------------------- errors
    @app.exception_handler(ServiceError)
    async def _service_error(request: Request, exc: ServiceError):
        request.state.outcome, request.state.error_type = "error", exc.type
        return error_response(exc.status, exc.type, exc.message, exc.headers, exc.candidates)

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, exc: RequestValidationError):
        request.state.outcome, request.state.error_type = "error", "InputError"
        return error_response(422, "InputError", _validation_message(exc))

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException):
        if getattr(request.state, "body_too_large", False):
            request.state.outcome, request.state.error_type = "rejected", "PayloadTooLarge"
            return error_response(413, "PayloadTooLarge", f"request body is over the service's limit of "
                                  f"{settings.max_body_bytes} bytes (max_body_bytes)")
        kind = {400: "MalformedRequest", 404: "NotFound", 405: "MethodNotAllowed"}.get(exc.status_code, "HTTPError")
        detail = str(exc.detail)
        if exc.status_code == 400 and "parsing the body" in detail:
            detail = "the multipart/form-data body could not be parsed; send the fields as multipart form parts"
        request.state.outcome, request.state.error_type = "error", kind
        return error_response(exc.status_code, kind, detail, getattr(exc, "headers", None))

    @app.exception_handler(Exception)
    async def _crash(request: Request, exc: Exception):  # a bug in the HTTP layer: 500, the service stays up
        request.state.outcome, request.state.error_type = "error", "InternalError"
        logs.log.exception("request %s failed", getattr(request.state, "request_id", "?"))
        return error_response(500, "InternalError", f"internal error ({type(exc).__name__}); see the service log")

    async def run_job(request: Request, job: dict[str, Any]) -> Response:
        st = request.state
        job["request_id"] = st.request_id
        try:
            answer, t = await pool.run(job, st.deadline)
        except DeadlineExceeded as e:
            raise ServiceError(504, "DeadlineExceeded", f"{e} (deadline {st.deadline_s:g} s; the server's is "
                               f"deadline_s = {settings.deadline_s:g} s)") from None
        except WorkerCrashed as e:
            raise ServiceError(500, "WorkerCrashed", str(e)) from None
        st.timings_ms.update(queue=round(t["queue"], 2), worker=round(t["worker"], 2))
        st.worker = t["worker_index"]
        if not answer["ok"]:
            raise _answer_error(answer)
        st.timings_ms.update({k: round(v, 2) for k, v in answer.get("timings_ms", {}).items()})
        server_timing = ", ".join(f"{k};dur={v:.1f}" for k, v in st.timings_ms.items())
        return Response(answer["body"], media_type="application/json", headers={"Server-Timing": server_timing})

    # ---------------------------------------------------------------------------------------- routes
    @app.get("/healthz", response_model=Health, tags=["probes"], summary="liveness")
    async def healthz():
        return {"status": "ok"}

    @app.get("/readyz", response_model=Ready, tags=["probes"], summary="readiness: every worker warm",
             responses={503: {"model": Ready}})
    async def readyz():
        status = "failed" if pool.startup_error else ("ready" if pool.ready >= pool.n else "starting")
        body = {"status": status, "workers": pool.n, "workers_ready": pool.ready, "restarts": pool.restarts,
                "error": pool.startup_error}
        return JSONResponse(body, status_code=200 if status == "ready" else 503)

    @app.get("/v1/info", response_model=Info, tags=["info"], summary="version, backends, model and prompt hashes",
             responses={**_ERRORS})
    async def info():
        if not pool.info:
            raise ServiceError(503, "NotReady", "no worker is warm yet; see GET /readyz", {"Retry-After": "2"})
        limits = settings.model_dump(include={"max_body_bytes", "max_image_side_px", "max_image_pixels",
                                              "deadline_s", "max_queue"})
        limits["threads_per_worker"] = threads_per_worker(settings)
        return {**pool.info, "limits": {**limits, "auth": token is not None}, "workers": pool.n}

    @app.post("/v1/handover", response_model=HandoverResult, responses={**_ERRORS}, tags=["pipeline"],
              summary="the whole pipeline on one RGB-D image (the `llm-handover run --json` object)")
    async def handover(
        request: Request,
        color: UploadFile = File(..., description="colour image, PNG (RGB uint8)"),
        depth: UploadFile = File(..., description="depth: PNG uint16 millimetres (times depth_scale) or .npy float32 metres"),
        intrinsics: str = Form(..., description='JSON text {"fx","fy","cx","cy","width","height","depth_scale"}'),
        task: str = Form(..., min_length=1, max_length=2000, description="the request, e.g. 'hand me the mug, I want to drink'"),
        camera_pose: str | None = Form(None, description='JSON text {"cam2world": 4x4}; needed for the handover pose'),
        object: str | None = Form(None, max_length=200, description="object name (default: read from the task)"),
        config: str | None = Form(None, description='JSON text of pipeline overrides, e.g. {"k_diverse": 5}'),
        simulate: bool = Form(False, description="also execute the grasp and handover on a simulated Panda"),
        target_pixel: str | None = Form(None, description='"u,v": a pixel on the object meant (run --target-pixel)'),
    ):
        job = await _frame_job(settings, color, depth, intrinsics, camera_pose)
        over = {**_config_overrides(config), **_target_pixel_override(target_pixel)}
        job.update(kind="handover", task=task, object=object or None, config=over, simulate=simulate)
        request.state.object = object
        return await run_job(request, job)

    @app.post("/v1/perceive", response_model=PerceiveResult, responses={**_ERRORS}, tags=["pipeline"],
              summary="object and part segmentation with 3D part geometry and the masks (PNG, base64)")
    async def perceive(
        request: Request,
        color: UploadFile = File(..., description="colour image, PNG (RGB uint8)"),
        depth: UploadFile = File(..., description="depth: PNG uint16 millimetres or .npy float32 metres"),
        intrinsics: str = Form(..., description="JSON text of the intrinsics"),
        object: str = Form(..., min_length=1, max_length=200, description="object name, e.g. mug"),
        camera_pose: str | None = Form(None, description='JSON text {"cam2world": 4x4}: geometry in the world frame'),
        parts: str | None = Form(None, description="comma-separated part names (default: the class's)"),
        config: str | None = Form(None, description='JSON text of overrides (segmenter, parts_backend, seed)'),
    ):
        job = await _frame_job(settings, color, depth, intrinsics, camera_pose)
        names = [p.strip() for p in parts.split(",") if p.strip()] if parts else None
        job.update(kind="perceive", object=object, parts=names, config=_config_overrides(config))
        return await run_job(request, job)

    @app.post("/v1/reason", response_model=ReasonResult, responses={**_ERRORS}, tags=["pipeline"],
              summary="Task Reasoning alone (the `llm-handover reason --json` object)")
    async def reason(request: Request, body: ReasonRequest):
        job = {"kind": "reason", "object": body.object, "task": body.task, "parts": body.parts}
        return await run_job(request, job)

    if os.environ.get("LLM_HANDOVER_SERVICE_TEST_CRASH") == "1":
        @app.post("/v1/_crash", include_in_schema=False)
        async def crash(request: Request):  # tests only: a request whose worker process dies
            return await run_job(request, {"kind": "crash"})

        @app.post("/v1/_sleep", include_in_schema=False)
        async def sleep(request: Request, seconds: float = 1.0):  # tests only: a request that keeps its worker busy
            return await run_job(request, {"kind": "sleep", "seconds": min(seconds, 30.0)})

    return app

