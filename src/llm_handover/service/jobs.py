"""What a pipeline worker process does: warm up once, then answer jobs (handover, perceive, reason).

Runs inside a worker process (:mod:`llm_handover.service.workers`); it is the only part of the service
that imports the pipeline. Uploaded images are written to a private temporary folder and decoded by the
same loaders as the CLI (:func:`llm_handover.io.load_frame`), so an upload is accepted or rejected
exactly as ``llm-handover run --color --depth --intrinsics`` would, with the same message.

A job is a plain dict and so is its answer (both cross a process boundary): ``{"ok": True, "body": <JSON
text>, "timings_ms": {...}}`` or ``{"ok": False, "status": int, "type": str, "message": str}``.
"""

from __future__ import annotations

import base64
import hashlib
import io
import logging
import shutil
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

#: The embedded scenes of the warm-up runs and the tasks asked of them: a tool and a container (whose
#: up axis and hidden handle take code paths of their own).
WARMUP = (("hammer", "Hand me the hammer, I want to hit a nail"), ("mug", "Hand me the mug, I want to drink"))


def error_status(exc: BaseException) -> int:
    """The HTTP status of a :class:`~llm_handover.errors.HandoverError` (see docs/service.md)."""
    from llm_handover import errors as E

    if isinstance(exc, (E.LLMTimeoutError, E.DeadlineExceededError)):
        return 504
    if isinstance(exc, E.ReasoningError):
        return 502  # the model behind the reasoner failed
    if isinstance(exc, (E.InputError, E.PerceptionError, E.GraspError, E.BackendUnavailableError)):
        return 422  # this request's content: a bad input, or no object / no grasp in it
    return 500


def pointable_candidates(e: BaseException, limit: int = 6) -> list[dict[str, Any]]:
    """The objects an :class:`~llm_handover.errors.AmbiguousTargetError` found about equally likely (its
    grounding candidates, best first, at most ``limit`` of them sharing no instance), each with a pixel to
    point at it by: the client sends it back as the form field ``target_pixel`` = ``"u,v"``."""
    out: list[dict[str, Any]] = []
    taken: set[int] = set()
    for r in getattr(e, "candidates", None) or []:
        ids = set(r.get("instances", ()))
        if "pixel_uv" not in r or ids & taken:
            continue
        taken |= ids
        out.append({"instances": sorted(ids), "pixel_uv": list(r["pixel_uv"]), "score": r.get("score"),
                    "looks_like": (r.get("top_classes") or [[None]])[0][0]})
        if len(out) >= limit:
            break
    return out


def one_line(exc: BaseException) -> str:
    """The CLI's one-line message (``llm-handover`` prints ``error: <this>``)."""
    return " ".join(str(exc).split()) or type(exc).__name__


class Worker:
    """The warm state of one worker process: a pipeline config, a reasoner, the kinematics."""

    def __init__(self, pipeline_overrides: Mapping[str, Any], warmup: bool = True, warmup_simulate: bool = True):
        t0 = time.perf_counter()
        from llm_handover.llm import make_reasoner
        from llm_handover.service.settings import check_pipeline_overrides

        self.tmp_root = Path(tempfile.mkdtemp(prefix="llm-handover-service-"))
        self.base_config = check_pipeline_overrides({**dict(pipeline_overrides), "write_artifacts": False},
                                                    "serve --config")
        self.reasoner = make_reasoner(self.base_config.reasoner)
        self.timings_ms: dict[str, float] = {"imports": (time.perf_counter() - t0) * 1e3}
        if warmup:
            self._warm_up(warmup_simulate)
        self.timings_ms["start"] = (time.perf_counter() - t0) * 1e3
        self.info = self._info()

    # ------------------------------------------------------------------------------------------- warm-up
    def _warm_up(self, simulate: bool) -> None:
        """Whole runs on embedded generated scenes: imports, first-call costs, the Panda IK model
        (reachability), the hold model and, with ``simulate``, the simulator's robot and world."""
        from llm_handover.datasets import make_scene
        from llm_handover.perception.grounding import preload as preload_grounding
        from llm_handover.pipeline import run_pipeline, simulate_result

        for cls, task in WARMUP:
            t0 = time.perf_counter()
            frame = self._cached_frame(cls)
            if frame is None:
                frame = make_scene(cls, instance=0, pose=0, seed=0).scene.frame
                self._cache_frame(cls, frame)
            t1 = time.perf_counter()
            result = run_pipeline(frame, task, cls, self.base_config, reasoner=self.reasoner)
            t2 = time.perf_counter()
            self.timings_ms.update({f"warmup_scene_{cls}": (t1 - t0) * 1e3, f"warmup_run_{cls}": (t2 - t1) * 1e3})
            if simulate and cls == WARMUP[0][0]:
                simulate_result(result, frame, None, max_reselections=0)
                self.timings_ms["warmup_simulation"] = (time.perf_counter() - t2) * 1e3
        # the embedded scenes hold one object each: the classifiers of a cluttered table's grounding
        # (fitted at first use) are loaded here, not by the first cluttered request
        t3 = time.perf_counter()
        preload_grounding(self.base_config.segmentation.grounding)
        self.timings_ms["warmup_grounding"] = (time.perf_counter() - t3) * 1e3

    # the warm-up scenes are generated once per service: a replacement worker reads them from the
    # pool's cache folder (LLM_HANDOVER_WARMUP_CACHE, removed when the service stops)
    def _cache_path(self, cls: str) -> Path | None:
        import os

        d = os.environ.get("LLM_HANDOVER_WARMUP_CACHE")
        return Path(d) / f"{cls}.npz" if d and Path(d).is_dir() else None

    def _cached_frame(self, cls: str):
        from llm_handover.core.types import CameraIntrinsics, RGBDFrame

        p = self._cache_path(cls)
        if p is None or not p.exists():
            return None
        try:
            with np_load(p) as z:
                intr = CameraIntrinsics.from_dict({k: z[k].item() for k in ("fx", "fy", "cx", "cy", "width",
                                                                             "height", "depth_scale")})
                return RGBDFrame(color=z["color"], depth_m=z["depth_m"], intrinsics=intr, cam2world=z["cam2world"])
        except Exception:  # noqa: BLE001 - a half-written cache file: generate the scene again
            return None

    def _cache_frame(self, cls: str, frame) -> None:
        import numpy as np

        p = self._cache_path(cls)
        if p is None or frame.cam2world is None:
            return
        tmp = p.with_name(f"{p.stem}.{id(self)}.tmp.npz")
        np.savez(tmp, color=frame.color, depth_m=frame.depth_m, cam2world=frame.cam2world,
                 **frame.intrinsics.to_dict())
        tmp.replace(p)

    def _info(self) -> dict[str, Any]:
        import importlib.metadata as md
        import platform

        import llm_handover
        from llm_handover.llm.query import prompt_hash, query_kinds

        prompts = {}
        for kind in query_kinds():
            try:
                prompts[kind] = prompt_hash(kind)
            except Exception:  # noqa: BLE001 - a kind registered at run time without a packaged prompt
                log.debug("no packaged prompt for %s", kind)
        pkg = Path(llm_handover.__file__).parent
        models = {str(p.relative_to(pkg)): hashlib.sha256(p.read_bytes()).hexdigest()[:16]
                  for p in sorted([*pkg.glob("*/*.json"), *pkg.glob("*/*.npz")])}
        versions = {"llm-handover": llm_handover.__version__, "python": platform.python_version()}
        for name in ("numpy", "open3d-cpu", "open3d", "pybullet", "pydantic"):
            try:
                versions[name] = md.version(name)
            except md.PackageNotFoundError:
                continue
        cfg = self.base_config
        return {
            "version": llm_handover.__version__,
            "versions": versions,
            "backends": {"reasoner": getattr(self.reasoner, "name", str(cfg.reasoner)), "segmenter": cfg.segmenter,
                         "parts_backend": cfg.parts_backend, "grasp_backend": cfg.grasp_backend,
                         "selector": cfg.selector},
            "pipeline_config": cfg.to_dict(),
            "prompt_hashes": prompts,
            "model_hashes": models,
            "warmup_ms": {k: round(v, 1) for k, v in self.timings_ms.items()},
        }

    # ------------------------------------------------------------------------------------------- jobs
    def handle(self, job: Mapping[str, Any]) -> dict[str, Any]:
        """Answer one job; every exception becomes an error answer (the worker keeps running)."""
        from llm_handover.errors import DeadlineExceededError, HandoverError
        from llm_handover.llm.chat import deadline_scope

        t0, c0 = time.perf_counter(), time.process_time()
        left = job.get("deadline_s")
        try:
            with deadline_scope(max(float(left), 1e-3) if left is not None else None):
                body, timings = self._dispatch(job)
        except DeadlineExceededError as e:  # the pipeline stopped itself between stages: the worker stays warm
            return {"ok": False, "status": 504, "type": "DeadlineExceeded",
                    "message": f"the request did not finish within its deadline of {float(left or 0):.3g} s (stopped "
                               f"after {getattr(e, 'stage', '') or 'a stage'}); send a longer X-Deadline-S, up to the "
                               "server's deadline_s"}
        except HandoverError as e:
            out = {"ok": False, "status": error_status(e), "type": type(e).__name__, "message": one_line(e)}
            cands = pointable_candidates(e)
            if cands:
                out["candidates"] = cands
            return out
        except Exception as e:  # a bug: answered as 500, logged with its traceback, the worker survives
            log.exception("job %s failed", job.get("request_id"))
            return {"ok": False, "status": 500, "type": "InternalError",
                    "message": f"internal error ({type(e).__name__}: {one_line(e)}); see the service log"}
        timings["worker_total"] = (time.perf_counter() - t0) * 1e3
        timings["worker_cpu"] = (time.process_time() - c0) * 1e3  # every thread of the worker process
        return {"ok": True, "body": body, "timings_ms": timings}

    def _dispatch(self, job: Mapping[str, Any]) -> tuple[str, dict[str, float]]:
        kind = job["kind"]
        if kind == "handover":
            return self._handover(job)
        if kind == "perceive":
            return self._perceive(job)
        if kind == "reason":
            return self._reason(job)
        if kind == "crash":  # tests: a request that kills its worker process
            import os

            os._exit(70)
        if kind == "sleep":  # tests: a request that keeps its worker busy (and does not check its deadline)
            time.sleep(float(job.get("seconds", 1.0)))
            return "{}", {}
        raise ValueError(f"unknown job kind {kind!r}")

    def _frame(self, job: Mapping[str, Any]):
        """The uploaded frame, decoded by the CLI's loaders from files in a private temporary folder."""
        from llm_handover.io import load_frame

        d = Path(tempfile.mkdtemp(dir=self.tmp_root))
        try:
            paths = {}
            for key, name in (("color", "color.png"), ("depth", "depth" + job["depth_suffix"]),
                              ("intrinsics", "intrinsics.json"), ("camera_pose", "camera_pose.json")):
                if job.get(key) is not None:
                    paths[key] = d / name
                    paths[key].write_bytes(job[key])
            try:
                return load_frame(paths["color"], paths["depth"], paths["intrinsics"], paths.get("camera_pose"))
            except Exception as e:  # the loaders name the file by its path: name it by its form field
                msg = str(e).replace(str(d) + "/", "")
                if msg != str(e) and hasattr(e, "args"):
                    e.args = (msg,)
                raise
        finally:
            shutil.rmtree(d, ignore_errors=True)

    def _config(self, overrides: Mapping[str, Any]):
        from llm_handover.service.settings import check_pipeline_overrides

        return check_pipeline_overrides(overrides or {}, "config", request=True, base=self.base_config)

    def _handover(self, job: Mapping[str, Any]) -> tuple[str, dict[str, float]]:
        from llm_handover.io.jsonio import dumps
        from llm_handover.pipeline import run_pipeline, simulate_result

        t0 = time.perf_counter()
        config = self._config(job.get("config") or {})
        frame = self._frame(job)
        t1 = time.perf_counter()
        result = run_pipeline(frame, job["task"], job.get("object"), config, reasoner=self.reasoner)
        t2 = time.perf_counter()
        timings = {"decode": (t1 - t0) * 1e3, "pipeline": (t2 - t1) * 1e3}
        if job.get("simulate"):
            result = simulate_result(result, frame, None)
            timings["simulation"] = (time.perf_counter() - t2) * 1e3
        t3 = time.perf_counter()
        body = dumps(result.to_json(), indent=None)
        timings["serialize"] = (time.perf_counter() - t3) * 1e3
        return body, timings

    def _perceive(self, job: Mapping[str, Any]) -> tuple[str, dict[str, float]]:
        from llm_handover.io.jsonio import dumps
        from llm_handover.perception.perceive import part_mask_images, perceive

        t0 = time.perf_counter()
        config = self._config(job.get("config") or {})
        frame = self._frame(job)
        t1 = time.perf_counter()
        from llm_handover.core.text import check_object_name, check_part_names  # the CLI's checks

        obj = check_object_name(job["object"])
        names = check_part_names(job["parts"]) if job.get("parts") else None
        res = perceive(frame, obj, names, segmenter=config.segmenter, parts_backend=config.parts_backend,
                       seed=config.seed)
        t2 = time.perf_counter()
        out = res.to_dict()
        out["masks"] = {"encoding": "png_base64", "object": _png_b64(res.objseg.mask.to_uint8()),
                        "parts": {n: _png_b64(m.to_uint8()) for n, m in part_mask_images(res).items()}}
        body = dumps(out, indent=None)
        return body, {"decode": (t1 - t0) * 1e3, "pipeline": (t2 - t1) * 1e3,
                      "serialize": (time.perf_counter() - t2) * 1e3}

    def _reason(self, job: Mapping[str, Any]) -> tuple[str, dict[str, float]]:
        from llm_handover.core.text import (  # the CLI's checks
            check_object_name,
            check_part_names,
            check_task_text,
        )
        from llm_handover.io.jsonio import dumps
        from llm_handover.reasoning.task import reason_about_task, task_from_utterance

        t0 = time.perf_counter()
        obj, task = check_object_name(job["object"]), check_task_text(job["task"])
        parts = check_part_names(job["parts"]) if job.get("parts") else None
        r = reason_about_task(obj, task_from_utterance(task), parts, self.reasoner)
        return dumps(r.to_dict(), indent=None), {"pipeline": (time.perf_counter() - t0) * 1e3}

    def close(self) -> None:
        shutil.rmtree(self.tmp_root, ignore_errors=True)


def np_load(path: Path):
    import numpy as np

    return np.load(path, allow_pickle=False)


def _png_b64(arr) -> str:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG", compress_level=1)
    return base64.b64encode(buf.getvalue()).decode("ascii")


__all__ = ["Worker", "error_status", "one_line"]
