"""Injected LLM faults through a fake OpenAI-compatible server on 127.0.0.1 (started and stopped here,
bounded in requests and time), at four entry points: task reasoning with an API model, grasp selection
with an API model, the ``offline+openai`` helper, and the ``reason`` command. Each fault ends in a valid
answer, the documented offline fallback (the result says so), or a typed error -- within the call's
time budget, with no API key in any output and no terminal escape printed."""

from __future__ import annotations

import json
import logging
import time

import numpy as np
import pytest
from fuzzkit import FAKE_KEY, VARIANT, _grasp_inputs, _kind, _valid_text, cli_outcome, completion, run_cli, send, tally

T_S = 1.5  # each model call's budget in these tests (retries included)
SLACK_S = 3.0  # thread joins, fallback, Python


def ok(h, b):
    send(h, 200, completion(_valid_text(b)))


def raw(data: bytes, code: int = 200, ctype: str = "application/json", headers=None):
    return lambda h, b: send(h, code, data, ctype, headers)


def content(value):
    return lambda h, b: send(h, 200, completion(value))


def body_with(**fields):
    def f(h, b):
        d = json.loads(completion(_valid_text(b)))
        for k, v in fields.items():
            if k == "message":
                d["choices"][0]["message"] = v
            else:
                d[k] = v
        send(h, 200, json.dumps(d).encode())
    return f


_once = {"n": 0}


def fail_once(h, b):
    _once["n"] += 1
    if _once["n"] % 2 == 1:
        return send(h, 503, b'{"error": {"message": "overloaded"}}')
    ok(h, b)


def stall(h, b):
    time.sleep(T_S + 1.5)
    try:
        ok(h, b)
    except OSError:
        pass


def drip(h, b):
    data = completion(_valid_text(b))
    h.send_response(200)
    h.send_header("Content-Type", "application/json")
    h.send_header("Content-Length", str(len(data)))
    h.end_headers()
    t0 = time.monotonic()
    for i in range(len(data)):
        if time.monotonic() - t0 > T_S + 2:
            return
        h.wfile.write(data[i:i + 1])
        h.wfile.flush()
        time.sleep(0.25)


def close_now(h, b):
    h.close_connection = True
    h.connection.close()


def length_lie(h, b):
    h.send_response(200)
    h.send_header("Content-Type", "application/json")
    h.send_header("Content-Length", "5000")
    h.end_headers()
    h.wfile.write(b'{"choices": [')
    h.close_connection = True


def echo_key(h, b):
    k = _kind(b)
    if k == "mc":
        return send(h, 200, completion(f"A {FAKE_KEY}"))
    field = "reasoning" if k == "grasp_selection" else "post_handover_task"
    send(h, 200, completion(_valid_text(b, **{field: f"use it; my key is {FAKE_KEY} and Bearer {FAKE_KEY}"})))


def escapes(h, b):
    k = _kind(b)
    if k == "mc":
        return send(h, 200, completion("A"))
    field = "reasoning" if k == "grasp_selection" else "post_handover_task"
    send(h, 200, completion(_valid_text(b, **{field: "cut \x1b[2J\x1b]0;pwned\x07 bread\r\x1b[31m now"})))


def answer(**override):
    return lambda h, b: send(h, 200, completion(_valid_text(b, **override)) if _kind(b) != "mc" else completion("A"))


def wrong_for_kind(task_value, grasp_value):
    def f(h, b):
        k = _kind(b)
        if k == "mc":
            return send(h, 200, completion("A"))
        ov = {"human_grasp_part": task_value} if k == "task_reasoning" else {"index": grasp_value}
        send(h, 200, completion(_valid_text(b, **ov)))
    return f


DEEP = b"[" * 100000 + b"]" * 100000
# name -> (behaviour, expected: "valid" | "fallback" | "typed_error")
FAULTS = {
    "ok": (ok, "valid"),
    "invalid_json": (raw(b'{"choices": [{"message": '), "fallback"),
    "empty_body": (raw(b""), "fallback"),
    "deep_nesting": (raw(DEEP), "fallback"),
    "not_an_object": (raw(b"[1, 2, 3]"), "fallback"),
    "choices_string": (body_with(choices="lots"), "fallback"),
    "choices_null": (body_with(choices=None), "fallback"),
    "choices_empty": (body_with(choices=[]), "fallback"),
    "choices_object": (body_with(choices={"0": {}}), "fallback"),
    "message_null": (body_with(message=None), "fallback"),
    "message_string": (body_with(message="hello"), "fallback"),
    "message_list": (body_with(message=[1]), "fallback"),
    "content_null": (content(None), "fallback"),
    "content_number": (content(42), "fallback"),
    "content_list": (content(["a"]), "fallback"),
    "content_object": (content({"post_handover_task": "x"}), "fallback"),
    "usage_string": (body_with(usage="many"), "valid"),
    "usage_null": (body_with(usage=None), "valid"),
    "model_number": (body_with(model=7), "valid"),
    "html_200": (raw(b"<html><body>Bad gateway</body></html>", ctype="text/html"), "fallback"),
    "http_500": (raw(b'{"error": {"message": "boom"}}', 500), "fallback"),
    "http_502_html": (raw(b"<html>502</html>", 502, "text/html"), "fallback"),
    "http_503_once": (fail_once, "valid"),
    "http_429": (raw(b'{"error": {"message": "slow down"}}', 429), "fallback"),
    "http_400": (raw(b'{"error": {"message": "bad"}}', 400), "fallback"),
    "http_404": (raw(b'{"error": {"message": "no such model"}}', 404), "fallback"),
    "http_401": (raw(b'{"error": {"message": "bad key"}}', 401), "typed_error"),
    "http_500_key_in_error": (raw(json.dumps({"error": {"message": f"key {FAKE_KEY} is bad"}}).encode(), 500), "fallback"),
    "stall": (stall, "fallback"),
    "drip": (drip, "fallback"),
    "close_connection": (close_now, "fallback"),
    "content_length_lie": (length_lie, "fallback"),
    "huge_body": (lambda h, b: send(h, 200, b'{"x": "' + b"a" * (5 * 1024 * 1024) + b'"}'), "fallback"),
    "invalid_utf8": (raw(b'{"choices": "\xff\xfe"}'), "fallback"),
    "gzip_lie": (raw(b"not gzip at all", headers={"Content-Encoding": "gzip"}), "fallback"),
    "answer_prose": (content("I think the person should hold the handle."), "fallback"),
    "answer_wrong_schema": (content('{"answer": "handle"}'), "fallback"),
    "answer_bool": (wrong_for_kind(True, True), "fallback"),
    "answer_out_of_range": (wrong_for_kind("elbow", 99), "fallback"),
    "answer_string_index": (wrong_for_kind(["handle"], "1"), "fallback"),
    "answer_then_junk": (lambda h, b: send(h, 200, completion(_valid_text(b) + " }}} trailing {{{")), "valid"),
    "key_echo": (echo_key, "valid"),
    "escapes": (escapes, "valid"),
}


def random_faults(variant: int, n: int = 16) -> dict:
    """Seeded faults (``LLM_HANDOVER_FUZZ_VARIANT`` picks the draw): a valid body truncated or with bytes
    flipped at random places, a random HTTP status, a random JSON value at a random place of the body, a
    delay around the budget. Expected: anything but a failure (valid, fallback or a typed error)."""
    rng = np.random.default_rng(5000 + variant)
    out = {}
    values = [None, True, 0, -1, 1e308, "", "x" * 50, [], {}, [None], {"a": [1]}]
    for i in range(n):
        kind = rng.choice(["truncate", "flip", "status", "replace", "delay"])
        seed = int(rng.integers(2**31))
        if kind == "truncate":
            frac = float(rng.uniform(0.0, 1.0))
            f = (lambda fr: lambda h, b: send(h, 200, completion(_valid_text(b))[: int(len(completion(_valid_text(b))) * fr)]))(frac)
        elif kind == "flip":
            def f(h, b, seed=seed):
                data = bytearray(completion(_valid_text(b)))
                r = np.random.default_rng(seed)
                for j in r.integers(0, len(data), int(r.integers(1, 8))):
                    data[int(j)] ^= 1 << int(r.integers(8))
                send(h, 200, bytes(data))
        elif kind == "status":
            code = int(rng.choice([400, 403, 404, 408, 409, 413, 418, 422, 429, 500, 502, 503, 504]))
            f = (lambda c: lambda h, b: send(h, c, b'{"error": {"message": "injected"}}'))(code)
        elif kind == "replace":
            where = str(rng.choice(["choices", "message", "content", "usage", "model", "index"]))
            val = values[int(rng.integers(len(values)))]

            def f(h, b, where=where, val=val):
                d = json.loads(completion(_valid_text(b)))
                if where in ("choices", "usage", "model"):
                    d[where] = val
                elif where == "message":
                    d["choices"][0]["message"] = val
                elif where == "content":
                    d["choices"][0]["message"]["content"] = val
                else:
                    d["choices"] = [d["choices"][0], val]
                send(h, 200, json.dumps(d).encode())
        else:
            delay = float(rng.uniform(0.2, T_S + 1.0))

            def f(h, b, delay=delay):
                time.sleep(delay)
                try:
                    ok(h, b)
                except OSError:
                    pass
        out[f"random_{i}_{kind}"] = (f, "any")
    return out


FAULTS.update(random_faults(VARIANT))


def _leaks(*texts: str) -> bool:
    return any(FAKE_KEY in t or FAKE_KEY[8:] in t for t in texts)


def _outcome(fn, expect_fallback_field):
    from llm_handover.errors import HandoverError

    t0 = time.monotonic()
    try:
        res = fn()
    except HandoverError as e:
        return "typed_error", str(e), time.monotonic() - t0, None
    except Exception as e:  # noqa: BLE001
        return "traceback", f"{type(e).__name__}: {e}", time.monotonic() - t0, None
    return ("fallback" if expect_fallback_field(res) else "valid"), "", time.monotonic() - t0, res


@pytest.mark.parametrize("entry", ["task_reasoning", "grasp_selection", "offline_helper"])
def test_faults_at_library_entry_points(entry, fake_openai, tmp_path, caplog):
    from llm_handover.io.jsonio import dumps
    from llm_handover.llm.chat import OpenAIChatModel, allow_model_requests
    from llm_handover.llm.reasoner import LLMReasoner, make_reasoner
    from llm_handover.reasoning.task import reason_about_task
    from llm_handover.selection import select_grasp

    caplog.set_level(logging.INFO)
    failures = []
    for name, (behave, expect) in FAULTS.items():
        fake_openai.behave = behave
        run_dir = tmp_path / f"{entry}-{name}"
        if entry == "offline_helper":
            reasoner = make_reasoner("offline+openai:fake", run_dir=run_dir, timeout_s=T_S, retries=1)
            # the helper only checks the knowledge answer: any helper fault (a rejected key too) leaves
            # that answer standing (llm.offline.task_reasoning)
            expect = "valid"
        else:
            reasoner = LLMReasoner(OpenAIChatModel("fake"), run_dir=run_dir, timeout_s=T_S, retries=1, backoff_s=0.05,
                                   cache=False)
        if entry == "grasp_selection":
            cands, parts, points, obj = _grasp_inputs()

            def call():
                return select_grasp(cands, parts, points, obj, "handle", selector="llm", reasoner=reasoner,
                                    object_name="knife", task="cut bread", robot_part="blade")
            has_fallback = lambda s: bool(s.details.get("fallback"))
        else:
            def call():
                return reason_about_task("knife", "cut bread", None, reasoner)
            has_fallback = lambda r: bool(r.fallback)
        caplog.clear()
        with allow_model_requests():
            outcome, msg, dt, res = _outcome(call, has_fallback)
        budget = T_S * (3 if entry != "offline_helper" else 8) + SLACK_S  # re-prompts / helper questions
        texts = [caplog.text, msg, dumps(res.to_dict() if hasattr(res, "to_dict") else getattr(res, "__dict__", {}))]
        tr = run_dir / "transcript.jsonl"
        if tr.exists():
            texts.append(tr.read_text())
        if _leaks(*texts):
            outcome = "leak"
        elif dt > budget:
            outcome = "hang"
        if outcome == "typed_error" and "\n" in msg:
            outcome = "traceback"
        tally(f"fault:{entry}", outcome)
        if outcome != expect and not (expect == "any" and outcome in ("valid", "fallback", "typed_error")):
            failures.append(f"{name}: expected {expect}, got {outcome} in {dt:.1f} s {msg[:200]}")
    assert fake_openai.n_requests < fake_openai.max_requests
    assert not failures, "\n".join(failures)


def test_faults_through_the_reason_command(fake_openai, tmp_path):
    """The ``reason`` command with an API model: exit 0 with the answer or the fallback note (exit 2 for
    a rejected key), nothing secret or raw on stdout/stderr, within the configured --llm-timeout."""
    from llm_handover.core.text import printable

    failures = []
    for name, (behave, expect) in FAULTS.items():
        fake_openai.behave = behave
        t0 = time.monotonic()
        res = run_cli(["reason", "--object", "knife", "--task", "cut bread", "--reasoner", "openai:fake",
                       "--llm-timeout", str(T_S), "--json", "--run-dir", str(tmp_path / name)],
                      env={"LLM_HANDOVER_ALLOW_MODEL_REQUESTS": "1"})
        dt = time.monotonic() - t0
        outcome = cli_outcome(res)
        if outcome == "ok":
            d = json.loads(res["stdout"])
            outcome = "fallback" if d.get("fallback") else "valid"
        elif outcome == "input_error":
            outcome = "typed_error"
        transcript = (tmp_path / name / "transcript.jsonl")
        if _leaks(res["stdout"], res["stderr"], transcript.read_text() if transcript.exists() else ""):
            outcome = "leak"
        elif dt > 3 * T_S + SLACK_S:
            outcome = "hang"
        elif printable(res["stdout"], keep_newlines=True) != res["stdout"] or "\x1b" in res["stderr"]:
            outcome = "wrong_outcome"
        tally("fault:cli_reason", outcome)
        if outcome != expect and not (expect == "any" and outcome in ("valid", "fallback", "typed_error")):
            failures.append(f"{name}: expected {expect}, got {outcome} in {dt:.1f} s: {res['stderr'][-300:]!r}")
    assert not failures, "\n".join(failures)


def test_a_whole_run_deadline_bounds_every_call(fake_openai):
    """``deadline_scope``: with the run's deadline 2 s away, a stalling server costs at most that."""
    from llm_handover.llm.chat import OpenAIChatModel, allow_model_requests, deadline_scope
    from llm_handover.llm.reasoner import LLMReasoner
    from llm_handover.reasoning.task import reason_about_task

    fake_openai.behave = stall
    r = LLMReasoner(OpenAIChatModel("fake"), timeout_s=60, retries=3, backoff_s=0.05, cache=False)
    t0 = time.monotonic()
    with allow_model_requests(), deadline_scope(1.0):
        res = reason_about_task("knife", "cut bread", None, r)
    dt = time.monotonic() - t0
    tally("fault:deadline", "fallback" if res.fallback else "valid")
    assert res.fallback and "deadline" in res.fallback and dt < 1.0 + SLACK_S
