"""CLI conventions: help on everything, -v/-q anywhere, a fast lazy --help, ``python -m llm_handover``,
progress bars only on a terminal."""

from __future__ import annotations

import argparse
import io
import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest

from llm_handover.cli.main import _log_level, build_parser, main

SRC = str(Path(__file__).resolve().parents[2] / "src")


def _walk(parser: argparse.ArgumentParser, path: str = "llm-handover"):
    yield path, parser
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, sub in a.choices.items():
                yield from _walk(sub, f"{path} {name}")


def test_every_command_has_a_description_and_every_option_a_help():
    missing = []
    for path, p in _walk(build_parser()):
        if not p.description:
            missing.append(f"{path}: no description")
        for a in p._actions:
            if a.option_strings and not (a.help and a.help.strip()):
                missing.append(f"{path} {a.option_strings[0]}: no help")
    assert not missing, "\n".join(missing)


def test_defaults_are_shown_in_help(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "--seed SEED random seed" in out and "result (default: 0)" in out and "(default: 10)" in out


@pytest.mark.parametrize("argv, level", [
    (["-v", "reason", "--object", "mug", "--task", "drink"], logging.INFO),
    (["reason", "-v", "--object", "mug", "--task", "drink"], logging.INFO),
    (["reason", "--object", "mug", "--task", "drink", "-vv"], logging.DEBUG),
    (["-v", "reason", "--object", "mug", "--task", "drink", "-v"], logging.DEBUG),
    (["reason", "--object", "mug", "--task", "drink", "-q"], logging.ERROR),
    (["dataset", "generate", "--out", "x", "-v"], logging.INFO),
    (["eval", "parts", "--data", "d", "--out", "o", "--quiet"], logging.ERROR),
    (["reason", "--object", "mug", "--task", "drink"], logging.WARNING),
])
def test_verbosity_flags_anywhere(argv, level):
    assert _log_level(build_parser(argv).parse_args(argv)) == level


def test_quiet_reason_still_prints_its_answer(capsys):
    assert main(["reason", "--object", "mug", "--task", "I want to drink", "-q"]) == 0
    assert "human grasp part : handle" in capsys.readouterr().out


def _python(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=120,
                          env=dict(os.environ, PYTHONPATH=SRC))


def test_python_dash_m_and_version():
    r = _python("-m", "llm_handover", "--version")
    assert r.returncode == 0 and r.stdout.startswith("llm-handover ")
    r = _python("-m", "llm_handover", "reason", "--object", "knife", "--task", "cut bread", "--json")
    assert r.returncode == 0 and '"human_grasp_part"' in r.stdout


def test_help_and_version_import_nothing_heavy():
    code = ("import sys\nfrom llm_handover.cli.main import main\n"
            "for argv in (['--help'], ['--version']):\n"
            "    try:\n        main(argv)\n    except SystemExit:\n        pass\n"
            "heavy = sorted({m.split('.')[0] for m in sys.modules} & {'numpy', 'scipy', 'PIL', 'open3d', "
            "'trimesh', 'pydantic', 'tqdm'})\nprint('HEAVY', heavy)\n")
    r = _python("-c", code)
    assert r.returncode == 0 and "HEAVY []" in r.stdout, r.stdout + r.stderr


def test_progress_bar_only_on_a_terminal(monkeypatch):
    from llm_handover.core import progress

    class Tty(io.StringIO):
        def isatty(self):
            return True

    try:
        for tty, allowed, drawn in ((True, True, True), (False, True, False), (True, False, False)):
            err = Tty() if tty else io.StringIO()
            monkeypatch.setattr(sys, "stderr", err)
            progress.configure(allowed)
            assert list(progress.progress(range(5), total=5, desc="scenes", unit="scene")) == list(range(5))
            text = err.getvalue()
            assert ("scenes" in text and "5/5" in text) == drawn, (tty, allowed, text)
    finally:
        progress.configure(False)
