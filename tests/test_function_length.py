"""No function in src/ is longer than about 120 lines (docs/architecture.md); the ones that are, listed
with the length they may not exceed, are work left to do."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "llm_handover"
MAX_LINES = 120
#: longer today (written by other issues of the same round), capped at their length: split them next
KNOWN_LONGER = {
    "llm/offline/affordance.py:reason": 186,
    "service/app.py:create_app": 153,
    "llm/offline/task_structure.py:_find_parts": 133,
    "datasets/clutter.py:_make_clutter_scene": 176,
    "evaluation/handover.py:run_pipeline_case": 134,
}


def _lengths():
    for f in sorted(SRC.rglob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                yield f"{f.relative_to(SRC)}:{node.name}", node.end_lineno - node.lineno + 1


def test_no_function_is_longer_than_about_120_lines():
    too_long = {k: n for k, n in _lengths() if n > KNOWN_LONGER.get(k, MAX_LINES)}
    assert not too_long, f"split these (limit {MAX_LINES} lines): {too_long}"
