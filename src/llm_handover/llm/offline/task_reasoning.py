"""Offline solver for ``task_reasoning``: general affordance knowledge (:mod:`.affordance`), optionally
combined with a helper LLM (``offline+smollm2``, ``offline+llamacpp:<gguf>``, ``offline+openai:<model>``).

Helper modes (``ctx.options["helper_mode"]``):

* ``"mc"`` (default) — two multiple-choice questions, scored option by option from the first token's
  log-probabilities: "which part touches the <target>?" and "which part does the hand hold?". Each is
  asked with the options in forward and reversed order and the two distributions are averaged
  (removes the letter-position bias of small models). Then a **consistency check**: the LLM's votes are
  used only if it does not name the same part for touching and holding, and its holding part is not
  the part the knowledge says touches the target (unless the hand operates that part) — the swap small
  models make. A consistent vote is added to the knowledge scores with weight ``1 - confidence``
  (confident knowledge barely moves; unsure knowledge — unknown verbs or parts — follows the LLM).
* ``"answer"`` — the LLM answers the whole task-reasoning query (JSON-schema constrained); its answer
  replaces the knowledge's only when the knowledge is unsure and the answer passes the same check.

``ctx.notes`` records the knowledge's explanation, the LLM's votes and the verdict.
"""

from __future__ import annotations

import logging
import math

from llm_handover.errors import HandoverError
from llm_handover.llm.chat import ChatMessage, ChatRequest, complete_with_retries
from llm_handover.llm.offline.affordance import match_actions, reason
from llm_handover.llm.queries.task_reasoning import TaskReasoningAnswer, TaskReasoningQuery
from llm_handover.llm.query import ModelRetry
from llm_handover.llm.reasoner import OfflineContext, register_offline_solver

log = logging.getLogger(__name__)

#: below this knowledge confidence a consistent full LLM answer replaces the knowledge ("answer" mode)
CONFIDENCE_FOR_LLM = 0.15
LETTERS = "ABCDEFGHIJ"


def _answer(r) -> TaskReasoningAnswer:
    return TaskReasoningAnswer(
        post_handover_task=r.description, object_parts=r.functional, human_grasp_part=r.human, robot_grasp_part=r.robot
    )


@register_offline_solver("task_reasoning")
def solve(query: TaskReasoningQuery, ctx: OfflineContext) -> TaskReasoningAnswer:
    i = query.input
    parts = list(i.parts)
    r = reason(i.object_name, i.task, parts)
    ctx.notes["knowledge"] = {
        "actions": r.actions,
        "conventional": r.conventional,
        "confidence": r.confidence,
        "explanation": r.explanation,
        "structure": r.structure,
    }
    ctx.notes["understood"] = r.understood
    ctx.notes["understanding"] = r.understanding
    if ctx.chat_model is None:
        return _answer(r)
    mode = ctx.options.get("helper_mode", "mc")
    if not r.understood:  # what the knowledge could not read goes to the LLM first
        return _with_llm_answer(query, ctx, r, sent_because=r.understanding)
    if mode == "answer":
        return _with_llm_answer(query, ctx, r)
    return _with_llm_votes(query, ctx, r)


# ------------------------------------------------------------------------------------------------
# multiple-choice votes
def _target_phrase(task: str) -> str:
    m = match_actions(task)
    return "the target of the task" if not m else "what it works on"


def _mc(ctx: OfflineContext, question: str, options: list[str]) -> dict[str, float] | None:
    """Probability per option from the first answer token, averaged over forward and reversed order."""
    total = {o: 0.0 for o in options}
    n_ok = 0
    for order in (options, options[::-1]):
        letters = LETTERS[: len(order)]
        body = question + "\n" + "\n".join(f"{l}. {o}" for l, o in zip(letters, order)) + "\nAnswer with the letter only."
        req = ChatRequest(
            messages=(ChatMessage("user", body),),
            max_tokens=1,
            temperature=0.0,
            timeout_s=float(ctx.options.get("timeout_s", 30.0)),
            top_logprobs=max(5, len(order) + 3),
        )
        ctx.n_model_calls += 1
        try:
            resp = complete_with_retries(ctx.chat_model, req, retries=int(ctx.options.get("retries", 1)))
        except HandoverError as e:  # the knowledge answer stands
            log.warning("helper model failed: %s", e)
            return None
        probs = {o: 0.0 for o in order}
        if resp.top_logprobs:
            for tok, lp in resp.top_logprobs[0].items():
                t = tok.strip().upper().rstrip(".)")
                if len(t) == 1 and t in letters:
                    probs[order[letters.index(t)]] += math.exp(lp)
        else:
            t = resp.text.strip().upper()[:1]
            if t and t in letters:
                probs[order[letters.index(t)]] = 1.0
        z = sum(probs.values())
        if z <= 0:
            continue
        n_ok += 1
        for o in order:
            total[o] += probs[o] / z
    if n_ok == 0:
        return None
    return {o: p / n_ok for o, p in total.items()}


def _with_llm_votes(query: TaskReasoningQuery, ctx: OfflineContext, r) -> TaskReasoningAnswer:
    i = query.input
    parts = list(i.parts)
    lead = f"A person will {i.task} using a {i.object_name}."
    contact = _mc(ctx, f"{lead} Which part of the {i.object_name} touches {_target_phrase(i.task)}?", parts)
    hold = _mc(ctx, f"{lead} Which part of the {i.object_name} does the person's hand hold?", parts)
    if contact is None or hold is None:
        ctx.notes["llm"] = {"verdict": "no usable answer; knowledge only"}
        return _answer(r)
    llm_contact = max(contact, key=contact.get)
    llm_hold = max(hold, key=hold.get)
    problems = []
    if llm_contact == llm_hold:
        problems.append(f"names {llm_hold!r} both as touching and as held")
    operated = r.human == r.primary or r.human in r.functional and r.human not in (r.primary,)
    if llm_hold == r.primary and not (operated and llm_hold == r.human):
        problems.append(f"would hold {llm_hold!r}, the part that touches the target (a human/robot swap)")
    note = {
        "contact": {k: round(v, 3) for k, v in contact.items()},
        "hold": {k: round(v, 3) for k, v in hold.items()},
        "agrees": llm_hold == r.human and llm_contact == r.primary,
    }
    if problems:
        note["verdict"] = "inconsistent, ignored: " + "; ".join(problems)
        ctx.notes["llm"] = note
        return _answer(r)
    w = 1.0 - r.confidence
    r2 = reason(
        i.object_name,
        i.task,
        parts,
        contact_bonus={k: w * v for k, v in contact.items()},
        human_bonus={k: w * v for k, v in hold.items()},
    )
    note["verdict"] = f"consistent, blended with weight {w:.2f}" + (
        "" if (r2.human, r2.robot) == (r.human, r.robot) else f"; changed H/R to {r2.human}/{r2.robot}"
    )
    ctx.notes["llm"] = note
    return _answer(r2)


# ------------------------------------------------------------------------------------------------
# full answers
def _with_llm_answer(query: TaskReasoningQuery, ctx: OfflineContext, r, sent_because: str = "") -> TaskReasoningAnswer:
    llm = _ask_llm(query, ctx)
    if llm is None:
        ctx.notes["llm"] = {"verdict": "no valid answer; knowledge only"}
        if sent_because:
            ctx.notes["llm"]["sent_because"] = sent_because
        return _answer(r)
    problems = []
    if llm.human_grasp_part == r.primary and llm.human_grasp_part != r.human:
        problems.append(f"LLM's human part {llm.human_grasp_part!r} is the part that touches the target")
    if llm.robot_grasp_part == r.human:
        problems.append(f"LLM's robot part {llm.robot_grasp_part!r} is the part the person needs")
    agree = llm.human_grasp_part == r.human and llm.robot_grasp_part == r.robot
    unsure = r.confidence < CONFIDENCE_FOR_LLM or not r.actions or not r.understood
    ctx.notes["llm"] = {
        "human": llm.human_grasp_part,
        "robot": llm.robot_grasp_part,
        "functional": llm.object_parts,
        "agrees": agree,
        "verdict": "agrees" if agree else ("inconsistent, ignored: " + "; ".join(problems) if problems else "disagrees"),
    }
    if sent_because:
        ctx.notes["llm"]["sent_because"] = sent_because
    if not agree and not problems and unsure:
        ctx.notes["llm"]["used"] = True
        ctx.notes["answered_by"] = "llm"
        return llm
    return _answer(r)


def _ask_llm(query: TaskReasoningQuery, ctx: OfflineContext) -> TaskReasoningAnswer | None:
    opts = ctx.options
    messages = [ChatMessage("system", query.system), ChatMessage("user", query.render())]
    for _ in range(int(opts.get("max_reprompts", 1)) + 1):
        req = ChatRequest(
            messages=tuple(messages),
            json_schema=query.json_schema(),
            schema_name=query.kind,
            max_tokens=int(opts.get("max_tokens", 300)),
            timeout_s=float(opts.get("timeout_s", 60.0)),
        )
        ctx.n_model_calls += 1
        try:
            text = complete_with_retries(ctx.chat_model, req, retries=int(opts.get("retries", 1))).text
        except HandoverError as e:  # the knowledge answer stands
            log.warning("helper model failed: %s", e)
            return None
        try:
            return query.parse(text)
        except ModelRetry as e:
            messages += [ChatMessage("assistant", text), ChatMessage("user", f"Your answer was rejected: {e.reason}. Answer again.")]
    return None
