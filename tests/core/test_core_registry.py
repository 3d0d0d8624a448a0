"""The one registry shape: by name, lazy optional backends, one typed error listing the known names."""

from __future__ import annotations

import pytest

from llm_handover.core.registry import Registry
from llm_handover.errors import ConfigError, UnknownNameError


def test_register_get_and_unknown_name_lists_known():
    reg: Registry = Registry("widget")

    @reg.register("a")
    def a():
        return 1

    reg.register("b", len)
    assert reg.get("a") is a and reg["b"] is len and list(reg) == ["a", "b"] and "a" in reg
    with pytest.raises(UnknownNameError) as e:
        reg.get("c")
    assert isinstance(e.value, ConfigError) and "unknown widget 'c'; known: a, b" in str(e.value)
    with pytest.raises(ConfigError):
        reg.register("a", len)  # a taken name


def test_lazy_entry_is_imported_when_chosen():
    reg: Registry = Registry("thing")
    reg.register("dumps", "json:dumps")
    import json

    assert reg.get("dumps") is json.dumps
    reg.register("missing", "llm_handover.no_such_module:x")
    with pytest.raises(ImportError):
        reg.get("missing")


@pytest.mark.parametrize("where, kind", [
    ("llm_handover.perception.object_segmentation:OBJECT_SEGMENTERS", "object segmenter"),
    ("llm_handover.perception.parts:PART_SEGMENTERS", "part segmenter"),
    ("llm_handover.grasping:BACKENDS", "grasp backend"),
    ("llm_handover.selection:SELECTORS", "grasp selector"),
    ("llm_handover.llm.reasoner:REASONERS", "reasoner"),
    ("llm_handover.handover.constraints:CONSTRAINTS", "handover constraint"),
])
def test_every_stage_uses_the_registry(where, kind):
    import importlib

    mod, attr = where.split(":")
    reg = getattr(importlib.import_module(mod), attr)
    assert isinstance(reg, Registry) and reg.kind == kind and len(reg) >= 1
    with pytest.raises(UnknownNameError, match=f"unknown {kind} 'nope'"):
        reg.get("nope")
