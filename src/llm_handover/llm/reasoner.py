"""Reasoners answer typed :class:`~llm_handover.llm.query.Query` objects.

* :class:`LLMReasoner` wraps a :class:`~llm_handover.llm.chat.ChatModel`: renders the prompt, calls the
  model with a timeout and retries with backoff on transient errors, parses and validates the answer,
  re-prompts with the reason when the answer fails (bounded), caches by model + prompt hash and writes
  every call to ``<run_dir>/transcript.jsonl`` (secrets redacted).
* :class:`OfflineReasoner` answers each kind with a registered offline solver (no model, no network):
  ``llm_handover/llm/offline/<kind>.py`` defines ``@register_offline_solver("<kind>") def solve(query, ctx)``.
* :func:`make_reasoner` builds one by name: ``offline`` (default), ``openai:<model>``,
  ``llamacpp[:<path.gguf>]`` / ``smollm2``, ``replay:<transcript.jsonl>``, ``offline+smollm2`` /
  ``offline+llamacpp[:path]`` / ``offline+openai:<model>`` (knowledge + LLM consistency check).
"""

from __future__ import annotations

import importlib
import json
import logging
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, Protocol, TypeVar, runtime_checkable

from pydantic import BaseModel

from llm_handover.core.registry import Registry
from llm_handover.errors import (
    BackendUnavailableError,
    LLMAnswerError,
    ModelRequestsBlockedError,
    ReasoningError,
    UnknownNameError,
)
from llm_handover.llm.chat import (
    DEFAULT_LLM_TIMEOUT_S,
    ENV_LLM_TIMEOUT,
    ChatMessage,
    ChatModel,
    ChatRequest,
    check_seconds,
    complete_with_retries,
    env_seconds,
    make_chat_model,
    redact,
    redact_obj,
    sha256_text,
)
from llm_handover.llm.query import ModelRetry, Query

log = logging.getLogger(__name__)

AnsT = TypeVar("AnsT", bound=BaseModel)

TRANSCRIPT_NAME = "transcript.jsonl"


@dataclass(frozen=True)
class Answer(Generic[AnsT]):
    """A validated typed answer plus how it was obtained."""

    value: AnsT
    kind: str
    backend: str
    attempts: int = 1
    cached: bool = False
    latency_s: float = 0.0
    prompt_hash: str = ""
    request_hash: str = ""
    raw_texts: tuple[str, ...] = ()
    meta: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class Reasoner(Protocol):
    name: str
    n_calls: int

    def ask(self, query: Query) -> Answer: ...


# ------------------------------------------------------------------------------------------------
class _TranscriptMixin:
    """Counting and JSONL transcript writing shared by the reasoners."""

    name: str

    def _init_transcript(self, run_dir: str | os.PathLike | None) -> None:
        self.n_calls = 0
        self._tlock = threading.Lock()
        self.run_dir: Path | None = None
        self.set_run_dir(run_dir)

    def set_run_dir(self, run_dir: str | os.PathLike | None) -> None:
        self.run_dir = Path(run_dir) if run_dir is not None else None
        if self.run_dir is not None:
            self.run_dir.mkdir(parents=True, exist_ok=True)

    @property
    def transcript_path(self) -> Path | None:
        return self.run_dir / TRANSCRIPT_NAME if self.run_dir is not None else None

    def _record(self, rec: dict[str, Any]) -> None:
        path = self.transcript_path
        if path is None:
            return
        rec = {"ts": round(time.time(), 3), "reasoner": self.name, **rec}
        line = redact(json.dumps(redact_obj(rec), ensure_ascii=False))
        with self._tlock, open(path, "a", encoding="utf-8") as f:
            f.write(line + "\n")


# ------------------------------------------------------------------------------------------------
class LLMReasoner(_TranscriptMixin):
    """Asks a chat model; see the module docstring."""

    def __init__(
        self,
        chat_model: ChatModel,
        run_dir: str | os.PathLike | None = None,
        max_reprompts: int = 2,
        retries: int = 2,
        backoff_s: float = 0.5,
        timeout_s: float | None = None,
        max_tokens: int | None = None,
        temperature: float = 0.0,
        cache: bool = True,
        cache_dir: str | os.PathLike | None = None,
        structured: bool = True,
        seed: int = 0,
    ):
        self.chat_model = chat_model
        self.name = chat_model.name
        self.max_reprompts = int(max_reprompts)
        self.retries = int(retries)
        self.backoff_s = float(backoff_s)
        # one model call's whole budget, retries included: the argument, else LLM_HANDOVER_LLM_TIMEOUT_S, else 60 s
        self.timeout_s = float(check_seconds(timeout_s, "timeout_s")
                               or env_seconds(ENV_LLM_TIMEOUT, DEFAULT_LLM_TIMEOUT_S))
        self.max_tokens = max_tokens
        self.temperature = float(temperature)
        self.structured = bool(structured)
        self.seed = int(seed)
        self.use_cache = bool(cache)
        self._cache: dict[str, str] = {}
        self.cache_dir = Path(cache_dir) if cache_dir else None
        self._init_transcript(run_dir)

    # -- cache -----------------------------------------------------------------------------------
    def _cache_key(self, request: ChatRequest) -> str:
        return sha256_text(self.chat_model.name + "\n" + request.key())

    def _cache_get(self, key: str) -> str | None:
        if not self.use_cache:
            return None
        if key in self._cache:
            return self._cache[key]
        if self.cache_dir is not None:
            p = self.cache_dir / f"{key}.json"
            if p.is_file():
                text = json.loads(p.read_text(encoding="utf-8"))["text"]
                self._cache[key] = text
                return text
        return None

    def _cache_put(self, key: str, text: str) -> None:
        if not self.use_cache:
            return
        self._cache[key] = text
        if self.cache_dir is not None:
            self.cache_dir.mkdir(parents=True, exist_ok=True)
            (self.cache_dir / f"{key}.json").write_text(json.dumps({"text": redact(text)}), encoding="utf-8")

    # -- asking ----------------------------------------------------------------------------------
    def _request(self, query: Query, messages: list[ChatMessage]) -> ChatRequest:
        return ChatRequest(
            messages=tuple(messages),
            json_schema=query.json_schema() if self.structured else None,
            schema_name=query.kind,
            max_tokens=self.max_tokens or query.max_tokens,
            temperature=self.temperature,
            timeout_s=self.timeout_s,
            seed=self.seed,
        )

    def ask(self, query: Query) -> Answer:
        t0 = time.perf_counter()
        messages = [ChatMessage("system", query.system), ChatMessage("user", query.render())]
        raw: list[str] = []
        first_hash = ""
        first_ckey = ""
        for attempt in range(1, self.max_reprompts + 2):
            request = self._request(query, messages)
            rhash = request.key()
            first_hash = first_hash or rhash
            ckey = self._cache_key(request)
            first_ckey = first_ckey or ckey
            cached_text = self._cache_get(ckey) if attempt == 1 else None
            t_call = time.perf_counter()
            error = None
            if cached_text is not None:
                text = cached_text
            else:
                self.n_calls += 1
                try:
                    # the model's text is untrusted: a secret it echoes never reaches an answer or a result
                    text = redact(complete_with_retries(self.chat_model, request, self.retries, self.backoff_s).text)
                except Exception as e:
                    self._record(self._rec(query, request, attempt, None, time.perf_counter() - t_call, False, str(e)))
                    raise
            raw.append(text)
            try:
                value = query.parse(text)
            except ModelRetry as e:
                error = e.reason
            self._record(self._rec(query, request, attempt, text, time.perf_counter() - t_call, cached_text is not None, error))
            if error is None:
                if cached_text is None:  # the validated answer to the original question
                    self._cache_put(first_ckey, text)
                return Answer(
                    value=value,
                    kind=query.kind,
                    backend=self.name,
                    attempts=attempt,
                    cached=cached_text is not None,
                    latency_s=time.perf_counter() - t0,
                    prompt_hash=query.prompt_hash(),
                    request_hash=first_hash,
                    raw_texts=tuple(raw),
                )
            log.info("%s: %s answer rejected (attempt %d): %s", self.name, query.kind, attempt, redact(str(error)))
            messages = messages + [
                ChatMessage("assistant", text),
                ChatMessage(
                    "user",
                    f"Your answer was rejected: {error}. Answer again with one JSON object that follows the "
                    "Output Structure exactly.",
                ),
            ]
        raise LLMAnswerError(
            f"{self.name}: no valid {query.kind} answer after {len(raw)} attempts; last problem: {error}",
            raw_answers=raw,
        )

    def _rec(self, query, request, attempt, text, latency, cached, error) -> dict[str, Any]:
        return {
            "kind": query.kind,
            "backend": self.chat_model.name,
            "prompt_hash": query.prompt_hash(),
            "request_hash": request.key(),
            "attempt": attempt,
            "messages": [m.to_dict() for m in request.messages],
            "json_schema": request.json_schema is not None,
            "text": text,
            "latency_s": round(latency, 4),
            "cached": cached,
            "error": error,
        }


# ------------------------------------------------------------------------------------------------
# offline solvers
@dataclass
class OfflineContext:
    """What an offline solver may use besides the query: an optional helper chat model (for
    knowledge + LLM consistency designs) and free-form options."""

    chat_model: ChatModel | None = None
    options: dict[str, Any] = field(default_factory=dict)
    #: filled by a solver: anything worth recording (e.g. the LLM's vote, the consistency verdict)
    notes: dict[str, Any] = field(default_factory=dict)
    n_model_calls: int = 0


Solver = Callable[[Query, OfflineContext], BaseModel]
_SOLVERS: dict[str, Solver] = {}


def register_offline_solver(kind: str) -> Callable[[Solver], Solver]:
    """Decorator: ``@register_offline_solver("grasp_selection") def solve(query, ctx) -> Answer model``."""

    def deco(fn: Solver) -> Solver:
        _SOLVERS[kind] = fn
        return fn

    return deco


def get_offline_solver(kind: str) -> Solver:
    if kind not in _SOLVERS:
        try:
            importlib.import_module(f"llm_handover.llm.offline.{kind}")
        except ModuleNotFoundError as e:
            if e.name != f"llm_handover.llm.offline.{kind}":
                raise
    if kind not in _SOLVERS:
        raise BackendUnavailableError(
            f"the offline reasoner has no solver for query kind {kind!r} (known: {', '.join(sorted(_SOLVERS)) or 'none'}); "
            "use an LLM reasoner (--reasoner openai:<model> or llamacpp)"
        )
    return _SOLVERS[kind]


class OfflineReasoner(_TranscriptMixin):
    """Answers with registered offline solvers (general knowledge; no model, no network).

    With ``chat_model`` set (``offline+smollm2``), solvers that support it also consult that model and
    check it against their knowledge; ``n_calls`` then counts the model calls.
    """

    def __init__(self, run_dir: str | os.PathLike | None = None, chat_model: ChatModel | None = None, **options: Any):
        self.chat_model = chat_model
        self.options = options
        self.name = "offline" if chat_model is None else f"offline+{chat_model.name}"
        self._init_transcript(run_dir)

    def ask(self, query: Query) -> Answer:
        t0 = time.perf_counter()
        solver = get_offline_solver(query.kind)
        ctx = OfflineContext(chat_model=self.chat_model, options=dict(self.options))
        value = solver(query, ctx)
        try:
            value = query.validate(value)
        except ModelRetry as e:
            raise LLMAnswerError(f"offline solver for {query.kind} returned an invalid answer: {e.reason}") from None
        self.n_calls += ctx.n_model_calls
        latency = time.perf_counter() - t0
        self._record(
            {
                "kind": query.kind,
                "backend": self.name,
                "prompt_hash": query.prompt_hash(),
                "request_hash": query.cache_key(),
                "attempt": 1,
                "input": query.input.model_dump(mode="json"),
                "text": value.model_dump_json(),
                "latency_s": round(latency, 4),
                "cached": False,
                "error": None,
                "notes": ctx.notes,
            }
        )
        return Answer(
            value=value,
            kind=query.kind,
            backend=self.name,
            latency_s=latency,
            prompt_hash=query.prompt_hash(),
            request_hash=query.cache_key(),
            raw_texts=(value.model_dump_json(),),
            meta=dict(ctx.notes),
        )


# ------------------------------------------------------------------------------------------------
def ask_with_fallback(reasoner: Reasoner, query: Query, fallback: bool = True) -> tuple[Answer, str | None]:
    """``reasoner.ask(query)``; when a model-backed reasoner fails (timeout, the run's deadline, a server
    error after its retries, a malformed response, no valid answer after the re-prompts), the embedded
    offline reasoner answers instead -- the documented fallback of task reasoning and grasp selection.
    Returns the answer and a note saying that it is a fallback and why (None when it is not).

    Not a fallback: requests blocked on purpose (tests), and an offline reasoner's own errors."""
    try:
        return reasoner.ask(query), None
    except ModelRequestsBlockedError:
        raise
    except ReasoningError as e:
        if not fallback or (isinstance(reasoner, OfflineReasoner) and reasoner.chat_model is None):
            raise
        why = " ".join(redact(str(e)).split())[:240]
        note = f"offline fallback: {getattr(reasoner, 'name', 'the reasoner')} failed on {query.kind} ({why})"
        log.warning("%s", note)
        ans = OfflineReasoner().ask(query)
        if hasattr(reasoner, "_record"):
            reasoner._record({"kind": query.kind, "backend": "offline", "fallback": note,
                              "text": ans.raw_texts[0] if ans.raw_texts else None, "error": None})
        return Answer(value=ans.value, kind=ans.kind, backend=f"offline (fallback from {reasoner.name})",
                      attempts=ans.attempts, latency_s=ans.latency_s, prompt_hash=ans.prompt_hash,
                      request_hash=ans.request_hash, raw_texts=ans.raw_texts,
                      meta={**ans.meta, "fallback": note}), note


# ------------------------------------------------------------------------------------------------
REASONER_NAMES = (
    "offline",
    "openai:<model>",
    "llamacpp",
    "llamacpp:<path.gguf>",
    "smollm2",
    "replay:<transcript.jsonl>",
    "offline+smollm2",
    "offline+llamacpp:<path.gguf>",
    "offline+openai:<model>",
)

DEFAULT_REASONER = "offline"

_LLM_OPTS = ("max_reprompts", "retries", "backoff_s", "timeout_s", "max_tokens", "temperature", "cache", "cache_dir", "structured", "seed")


#: reasoner family (the name before ":" / "+") -> factory(name, run_dir, opts) -> Reasoner
REASONERS: Registry[Callable[..., Reasoner]] = Registry("reasoner")


@REASONERS.register("offline")
def _offline(name: str, run_dir: Any, opts: dict[str, Any]) -> Reasoner:
    if name == "offline":
        return OfflineReasoner(run_dir=run_dir, **{k: v for k, v in opts.items() if k not in _LLM_OPTS})
    if not name.startswith("offline+") or not name[len("offline+"):].startswith(("openai:", "llamacpp", "smollm2")):
        raise UnknownNameError("reasoner", name, REASONER_NAMES)
    chat_opts = {k: v for k, v in opts.items() if k in ("n_ctx", "n_threads", "strict")}
    return OfflineReasoner(run_dir=run_dir, chat_model=make_chat_model(name[len("offline+"):], **chat_opts), **opts)


def _chat_reasoner(name: str, run_dir: Any, opts: dict[str, Any]) -> Reasoner:
    llm_opts = {k: v for k, v in opts.items() if k in _LLM_OPTS}
    chat_opts = {k: v for k, v in opts.items() if k in ("n_ctx", "n_threads", "strict")}
    if name.split(":", 1)[0] == "replay":
        llm_opts.setdefault("cache", False)
        llm_opts.setdefault("retries", 0)
    return LLMReasoner(make_chat_model(name, **chat_opts), run_dir=run_dir, **llm_opts)


for _family in ("openai", "llamacpp", "smollm2", "replay"):
    REASONERS.register(_family, _chat_reasoner)


def make_reasoner(name: str | None = None, run_dir: str | os.PathLike | None = None, **opts: Any) -> Reasoner:
    """Build a reasoner by name (``None`` → the embedded offline default); an unknown name raises
    :class:`UnknownNameError` listing :data:`REASONER_NAMES`."""
    name = (name or DEFAULT_REASONER).strip()
    family = name.split(":", 1)[0].split("+", 1)[0]
    if family not in REASONERS:
        raise UnknownNameError("reasoner", name, REASONER_NAMES)
    return REASONERS.get(family)(name, run_dir, opts)
