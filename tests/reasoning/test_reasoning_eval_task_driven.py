"""``eval reasoning``: the task-driven and control columns, and the same evaluation through an
OpenAI-compatible backend (a local fake server on 127.0.0.1, stdlib only)."""

from __future__ import annotations

import json
import re

import pytest
from fake_openai import FakeOpenAI, completion, send

from llm_handover.evaluation.reasoning import TASK_GROUPS, load_pairs, run_benchmark, to_markdown
from llm_handover.llm.chat import allow_model_requests


def test_task_pairs_load_with_their_labels():
    pairs = load_pairs()
    task = [p for p in pairs if p.suite in TASK_GROUPS]
    assert len(task) >= 60 and len({p.id for p in pairs}) == len(pairs)
    blind = [p for p in task if p.split == "taskblind"]
    assert len(blind) >= 30 and all(p.task_driven is not None for p in task)
    assert {p.suite for p in blind} == set(TASK_GROUPS)


def test_task_driven_and_control_columns_offline():
    res = run_benchmark(["offline"], runs=1, splits=["paper"])
    g = res["backends"]["offline"]["groups"]
    # the paper's unconventional pairs are exactly the ones whose answer differs from the object's default
    assert g["unconventional"]["n_task_driven"] == 4 and g["conventional easy"]["n_task_driven"] == 0
    assert g["unconventional"]["task_driven"] == 100.0 and g["unconventional"]["control"] == 0.0
    assert g["conventional easy"]["control"] == 100.0
    md = to_markdown(res)
    assert "| task-driven % | control % |" in md and "100 (4)" in md


def _task_blind(h, body):
    """Answers a structured query with the second listed part for the robot, whatever the task; anything else "A"."""
    schema = (body.get("response_format") or {}).get("json_schema", {}).get("schema")
    if schema:
        parts = schema["properties"]["human_grasp_part"]["enum"]
        content = json.dumps({"post_handover_task": f"use the {parts[1]}", "object_parts": [parts[1]],
                              "human_grasp_part": parts[0], "robot_grasp_part": parts[1]})
    else:
        content = "A"
    send(h, 200, completion(content, model=body["model"]))


@pytest.fixture
def fake_openai(monkeypatch):
    with FakeOpenAI() as srv:
        srv.behave = _task_blind
        monkeypatch.setenv("OPENAI_BASE_URL", srv.url)
        monkeypatch.setenv("OPENAI_API_KEY", "sk-test-taskdriven-0001")
        yield srv


def test_the_same_evaluation_runs_through_an_openai_compatible_backend(fake_openai, tmp_path):
    names = ["openai:fake-model", "offline+openai:fake-model"]
    with allow_model_requests():
        res = run_benchmark(names, runs=1, out=tmp_path, splits=["taskdev"], suites=["task: verbs", "task: instrument part"])
    key = "task-reading dev batch (looked at while building)"
    for n in names:
        g = res["backends"][n]["groups"][key]
        assert g["n_pairs"] == 14 and {"task_driven", "control", "both", "not_understood"} <= set(g)
    llm = res["backends"]["openai:fake-model"]["groups"][key]
    hyb = res["backends"]["offline+openai:fake-model"]["groups"][key]
    assert hyb["task_driven"] > llm["task_driven"]  # the task-blind fake loses where the task changes the answer
    # the hybrid sent the tasks the knowledge did not understand to the LLM as full queries
    full = [b for b in fake_openai.bodies if b.get("response_format")]
    assert any(re.search(r"frobnicate", json.dumps(b)) for b in full)
    assert "sk-test-taskdriven-0001" not in "".join(p.read_text() for p in tmp_path.rglob("*.jsonl"))
