"""Structured request logs: one JSON line per request on the ``llm_handover.service.access`` logger.

A line holds the request id, method, path, status, outcome (``ok`` | ``error`` | ``rejected``), the error
type, the timings in milliseconds (total, queue, worker and the pipeline's own), the body size and the
worker that answered. Never headers (the bearer token), form values or image bytes.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Mapping
from typing import Any

log = logging.getLogger("llm_handover.service")
access = logging.getLogger("llm_handover.service.access")


def log_request(request_id: str, method: str, path: str, status: int, state: Mapping[str, Any]) -> None:
    if not access.isEnabledFor(logging.INFO):
        return
    outcome = state.get("outcome", "ok")
    if outcome == "ok" and status >= 400:
        outcome = "error"
    line = {
        "ts": round(time.time(), 3), "request_id": request_id, "method": method, "path": path, "status": status,
        "outcome": outcome, "error_type": state.get("error_type"),
        "timings_ms": {k: round(float(v), 2) for k, v in (state.get("timings_ms") or {}).items()},
        "bytes_in": int(state.get("bytes_in") or 0), "worker": state.get("worker"),
    }
    access.info(json.dumps(line, separators=(",", ":")))


def configure(level: int = logging.INFO) -> None:
    """Access lines as bare JSON on stderr; the service's other logs as ``level name: message``."""
    h = logging.StreamHandler()
    h.setFormatter(logging.Formatter("%(message)s"))
    access.handlers[:] = [h]
    access.propagate = False
    access.setLevel(level)
