"""The fuzz and fault suites' shared parts: outcome tally (printed at the end of the session by
tests/fuzz/conftest.py), a bounded runner that turns hangs into a failure, write-safety snapshots, and the
fake OpenAI-compatible server.

``LLM_HANDOVER_FUZZ_VARIANT`` (default 0) picks the corpus draw (tests/fuzz/corpus.py); a variant not
used while developing is the "fresh corpus" check.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import shutil
import threading
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

# the fake OpenAI server lives in tests/fake_openai.py (shared with the llm and reasoning tests)
from fake_openai import FakeOpenAI, completion, send  # noqa: F401

VARIANT = int(os.environ.get("LLM_HANDOVER_FUZZ_VARIANT", "0"))
#: seconds any single case may take before it counts as a hang
CASE_TIMEOUT_S = 30.0
FAILURE_CLASSES = ("traceback", "hang", "overwrite", "write_outside", "leak", "wrong_outcome")

TALLY: Counter = Counter()


def tally(kind: str, outcome: str) -> None:
    """Count one case: ``kind`` (input:library / input:cli / input:subprocess / fault:...) and its outcome."""
    TALLY[("tried", kind.split(":")[0])] += 1
    TALLY[("via", kind)] += 1
    TALLY[("outcome", outcome)] += 1


# ------------------------------------------------------------------------------------------------ running
def bounded(fn: Callable[[], Any], timeout_s: float = CASE_TIMEOUT_S) -> tuple[str, Any]:
    """Run ``fn`` in a daemon thread: ("ok", value) | ("error", exception) | ("hang", None)."""
    box: dict[str, Any] = {}

    def work():
        try:
            box["v"] = fn()
        except BaseException as e:  # noqa: BLE001
            box["e"] = e

    th = threading.Thread(target=work, daemon=True)
    th.start()
    th.join(timeout_s)
    if th.is_alive():
        return "hang", None
    if "e" in box:
        return "error", box["e"]
    return "ok", box.get("v")


def classify_exception(e: BaseException) -> str:
    from llm_handover.errors import HandoverError

    if isinstance(e, HandoverError):
        msg = str(e)
        if not msg.strip():
            return "traceback"
        return "input_error" if e.exit_code == 2 else "runtime_error"
    return "traceback"


def run_cli(argv: list[str], env: dict[str, str] | None = None, timeout_s: float = CASE_TIMEOUT_S) -> dict[str, Any]:
    """``llm_handover.cli.main.main(argv)`` in this process (stdout/stderr captured, bounded in time)."""
    from llm_handover.cli.main import main

    out, err = io.StringIO(), io.StringIO()
    old = {k: os.environ.get(k) for k in (env or {})}
    os.environ.update(env or {})
    try:
        def call():
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                try:
                    return main(argv)
                except SystemExit as e:  # argparse
                    return int(e.code or 0)
        status, rc = bounded(call, timeout_s)
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return {"status": status, "rc": rc, "stdout": out.getvalue(), "stderr": err.getvalue()}


def cli_outcome(res: dict[str, Any]) -> str:
    """The outcome class of a CLI run: ok / input_error / runtime_error, or a failure class."""
    if res["status"] == "hang":
        return "hang"
    if res["status"] == "error":
        return "traceback"
    err = res["stderr"]
    if "Traceback" in err or "internal error" in err:
        return "traceback"
    rc = res["rc"]
    if rc == 0:
        return "ok"
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    errs = [ln for ln in lines if ln.startswith("error: ") or ": error: " in ln]
    if len(errs) != 1 or lines[-1] != errs[0]:
        return "traceback"  # not one error line
    return {2: "input_error", 1: "runtime_error"}.get(rc, "wrong_outcome")


# ------------------------------------------------------------------------------------------------ write safety
def snapshot(root: Path) -> dict[str, str]:
    """Every entry under ``root`` (not following symlinks) with a content hash for regular files."""
    out: dict[str, str] = {}
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        for n in dirnames + filenames:
            p = Path(dirpath) / n
            rel = str(p.relative_to(root))
            try:
                st = os.lstat(p)
            except OSError:
                continue
            import stat as _st

            if _st.S_ISREG(st.st_mode):
                out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
            elif _st.S_ISDIR(st.st_mode):
                out[rel] = "dir"
            else:
                out[rel] = f"special:{_st.S_IFMT(st.st_mode)}"
    return out


def write_violations(before: dict[str, str], after: dict[str, str], allowed_prefixes: tuple[str, ...]) -> list[str]:
    """Entries that existed before and changed or vanished (overwrite), and new entries outside
    ``allowed_prefixes`` (write_outside)."""
    def allowed(k: str) -> bool:
        return any(k == a or k.startswith(a + "/") for a in allowed_prefixes)

    bad = [f"overwrite:{k}" for k, v in before.items() if after.get(k) != v]
    bad += [f"write_outside:{k}" for k in after if k not in before and not allowed(k)]
    return bad


FAKE_KEY = "sk-fuzz-SECRET-0123456789abcdef"


def fresh_case(root: Path, i: int) -> Path:
    from fuzz_corpus import write_base_scene

    d = root / f"c{i:04d}"
    root.mkdir(parents=True, exist_ok=True)
    if d.exists():
        shutil.rmtree(d)
    d.mkdir()
    write_base_scene(d / "scene")
    return d


# ------------------------------------------------------------------------------------------------ model answers
def _kind(body: dict) -> str:
    name = ((body.get("response_format") or {}).get("json_schema") or {}).get("name")
    if name:
        return name
    text = " ".join(str(m.get("content", "")) for m in body.get("messages") or [])
    if "letter only" in text:
        return "mc"
    return "grasp_selection" if '"index"' in text else "task_reasoning"


VALID = {
    "task_reasoning": {"post_handover_task": "cut the bread with the blade", "object_parts": ["blade"],
                       "human_grasp_part": "handle", "robot_grasp_part": "blade"},
    "grasp_selection": {"reasoning": "far from the handle", "index": 1},
}


def _valid_text(body: dict, **override) -> str:
    k = _kind(body)
    if k == "mc":
        return "A"
    return json.dumps({**VALID.get(k, VALID["task_reasoning"]), **override})


def _grasp_inputs():
    from llm_handover.core.geometry import geometry_in_frame
    from llm_handover.core.types import Grasp

    rng = np.random.default_rng(3)
    handle = rng.normal([0.0, 0.0, 0.6], [0.05, 0.01, 0.01], (200, 3))
    blade = rng.normal([0.12, 0.0, 0.6], [0.05, 0.01, 0.003], (200, 3))
    parts = {"handle": geometry_in_frame(handle, "handle", None), "blade": geometry_in_frame(blade, "blade", None)}
    obj = geometry_in_frame(np.vstack([handle, blade]), "object", None)
    cands = []
    for x in (-0.04, 0.0, 0.08, 0.12, 0.16):
        pose = np.eye(4)
        pose[:3, 3] = [x, 0.0, 0.6]
        cands.append(Grasp(pose=pose, width=0.03, score=0.5))
    return cands, parts, {"handle": handle, "blade": blade}, obj
