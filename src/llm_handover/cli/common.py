"""Helpers shared by CLI verbs: JSON output. Imports nothing heavy at module level (``--help`` stays fast)."""

from __future__ import annotations

import sys
from typing import Any

#: Help text of ``--seed`` wherever a verb takes it.
SEED_HELP = "random seed: the same seed and inputs give the same result"


def print_json(obj: Any) -> None:
    from llm_handover.io.jsonio import dumps

    sys.stdout.write(dumps(obj) + "\n")
    sys.stdout.flush()
