"""Each stage page names every field of its PipelineConfig sections (scripts/config_tables.py writes them)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("config_tables", REPO / "scripts" / "config_tables.py")
T = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = T
_spec.loader.exec_module(T)


@pytest.mark.parametrize("page", sorted(T.PAGES))
def test_the_stage_page_lists_its_config_fields(page):
    from llm_handover.pipeline import PipelineConfig

    text = (REPO / page).read_text()
    for section in T.PAGES[page]:
        rows = T.section_rows(getattr(PipelineConfig(), section), section)
        missing = [name for name, _ in rows if f"`{name}`" not in text]
        assert not missing, (f"{page} does not list {missing}; regenerate its table with "
                             f"PYTHONPATH=src python scripts/config_tables.py {' '.join(T.PAGES[page])}")


def test_every_section_has_a_page():
    import dataclasses

    from llm_handover.pipeline import PipelineConfig

    sections = {f.name for f in dataclasses.fields(PipelineConfig) if dataclasses.is_dataclass(getattr(PipelineConfig(), f.name))}
    assert sections == {s for secs in T.PAGES.values() for s in secs}
