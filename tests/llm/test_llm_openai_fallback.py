"""The openai backend against a minimal OpenAI-compatible HTTP server (stdlib, started here) that does not
support ``response_format`` and fails transiently once: fallback to JSON-in-text, retry over HTTP."""

from __future__ import annotations

import json

import pytest
from fake_openai import FakeOpenAI, completion, send

from llm_handover.llm.chat import OpenAIChatModel, allow_model_requests
from llm_handover.llm.queries.task_reasoning import TaskReasoningQuery
from llm_handover.llm.reasoner import LLMReasoner

ANSWER = ('Here you go: {"post_handover_task": "cut the bread with the blade", "object_parts": ["blade"], '
          '"human_grasp_part": "handle", "robot_grasp_part": "blade"}')


@pytest.fixture
def plain_server(monkeypatch):
    """A server that answers 503 once, then 400 to any request with ``response_format``, then ANSWER."""
    fail_next = [True]

    def behave(h, body):
        if fail_next[0]:
            fail_next[0] = False
            return send(h, 503, json.dumps({"error": {"message": "overloaded"}}).encode())
        if "response_format" in body:
            return send(h, 400, json.dumps({"error": {"message": "response_format json_schema is not supported",
                                                      "type": "invalid_request_error"}}).encode())
        send(h, 200, completion(ANSWER, model=body["model"]))

    with FakeOpenAI() as srv:
        srv.behave = behave
        srv.fail_next = fail_next
        monkeypatch.setenv("OPENAI_BASE_URL", srv.url)
        monkeypatch.setenv("OPENAI_API_KEY", "sk-test-fallbackserver-0001")
        yield srv


def test_fallback_to_json_in_text_and_retry_on_503(plain_server, tmp_path):
    model = OpenAIChatModel("gpt-4o")
    r = LLMReasoner(model, backoff_s=0.01, run_dir=tmp_path)
    q = TaskReasoningQuery(object_name="knife", task="cut bread", parts=["handle", "blade"])
    with allow_model_requests():
        a = r.ask(q)
        b = r.ask(TaskReasoningQuery(object_name="knife", task="slice bread", parts=["handle", "blade"]))
    assert (a.value.human_grasp_part, a.value.robot_grasp_part) == ("handle", "blade")
    bodies = plain_server.bodies
    # 503 -> retried; 400 on response_format -> remembered fallback; later requests go without it
    assert "response_format" in bodies[0] and "response_format" in bodies[1] and "response_format" not in bodies[2]
    assert "response_format" not in bodies[-1] and b.value.robot_grasp_part == "blade"
    assert bodies[0]["temperature"] == 0.0 and bodies[0]["max_tokens"] == q.max_tokens
    assert plain_server.auths[0] == "Bearer sk-test-fallbackserver-0001"  # key from the environment ...
    assert "sk-test-fallbackserver-0001" not in (tmp_path / "transcript.jsonl").read_text()  # ... never written


def test_o1_models_get_no_temperature_and_no_system_message(plain_server):
    plain_server.fail_next[0] = False
    model = OpenAIChatModel("o1-mini", structured="text")
    r = LLMReasoner(model)
    with allow_model_requests():
        r.ask(TaskReasoningQuery(object_name="knife", task="cut bread", parts=["handle", "blade"]))
    body = plain_server.bodies[-1]
    assert "temperature" not in body and "max_completion_tokens" in body
    assert [m["role"] for m in body["messages"]] == ["user"]
