"""Pipeline worker processes: the service's process model for CPU-bound work.

Each worker is a separate process (``spawn``) that imports the pipeline, builds the reasoner, loads the
kinematics and runs one warm-up handover (:class:`~llm_handover.service.jobs.Worker`), then answers one
job at a time over a pipe. The HTTP process stays light (no pipeline imports) and never runs the
pipeline itself, so:

* CPU work runs in parallel across workers (no GIL between them), one handover per worker at a time --
  the pipeline's per-process state (the reasoner's call counter and cache, the PyBullet client of the
  IK check, open3d) is never shared between two running handovers;
* a deadline is enforced for real: a worker still busy when its request's deadline passes is killed and
  replaced by a fresh warm one (a thread could not be stopped);
* a crash (a segfault in a native library, ``os._exit``) ends one worker, answers that request with 500
  and starts a replacement; the service keeps serving.
"""

from __future__ import annotations

import asyncio
import logging
import math
import multiprocessing as mp
import os
import signal
import threading
import time
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from typing import Any

log = logging.getLogger(__name__)


class DeadlineExceeded(Exception):
    """The request's deadline passed (``queued``: before a worker was free)."""

    def __init__(self, message: str, queued: bool = False):
        super().__init__(message)
        self.queued = queued


class WorkerCrashed(Exception):
    """The worker process died while answering."""


#: A worker is killed this long after its request's deadline by default (``deadline_grace_s``): the
#: pipeline inside checks the same deadline between stages (the job's ``deadline_s``,
#: :func:`llm_handover.llm.chat.deadline_scope`) and answers 504 itself when it can, which keeps the
#: worker warm; the kill is for work that does not stop.
KILL_GRACE_S = 0.5


# ------------------------------------------------------------------------------------------------ child side
def worker_main(conn: Any, payload: Mapping[str, Any]) -> None:  # pragma: no cover - runs in the child
    """Entry point of a worker process: warm up, report ready, answer jobs until the pipe closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops its workers
    if payload.get("warmup_cache"):
        os.environ["LLM_HANDOVER_WARMUP_CACHE"] = payload["warmup_cache"]
    if payload.get("threads"):  # BLAS / OpenMP (open3d) threads, read when those libraries load: set first
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, str(int(payload["threads"])))
    logging.basicConfig(level=payload.get("log_level", logging.WARNING),
                        format=f"worker {payload.get('index', '?')}: %(levelname)s %(name)s: %(message)s")
    try:
        from llm_handover.service.jobs import Worker

        worker = Worker(payload.get("pipeline") or {}, warmup=payload.get("warmup", True),
                        warmup_simulate=payload.get("warmup_simulate", True))
    except BaseException as e:  # noqa: BLE001 - reported to the parent, which does not retry a bad config
        conn.send({"ready": False, "type": type(e).__name__, "message": " ".join(str(e).split())})
        return
    conn.send({"ready": True, "info": worker.info})
    try:
        while True:
            try:
                job = conn.recv()
            except (EOFError, OSError):
                return
            conn.send(worker.handle(job))
    finally:
        worker.close()


# ------------------------------------------------------------------------------------------------ parent side
class WorkerProcess:
    """One worker process and its pipe (used by one request at a time)."""

    def __init__(self, index: int, payload: Mapping[str, Any]):
        ctx = mp.get_context("spawn")
        self.index = index
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=worker_main, args=(child, {**payload, "index": index}),
                                name=f"llm-handover-worker-{index}", daemon=True)
        self.proc.start()
        child.close()
        self.info: dict[str, Any] = {}
        self.jobs_done = 0

    def wait_ready(self, timeout_s: float) -> dict[str, Any]:
        if not self.conn.poll(timeout_s):
            self.kill()
            raise WorkerCrashed(f"worker {self.index} was not warm after {timeout_s:.0f} s")
        try:
            msg = self.conn.recv()
        except (EOFError, OSError):
            self.proc.join(1)
            raise WorkerCrashed(f"worker {self.index} died while starting (exit code {self.proc.exitcode})") from None
        if not msg.get("ready"):
            self.kill()
            raise StartupError(f"{msg.get('type')}: {msg.get('message')}")
        self.info = msg["info"]
        return self.info

    def call(self, job: Mapping[str, Any], timeout_s: float, grace_s: float = KILL_GRACE_S) -> dict[str, Any]:
        """Send ``job`` with ``timeout_s`` as its deadline (``deadline_s``: the pipeline stops itself between
        stages when it passes); wait at most ``grace_s`` longer for the answer, then kill the worker."""
        self.conn.send({**job, "deadline_s": max(timeout_s, 0.0)})
        if not self.conn.poll(max(timeout_s, 0.0) + grace_s):
            self.kill()
            raise DeadlineExceeded(f"the request did not finish within its deadline; worker {self.index} was "
                                   "stopped and is being replaced")
        try:
            answer = self.conn.recv()
        except (EOFError, OSError):
            self.proc.join(2)
            code = self.proc.exitcode
            raise WorkerCrashed(f"the pipeline worker died while answering (exit code {code}); it is being "
                                "replaced and the service keeps running") from None
        self.jobs_done += 1
        return answer

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(5)
        self.conn.close()


class StartupError(RuntimeError):
    """A worker could not start (a bad pipeline config); not retried."""


class WorkerPool:
    """``n`` warm worker processes behind an asyncio queue of idle ones."""

    def __init__(self, n: int, payload: Mapping[str, Any], start_timeout_s: float = 300.0,
                 kill_grace_s: float = KILL_GRACE_S):
        import tempfile

        self.n = n
        self.kill_grace_s = kill_grace_s
        self.payload = dict(payload)
        self._cache_dir = tempfile.mkdtemp(prefix="llm-handover-warmup-")  # warm-up scenes, made once
        self.start_timeout_s = start_timeout_s
        self._idle: asyncio.Queue[WorkerProcess] | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        # one thread per worker waits on its pipe, plus the ones starting replacements
        self._threads = ThreadPoolExecutor(max_workers=2 * n + 2, thread_name_prefix="worker-pipe")
        self._all: dict[int, WorkerProcess] = {}
        self._lock = threading.Lock()
        self.ready = 0
        self.restarts = 0
        self.info: dict[str, Any] = {}
        self.startup_error: str | None = None
        self._latencies_s: list[float] = []
        self._closed = False

    # ------------------------------------------------------------------------------------------- life
    async def start(self) -> None:
        """Start every worker; returns at once (workers warm up in the background, see :attr:`ready`)."""
        self._loop = asyncio.get_running_loop()
        self._idle = asyncio.Queue()
        for i in range(self.n):
            self._threads.submit(self._start_worker, i)

    def _start_worker(self, index: int) -> None:
        while not self._closed:
            t0 = time.perf_counter()
            try:
                w = WorkerProcess(index, {**self.payload, "warmup_cache": self._cache_dir})
                with self._lock:
                    self._all[index] = w
                w.wait_ready(self.start_timeout_s)
            except StartupError as e:
                self.startup_error = str(e)
                log.error("worker %d cannot start: %s", index, e)
                return
            except Exception as e:  # noqa: BLE001 - a crash while warming: try again
                log.error("worker %d failed to start (%s); retrying", index, e)
                time.sleep(1.0)
                continue
            if self._closed:
                w.kill()
                return
            with self._lock:
                self.info = self.info or w.info
                self.ready += 1
            log.info("worker %d warm in %.1f s", index, time.perf_counter() - t0)
            assert self._loop is not None and self._idle is not None
            self._loop.call_soon_threadsafe(self._idle.put_nowait, w)
            return

    async def stop(self) -> None:
        self._closed = True
        with self._lock:
            workers = list(self._all.values())
        for w in workers:
            w.kill()
        self._threads.shutdown(wait=False, cancel_futures=True)
        import shutil

        shutil.rmtree(self._cache_dir, ignore_errors=True)

    # ------------------------------------------------------------------------------------------- jobs
    def retry_after_s(self, waiting: int) -> int:
        """Seconds after which a rejected client may retry: the queue ahead of it at the median latency."""
        lat = sorted(self._latencies_s[-50:])
        median = lat[len(lat) // 2] if lat else 1.0
        return max(1, math.ceil(median * (waiting + 1) / max(self.ready, 1)))

    async def run(self, job: Mapping[str, Any], deadline: float) -> tuple[dict[str, Any], dict[str, float]]:
        """Run ``job`` on the next free worker before ``deadline`` (``time.monotonic()`` seconds).
        Returns the worker's answer and the time spent queued / in the worker (ms)."""
        assert self._idle is not None and self._loop is not None
        t0 = time.monotonic()
        try:
            w = await asyncio.wait_for(self._idle.get(), timeout=max(deadline - t0, 0.0))
        except (asyncio.TimeoutError, TimeoutError):
            raise DeadlineExceeded("the request's deadline passed while it waited for a free worker",
                                   queued=True) from None
        t1 = time.monotonic()
        if deadline - t1 <= 0:  # got a worker just as the deadline passed: do not start the job
            self._idle.put_nowait(w)
            raise DeadlineExceeded("the request's deadline passed while it waited for a free worker", queued=True)
        try:
            answer = await self._loop.run_in_executor(self._threads, w.call, job, deadline - t1, self.kill_grace_s)
        except (DeadlineExceeded, WorkerCrashed):
            self._replace(w)
            raise
        except BaseException:
            self._replace(w)  # the pipe's state is unknown (e.g. a cancelled request): never reuse it
            raise
        t2 = time.monotonic()
        self._latencies_s.append(t2 - t1)
        del self._latencies_s[:-200]
        self._idle.put_nowait(w)
        return answer, {"queue": (t1 - t0) * 1e3, "worker": (t2 - t1) * 1e3, "worker_index": w.index}

    def _replace(self, w: WorkerProcess) -> None:
        w.kill()
        with self._lock:
            self.ready -= 1
            self.restarts += 1
        if not self._closed:
            self._threads.submit(self._start_worker, w.index)
