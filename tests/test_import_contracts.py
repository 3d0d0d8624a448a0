"""The layering of docs/architecture.md, as import-linter contracts in pyproject.toml: core <- the stage
packages (no stage imports another; the LLM layer only through ``llm_handover.llm``) <- pipeline <- {cli,
evaluation, service}."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _lint(config: Path, src: Path = REPO / "src") -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(src))
    code = "import sys; from importlinter.cli import lint_imports_command; sys.exit(lint_imports_command())"
    return subprocess.run([sys.executable, "-c", code, "--config", str(config), "--no-cache"], cwd=config.parent,
                          env=env, capture_output=True, text=True, timeout=300)


def test_the_import_contracts_hold():
    p = _lint(REPO / "pyproject.toml")
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-2000:]
    assert "0 broken" in p.stdout


def test_a_stage_importing_another_stage_breaks_the_contract(tmp_path):
    """The contract can fail: the same contracts on a copy of the package where grasping imports selection."""
    import shutil

    src = tmp_path / "src"
    shutil.copytree(REPO / "src" / "llm_handover", src / "llm_handover",
                    ignore=shutil.ignore_patterns("__pycache__", "*.json", "*.md", "*.gguf"))
    bad = src / "llm_handover" / "grasping" / "_bad.py"
    bad.write_text("from llm_handover.selection import select_grasp  # noqa: F401\n")
    cfg = tmp_path / "pyproject.toml"
    cfg.write_text((REPO / "pyproject.toml").read_text())
    p = _lint(cfg, src)
    assert p.returncode != 0 and "llm_handover.grasping._bad -> llm_handover.selection" in p.stdout, p.stdout[-2000:]
