"""Print the config tables of the stage doc pages (the fields of ``PipelineConfig``'s sections, with
their defaults), e.g. ``PYTHONPATH=src python scripts/config_tables.py grasping selection``.
``tests/test_docs_configs.py`` checks that each page names every field of its sections."""

from __future__ import annotations

import dataclasses
import json
import sys

#: doc page -> the PipelineConfig sections it documents
PAGES = {
    "docs/reasoning.md": ("reasoning",),
    "docs/perception.md": ("segmentation", "parts"),
    "docs/part_reasoning.md": ("part_reasoning",),
    "docs/grasping.md": ("grasping", "selection", "handover"),
    "docs/simulation.md": ("simulation",),
}


def section_rows(cfg, prefix: str) -> list[tuple[str, str]]:
    """(dotted field, default as JSON) of a config and its nested configs, depth first."""
    from llm_handover.core.config import config_to_dict

    plain = config_to_dict(cfg)
    rows, nested = [], []
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if dataclasses.is_dataclass(v):
            nested.append((f.name, v))
            continue
        text = json.dumps(plain[f.name])
        rows.append((f"{prefix}.{f.name}", text if len(text) < 60 else text[:57] + "..."))
    for name, v in nested:
        rows += section_rows(v, f"{prefix}.{name}")
    return rows


def table(section: str) -> str:
    from llm_handover.pipeline import PipelineConfig

    cfg = getattr(PipelineConfig(), section)
    lines = [f"`{section}` ({type(cfg).__name__}):", "", "| field | default |", "|---|---|"]
    lines += [f"| `{name}` | `{default}` |" for name, default in section_rows(cfg, section)]
    return "\n".join(lines)


if __name__ == "__main__":
    for s in sys.argv[1:]:
        print(table(s) + "\n")
