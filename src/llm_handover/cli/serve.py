"""``llm-handover serve [--host 127.0.0.1] [--port 8080] [--workers N] [--config FILE]``: the HTTP service."""

from __future__ import annotations

import argparse
from pathlib import Path


HELP = "the pipeline as an HTTP service (FastAPI on uvicorn; docs/service.md)"


def register(sub) -> None:
    p = sub.add_parser("serve", help=HELP, description=(
        "Serve the pipeline over HTTP (docs/service.md): POST /v1/handover, /v1/reason, /v1/perceive, "
        "GET /healthz, /readyz, /v1/info; warm worker processes, a bounded queue and per-request deadlines."))
    p.add_argument("--host", default=None, help="address to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=None, help="port (default 8080; 0 picks a free one)")
    p.add_argument("--workers", type=int, default=None,
                   help="pipeline worker processes, each warm and answering one request at a time (default 1)")
    p.add_argument("--config", type=Path, default=None,
                   help="JSON/TOML file: a 'service' table of limits, other keys are pipeline overrides")
    p.add_argument("--max-queue", type=int, default=None, help="requests that may wait for a worker (default 8)")
    p.add_argument("--deadline-s", type=float, default=None, help="per-request deadline in seconds (default 30)")
    p.add_argument("--max-body-mb", type=float, default=None, help="request body limit in MB (default 32)")
    p.add_argument("--no-warmup", action="store_true", help="skip the warm-up run (the first request pays for it)")
    p.set_defaults(func=cmd_serve)


def cmd_serve(args: argparse.Namespace) -> int:
    import logging

    import uvicorn

    from llm_handover.service import create_app, load_settings, logs

    settings = load_settings(
        args.config, host=args.host, port=args.port, workers=args.workers, max_queue=args.max_queue,
        deadline_s=args.deadline_s,
        max_body_bytes=None if args.max_body_mb is None else int(args.max_body_mb * 1024 * 1024),
        warmup=False if args.no_warmup else None,
    )
    logs.configure()
    logging.getLogger("llm_handover.service").setLevel(logging.INFO)
    app = create_app(settings)
    log = logging.getLogger("llm_handover.service")
    log.info("llm-handover serve on http://%s:%d with %d worker(s)", settings.host, settings.port, settings.workers)
    uvicorn.run(app, host=settings.host, port=settings.port, access_log=False, log_level="warning",
                timeout_graceful_shutdown=5)
    return 0
