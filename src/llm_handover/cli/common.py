"""Helpers shared by CLI verbs: JSON and text output (secrets redacted, terminal escapes removed), argument
types. Imports nothing heavy at module level (``--help`` stays fast)."""

from __future__ import annotations

import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

#: Help text of ``--seed`` wherever a verb takes it.
SEED_HELP = "random seed: the same seed and inputs give the same result"


def print_json(obj: Any) -> None:
    """One JSON document on stdout, with secrets redacted (non-ASCII and control characters are escaped)."""
    from llm_handover.io.jsonio import dumps
    from llm_handover.llm.chat import redact, redact_obj

    sys.stdout.write(redact(dumps(redact_obj(obj))) + "\n")
    sys.stdout.flush()


def print_lines(lines: Iterable[Any]) -> None:
    """Text lines on stdout: secrets redacted, control characters and terminal escapes removed."""
    from llm_handover.core.text import printable
    from llm_handover.llm.chat import redact

    for line in lines:
        sys.stdout.write(printable(redact(str(line))) + "\n")
    sys.stdout.flush()


def out_path(text: str) -> Path:
    """argparse ``type`` of output folders: an empty string is an error (``Path("")`` is the current
    directory, and a run would write into it)."""
    import argparse

    if not text.strip():
        raise argparse.ArgumentTypeError("an empty path; give a folder, e.g. runs/first")
    return Path(text)


def add_llm_arguments(p: Any) -> None:
    """``--llm-timeout S`` (one model call, retries included) and ``--deadline S`` (the whole command)."""
    p.add_argument("--llm-timeout", type=float, default=None, metavar="S",
                   help="seconds one model call may take, retries included (env LLM_HANDOVER_LLM_TIMEOUT_S; default 60)")
    p.add_argument("--deadline", type=float, default=None, metavar="S",
                   help="seconds the whole run may take (env LLM_HANDOVER_DEADLINE_S; default none); failed "
                        "model calls fall back to the offline reasoner")


def llm_options_from_args(args: Any) -> dict[str, Any]:
    """``make_reasoner`` options from :func:`add_llm_arguments` (checked; nothing when not given)."""
    from llm_handover.llm.chat import check_seconds

    t = check_seconds(getattr(args, "llm_timeout", None), "--llm-timeout")
    return {} if t is None else {"timeout_s": t}
