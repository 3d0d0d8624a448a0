"""``llm-handover eval reasoning --out DIR [--reasoner a,b] [--runs N]`` — the Task Reasoning benchmark.

Cases: the paper's 16 object-task pairs plus the project's own pairs (new phrasings, unconventional
uses, objects outside the 12 classes), with hand-labelled ground truth in
``llm_handover/reasoning/benchmark_pairs.json``, and the task-reading pairs of
``llm_handover/reasoning/reasoning_pairs_task.json`` (a part named as the instrument, the object as the
target, part conditions, verbs, other languages, unknown part names, explanations); both files are read
only here, never by a reasoner.

Metrics per group, as in the paper's table (percent of runs):

* **H** — the predicted human grasp part is one of the pair's acceptable human parts.
* **R** — the predicted robot grasp part is one of the pair's acceptable robot parts.
* **T** — the post-handover task description is correct: (a) the first predicted functional part is a
  ground-truth functional part (the part that touches the environment), (b) the description names that
  part and (c) it names the task (a content word of the task text, matched by its first five letters).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import re
import statistics
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from llm_handover import __version__
from llm_handover.core.progress import progress as progress_bar
from llm_handover.errors import ConfigError, HandoverError

log = logging.getLogger(__name__)

KIND = "reasoning"
HELP = "Task Reasoning benchmark: T/H/R per group and reasoner backend, with latency"
NEEDS_DATA = False

#: reporting groups: the paper's three, the project's three, and the aggregates the targets refer to
PAPER_GROUPS = ("conventional easy", "conventional complex", "unconventional")
OWN_GROUPS = ("rephrased", "unconventional (new)", "outside classes")
AGGREGATES = {
    "ALL conventional (12 classes)": ("conventional easy", "conventional complex", "rephrased"),
    "ALL unconventional (12 classes)": ("unconventional", "unconventional (new)"),
    "ALL outside the 12 classes": ("outside classes",),
}
SPLIT_GROUPS = {
    "heldout": "held-out batch 1 (any group; 2 general fixes after its first scoring)",
    "heldout2": "held-out batch 2 (any group; blind)",
    "heldout3": "held-out batch 3 (any group; blind)",
    "taskdev": "task-reading dev batch (looked at while building)",
    "taskblind": "task-reading blind batch (scored once)",
    "taskblind2": "task-reading blind batch 2 (written after the last change; scored once)",
}
TASK_GROUPS = tuple(
    f"task: {c}"
    for c in ("instrument part", "object as target", "part condition", "verbs", "other languages", "unknown parts", "explanation")
)
NEUTRAL_TASK = "ok"
PAIR_FILES = ("benchmark_pairs.json", "reasoning_pairs_task.json")
TASK_AGGREGATE = "ALL task-reading pairs (new)"
TARGETS = {  # done-criteria for the offline default (H and R)
    "ALL conventional (12 classes)": 95.0,
    "ALL unconventional (12 classes)": 80.0,
    "ALL outside the 12 classes": 85.0,
}


@dataclass(frozen=True)
class Pair:
    id: str
    object: str
    task: str
    parts: tuple[str, ...] | None
    suite: str
    split: str
    human: tuple[str, ...]
    robot: tuple[str, ...]
    functional: tuple[str, ...]
    note: str = ""
    task_driven: bool | None = None  # hand label; None: derived from the control run
    expect_understood: bool | None = None


def load_pairs(path: str | os.PathLike | None = None) -> list[Pair]:
    """The benchmark pairs (both package-data files unless ``path`` is given)."""
    if path is None:
        texts = [resources.files("llm_handover.reasoning").joinpath(f).read_text(encoding="utf-8") for f in PAIR_FILES]
    else:
        texts = [Path(path).read_text(encoding="utf-8")]
    raw = [p for t in texts for p in json.loads(t)["pairs"]]
    out = []
    for p in raw:
        out.append(
            Pair(
                id=p["id"],
                object=p["object"],
                task=p["task"],
                parts=tuple(p["parts"]) if p.get("parts") else None,
                suite=p["suite"],
                split=p["split"],
                human=tuple(p["human"]),
                robot=tuple(p["robot"]),
                functional=tuple(p["functional"]),
                note=p.get("note", ""),
                task_driven=p.get("task_driven"),
                expect_understood=p.get("expect_understood"),
            )
        )
    ids = [p.id for p in out]
    if len(set(ids)) != len(ids):
        raise ConfigError(f"benchmark pair ids are not unique: {sorted({i for i in ids if ids.count(i) > 1})}")
    return out


_STOP = {"the", "a", "an", "my", "some", "this", "these", "that", "into", "onto", "with", "from", "before", "after",
         "your", "their", "of", "on", "in", "to", "and", "for", "it", "its", "back", "down", "off", "out", "open"}


def _mentions(text: str, phrase: str) -> bool:
    return re.search(rf"\b{re.escape(phrase.lower())}\b", text.lower()) is not None


def task_description_correct(description: str, functional_pred: list[str], pair: Pair) -> bool:
    """The T rule (module docstring)."""
    if not functional_pred or functional_pred[0] not in pair.functional:
        return False
    if not _mentions(description, functional_pred[0]):
        return False
    words = [w for w in re.findall(r"[a-z]+", pair.task.lower()) if len(w) >= 4 and w not in _STOP]
    if not words:
        words = [w for w in re.findall(r"[a-z]+", pair.task.lower()) if w not in _STOP]
    desc = description.lower()
    return any(w[:5] in desc for w in words)


def _pct(xs: list[bool]) -> float:
    return 100.0 * sum(xs) / len(xs) if xs else float("nan")


def run_benchmark(
    reasoner_names: list[str],
    runs: int = 10,
    out: str | os.PathLike | None = None,
    suites: list[str] | None = None,
    splits: list[str] | None = None,
    temperature: float | None = None,
    max_pairs: int | None = None,
) -> dict[str, Any]:
    """Run every pair ``runs`` times with each reasoner; return the results document."""
    from llm_handover.llm.reasoner import make_reasoner
    from llm_handover.reasoning.task import reason_about_task

    pairs = load_pairs()
    if suites:
        pairs = [p for p in pairs if p.suite in suites]
    if splits:
        pairs = [p for p in pairs if p.split in splits]
    if max_pairs:
        pairs = pairs[:max_pairs]
    if not pairs:
        raise ConfigError(f"no benchmark pairs left after filtering (suites={suites}, splits={splits})")
    reference = _default_answers(pairs)
    load_before = os.getloadavg()
    results: dict[str, Any] = {
        "kind": KIND,
        "version": __version__,
        "runs": runs,
        "n_pairs": len(pairs),
        "load_avg_before": [round(x, 2) for x in load_before],
        "t_rule": __doc__.split("* **T**")[1].strip().split("\n\n")[0].replace("\n  ", " ") if "* **T**" in (__doc__ or "") else "",
        "backends": {},
    }
    for name in reasoner_names:
        run_dir = Path(out) / "transcripts" / re.sub(r"[^A-Za-z0-9_.+-]", "_", name) if out else None
        opts: dict[str, Any] = {"cache": False}
        if temperature is not None:
            opts["temperature"] = temperature
        reasoner = make_reasoner(name, run_dir=run_dir, **opts)
        records = []
        control: dict[str, bool] = {}
        t_start = time.perf_counter()
        for p in progress_bar(pairs, total=len(pairs), desc=f"eval reasoning {name}", unit="pair"):
            for k in range(runs):
                if hasattr(reasoner, "seed"):
                    reasoner.seed = k
                t0 = time.perf_counter()
                try:
                    tr = reason_about_task(p.object, p.task, list(p.parts) if p.parts else None, reasoner)
                    err = None
                except HandoverError as e:
                    tr, err = None, f"{type(e).__name__}: {e}"
                wall = time.perf_counter() - t0
                if tr is None:
                    records.append({"id": p.id, "run": k, "error": err, "H": False, "R": False, "T": False, "latency_s": wall})
                    continue
                records.append(
                    {
                        "id": p.id,
                        "run": k,
                        "H": tr.human_grasp_part in p.human,
                        "R": tr.robot_grasp_part in p.robot,
                        "T": task_description_correct(tr.post_handover_task, list(tr.object_parts), p),
                        "human": tr.human_grasp_part,
                        "robot": tr.robot_grasp_part,
                        "functional": list(tr.object_parts),
                        "description": tr.post_handover_task,
                        "parts": list(tr.parts),
                        "latency_s": wall,
                        "attempts": tr.attempts,
                        "n_calls": tr.n_calls,
                        "understood": tr.understood,
                        "understanding": tr.understanding,
                    }
                )
            try:  # control: the same object and parts with the neutral task
                ctl = reason_about_task(p.object, NEUTRAL_TASK, list(p.parts) if p.parts else None, reasoner)
                control[p.id] = ctl.human_grasp_part in p.human and ctl.robot_grasp_part in p.robot
            except HandoverError:
                control[p.id] = False
        td = {p.id: (p.task_driven if p.task_driven is not None else not reference[p.id]) for p in pairs}
        results["backends"][name] = _summarise(name, pairs, records, time.perf_counter() - t_start, control, td)
    results["load_avg_after"] = [round(x, 2) for x in os.getloadavg()]
    return results


def _default_answers(pairs: list[Pair]) -> dict[str, bool]:
    """Per pair: is the object's default (the offline reasoner's answer to the neutral task) acceptable?"""
    from llm_handover.reasoning.task import reason_about_task

    out = {}
    for p in pairs:
        if p.task_driven is not None:
            out[p.id] = not p.task_driven
            continue
        d = reason_about_task(p.object, NEUTRAL_TASK, list(p.parts) if p.parts else None, "offline")
        out[p.id] = d.human_grasp_part in p.human and d.robot_grasp_part in p.robot
    return out


def _summarise(
    name: str,
    pairs: list[Pair],
    records: list[dict],
    total_s: float,
    control: dict[str, bool] | None = None,
    task_driven: dict[str, bool] | None = None,
) -> dict[str, Any]:
    by_id = {p.id: p for p in pairs}
    control = control or {}
    task_driven = task_driven or {}
    groups: dict[str, list[dict]] = {}
    for r in records:
        p = by_id[r["id"]]
        groups.setdefault(p.suite, []).append(r)
        for agg, members in AGGREGATES.items():
            if p.suite in members:
                groups.setdefault(agg, []).append(r)
        if p.split in SPLIT_GROUPS:
            groups.setdefault(SPLIT_GROUPS[p.split], []).append(r)
        if p.suite in TASK_GROUPS:
            groups.setdefault(TASK_AGGREGATE, []).append(r)
    table = {}
    for g, rs in groups.items():
        lat = [r["latency_s"] for r in rs]
        ids = sorted({r["id"] for r in rs})
        td_runs = [r for r in rs if task_driven.get(r["id"])]
        table[g] = {
            "n_pairs": len(ids),
            "n_runs": len(rs),
            "T": round(_pct([r["T"] for r in rs]), 1),
            "H": round(_pct([r["H"] for r in rs]), 1),
            "R": round(_pct([r["R"] for r in rs]), 1),
            "both": round(_pct([r["H"] and r["R"] for r in rs]), 1),
            "n_task_driven": len({r["id"] for r in td_runs}),
            "task_driven": round(_pct([r["H"] and r["R"] for r in td_runs]), 1),
            "control": round(_pct([control[i] for i in ids if i in control]), 1),
            "not_understood": round(_pct([r.get("understood") is False for r in rs]), 1),
            "latency_median_s": round(statistics.median(lat), 4),
            "latency_p90_s": round(sorted(lat)[int(0.9 * (len(lat) - 1))], 4),
        }
    failures = []
    for p in pairs:
        rs = [r for r in records if r["id"] == p.id]
        bad = [r for r in rs if not (r["H"] and r["R"] and r["T"])]
        if bad:
            r = bad[0]
            failures.append(
                {
                    "id": p.id,
                    "object": p.object,
                    "task": p.task,
                    "suite": p.suite,
                    "split": p.split,
                    "failed_runs": len(bad),
                    "runs": len(rs),
                    "predicted": {k: r.get(k) for k in ("human", "robot", "functional", "error")},
                    "expected": {"human": list(p.human), "robot": list(p.robot), "functional": list(p.functional)},
                    "which": [m for m in ("T", "H", "R") if not r[m]],
                    "description": r.get("description", ""),
                    "task_driven": bool(task_driven.get(p.id)),
                    "understood": r.get("understood"),
                }
            )
    lat_all = [r["latency_s"] for r in records]
    return {
        "groups": table,
        "failures": failures,
        "latency_median_s": round(statistics.median(lat_all), 4),
        "total_s": round(total_s, 2),
        "errors": sum(1 for r in records if r.get("error")),
    }


_ORDER = PAPER_GROUPS + OWN_GROUPS + TASK_GROUPS + tuple(SPLIT_GROUPS.values()) + tuple(AGGREGATES) + (TASK_AGGREGATE,)


def to_markdown(results: dict[str, Any]) -> str:
    lines = [
        "# Task Reasoning benchmark",
        "",
        (
            f"{results['n_pairs']} object-task pairs x {results['runs']} runs per reasoner; llm-handover "
            f"{results['version']}; load average before {results['load_avg_before']}, after {results['load_avg_after']}."
        ),
        "",
        (
            "H: human grasp part correct; R: robot grasp part correct; T: post-handover task description correct "
            "(first functional part is a ground-truth functional part, and the description names it and the task). "
            "Percent of runs. both: H and R right together. task-driven: both right on the pairs whose right answer "
            "differs from the object's default (count in brackets). control: both right when the task is the neutral "
            f"{NEUTRAL_TASK!r}. not underst.: runs flagged understood=false. "
            "Latency: wall time of one task reasoning (median / 90th percentile)."
        ),
        "",
        "| reasoner | group | pairs | T % | H % | R % | both % | task-driven % | control % | not underst. % | latency median (s) | p90 (s) |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, b in results["backends"].items():
        for g in _ORDER:
            if g in b["groups"]:
                s = b["groups"][g]
                gname = f"**{g}**" if g in AGGREGATES or g == TASK_AGGREGATE else g
                tdv = "–" if not s["n_task_driven"] else f"{s['task_driven']:.0f} ({s['n_task_driven']})"
                lines.append(
                    f"| {name} | {gname} | {s['n_pairs']} | {s['T']:.0f} | {s['H']:.0f} | {s['R']:.0f} | "
                    f"{s['both']:.0f} | {tdv} | {s['control']:.0f} | {s['not_understood']:.0f} | "
                    f"{s['latency_median_s']:.4f} | {s['latency_p90_s']:.4f} |"
                )
    for name, b in results["backends"].items():
        lines += ["", f"## Failing pairs — {name}", ""]
        if not b["failures"]:
            lines.append("none")
        for f in b["failures"]:
            pr = f["predicted"]
            lines.append(
                f"- [{f['split']}] {f['object']} / {f['task']} ({f['suite']}): wrong {','.join(f['which'])} in "
                f"{f['failed_runs']}/{f['runs']} runs; predicted H={pr.get('human')} R={pr.get('robot')} "
                f"F={pr.get('functional')}{' error=' + pr['error'] if pr.get('error') else ''}"
                f"{' (flagged not understood)' if f.get('understood') is False else ''}; expected "
                f"H={f['expected']['human']} R={f['expected']['robot']} F={f['expected']['functional']}"
            )
    return "\n".join(lines) + "\n"


def _plot(results: dict[str, Any], path: Path) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except Exception:  # pragma: no cover
        return
    groups = [g for g in _ORDER if any(g in b["groups"] for b in results["backends"].values())]
    fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(groups)), 3.5))
    names = list(results["backends"])
    width = 0.8 / (2 * len(names))
    for i, name in enumerate(names):
        g = results["backends"][name]["groups"]
        for j, m in enumerate(("H", "R")):
            xs = [k + (2 * i + j) * width for k in range(len(groups))]
            ax.bar(xs, [g.get(gr, {}).get(m, 0) for gr in groups], width, label=f"{name} {m}")
    ax.set_xticks([k + 0.4 - width / 2 for k in range(len(groups))])
    ax.set_xticklabels(groups, rotation=30, ha="right", fontsize=7)
    ax.set_ylabel("% of runs")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--reasoner", default="offline", help="comma-separated reasoner names to compare (default: offline)")
    p.add_argument("--runs", type=int, default=10, help="runs per pair (default 10, as in the paper)")
    p.add_argument("--suite", default=None, help="only these comma-separated groups (e.g. 'outside classes')")
    p.add_argument("--split", default=None, help="only these comma-separated splits (paper, dev, heldout)")
    p.add_argument("--temperature", type=float, default=None, help="sampling temperature for LLM reasoners")
    p.add_argument("--max-pairs", type=int, default=None, help="only the first N pairs (quick checks)")


def run_cli(args: argparse.Namespace) -> int:
    if args.runs < 1:
        raise ConfigError(f"--runs must be >= 1, got {args.runs}")
    names = [n.strip() for n in (args.reasoner or "offline").split(",") if n.strip()]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = run_benchmark(
        names,
        runs=args.runs,
        out=out,
        suites=[s.strip() for s in args.suite.split(",")] if args.suite else None,
        splits=[s.strip() for s in args.split.split(",")] if args.split else None,
        temperature=args.temperature,
        max_pairs=args.max_pairs,
    )
    (out / "reasoning.json").write_text(json.dumps(results, indent=1), encoding="utf-8")
    md = to_markdown(results)
    (out / "reasoning.md").write_text(md, encoding="utf-8")
    _plot(results, out / "reasoning.png")
    print(md)
    return 0
