"""The typed result's one JSON serializer and the published JSON Schema of ``run --json``."""

from __future__ import annotations

import dataclasses
import json
import typing
from pathlib import Path

from llm_handover.pipeline import PipelineResult, RunDocument, run_result_schema

SCHEMA = Path(__file__).resolve().parents[2] / "docs" / "run_result.schema.json"


def test_the_published_schema_is_generated_from_the_types():
    assert json.loads(SCHEMA.read_text()) == json.loads(json.dumps(run_result_schema())), (
        "docs/run_result.schema.json is stale: PYTHONPATH=src python -m llm_handover.pipeline.schema "
        "> docs/run_result.schema.json")


def test_the_result_has_no_untyped_field():
    for f in dataclasses.fields(PipelineResult):
        assert "Any" not in str(f.type) and f.name != "extras", f.name


def test_a_run_document_validates(tmp_path):
    from llm_handover.datasets import make_scene
    from llm_handover.pipeline import PipelineConfig, run_pipeline

    gen = make_scene("knife", instance=0, pose=0, seed=2)
    res = run_pipeline(gen.scene, "hand me the knife, I want to cut", None, PipelineConfig(), run_dir=tmp_path)
    doc = json.loads((tmp_path / "result.json").read_text())
    RunDocument.model_validate(doc)  # extra keys are refused: the schema is the whole contract
    assert doc == json.loads(json.dumps(res.to_json()))
    assert typing.get_type_hints(RunDocument)["grasp"].__name__ == "GraspDoc"
