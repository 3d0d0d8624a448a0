"""``llm-handover reason --object NAME --task TEXT [--parts a,b,c] [--reasoner NAME] [--json]``."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "Task Reasoning alone: functional, human and robot grasp parts"


def register(sub) -> None:
    p = sub.add_parser("reason", help=HELP, description=(
        "Task Reasoning alone (no image): from the object and the task text, the parts the task uses, the "
        "part the person should receive and the part the robot should hold."))
    p.add_argument("--object", required=True, help="object name, e.g. screwdriver (any object; unknown ones get inferred parts)")
    p.add_argument("--task", required=True, help="post-handover task, e.g. 'tighten a screw' or the full request")
    p.add_argument("--parts", default=None, help="comma-separated candidate parts (default: the class's parts)")
    p.add_argument("--reasoner", default=None, help="reasoner name (default: offline); e.g. openai:gpt-4o, llamacpp, offline+smollm2")
    p.add_argument("--run-dir", type=Path, default=None, help="write transcript.jsonl of the reasoning here")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from llm_handover.llm.reasoner import make_reasoner
    from llm_handover.reasoning.task import reason_about_task, task_from_utterance

    parts = [s.strip() for s in args.parts.split(",")] if args.parts else None
    reasoner = make_reasoner(args.reasoner, run_dir=args.run_dir)
    result = reason_about_task(args.object, task_from_utterance(args.task), parts, reasoner)
    if args.json:
        from llm_handover.cli.common import print_json

        print_json(result.to_dict())
    else:
        print(result.post_handover_task)
        print(f"functional parts : {', '.join(result.object_parts)}")
        print(f"human grasp part : {result.human_grasp_part}")
        print(f"robot grasp part : {result.robot_grasp_part}")
        if not result.understood:
            print(f"not understood   : {result.understanding} (the object's default)")
        print(f"(parts {', '.join(result.parts)} [{result.parts_source}]; reasoner {result.reasoner}; "
              f"{result.latency_s * 1000:.1f} ms; {result.n_calls} model calls)")
    return 0
