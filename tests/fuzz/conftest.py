"""Fixtures and the end-of-session summary of the fuzz and fault suites (helpers: fuzzkit.py)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from fuzzkit import FAILURE_CLASSES, FAKE_KEY, TALLY, VARIANT, FakeOpenAI


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if not TALLY:
        return
    tr = terminalreporter
    tr.section(f"fuzz and fault suites (corpus variant {VARIANT})")
    tr.write_line(f"inputs tried: {TALLY[('tried', 'input')]}   LLM faults tried: {TALLY[('tried', 'fault')]}   "
                  f"property examples: {TALLY[('tried', 'property')]}")
    tr.write_line("by entry point: " + ", ".join(f"{k[1]} {v}" for k, v in sorted(TALLY.items()) if k[0] == "via"))
    tr.write_line("outcomes: " + ", ".join(f"{k[1]} {v}" for k, v in sorted(TALLY.items()) if k[0] == "outcome"
                                           and k[1] not in FAILURE_CLASSES))
    tr.write_line("failures: " + ", ".join(f"{c} {TALLY[('outcome', c)]}" for c in FAILURE_CLASSES))


@pytest.fixture(scope="module")
def fake_openai(monkeypatch_module):
    with FakeOpenAI() as srv:
        monkeypatch_module.setenv("OPENAI_BASE_URL", srv.url)
        monkeypatch_module.setenv("OPENAI_API_KEY", FAKE_KEY)
        t0 = time.monotonic()
        yield srv
        assert time.monotonic() - t0 < 600, "the fault suite ran past its time bound"


@pytest.fixture(scope="module")
def monkeypatch_module():
    mp = pytest.MonkeyPatch()
    yield mp
    mp.undo()


@pytest.fixture
def case_dir(tmp_path_factory):
    """A fresh folder per case: ``scene/`` (a copy of the base scene) and the path ``out`` (absent)."""
    from corpus import write_base_scene

    d = tmp_path_factory.mktemp("case")
    write_base_scene(d / "scene")
    return d


