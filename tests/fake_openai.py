"""A minimal OpenAI-compatible ``/v1/chat/completions`` server on 127.0.0.1 (stdlib), shared by the
tests that drive the ``openai`` backend over real HTTP: the fuzz/fault suite, the fallback test and the
task-driven evaluation test. ``behave(handler, body)`` writes each response (:func:`send`,
:func:`completion`); every request body and its ``Authorization`` header are recorded."""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any


class FakeOpenAI:
    """An OpenAI-compatible /v1/chat/completions server on 127.0.0.1 with injectable faults.

    ``behave(handler, body)`` (set per case) writes the response. Bounded: at most ``max_requests``
    requests in all (then 503), each connection with a socket timeout; stopped by the fixture."""

    def __init__(self, max_requests: int = 3000):
        self.max_requests = max_requests
        self.n_requests = 0
        self.behave: Callable[[BaseHTTPRequestHandler, dict], None] | None = None
        self.bodies: list[dict] = []
        self.auths: list[str] = []  # the Authorization header of each request, in order
        outer = self

        class Handler(BaseHTTPRequestHandler):
            timeout = 20

            def log_message(self, *a):
                pass

            def do_POST(self):
                outer.n_requests += 1
                try:
                    n = int(self.headers.get("Content-Length", "0"))
                    body = json.loads(self.rfile.read(n) or b"{}")
                except Exception:  # noqa: BLE001
                    body = {}
                outer.bodies.append(body)
                outer.auths.append(self.headers.get("Authorization", ""))
                if outer.n_requests > outer.max_requests or outer.behave is None:
                    return send(self, 503, b'{"error": {"message": "request budget spent"}}')
                try:
                    outer.behave(self, body)
                except (BrokenPipeError, ConnectionResetError):
                    pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.thread = threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.server.server_address[1]}/v1"

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.server.shutdown()
        self.server.server_close()


def send(h: BaseHTTPRequestHandler, code: int, data: bytes, ctype: str = "application/json",
         headers: dict[str, str] | None = None) -> None:
    h.send_response(code)
    h.send_header("Content-Type", ctype)
    h.send_header("Content-Length", str(len(data)))
    for k, v in (headers or {}).items():
        h.send_header(k, v)
    h.end_headers()
    h.wfile.write(data)


def completion(content: Any, model: str = "fake", **extra: Any) -> bytes:
    msg = {"role": "assistant", "content": content}
    body = {"id": "x", "object": "chat.completion", "created": 0, "model": model,
            "choices": [{"index": 0, "message": msg, "finish_reason": "stop"}],
            "usage": {"prompt_tokens": 1, "completion_tokens": 1, "total_tokens": 2}}
    body.update(extra)
    return json.dumps(body).encode()


