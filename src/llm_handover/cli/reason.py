"""``llm-handover reason --object NAME --task TEXT [--parts a,b,c] [--reasoner NAME] [--json]``."""

from __future__ import annotations

import argparse

from llm_handover.cli.common import (
    add_llm_arguments,
    llm_options_from_args,
    out_path,
    print_lines,
)

HELP = "Task Reasoning alone: functional, human and robot grasp parts"


def register(sub) -> None:
    p = sub.add_parser("reason", help=HELP, description=(
        "Task Reasoning alone (no image): from the object and the task text, the parts the task uses, the "
        "part the person should receive and the part the robot should hold."))
    p.add_argument("--object", required=True, help="object name, e.g. screwdriver (any object; unknown ones get inferred parts)")
    p.add_argument("--task", required=True, help="post-handover task, e.g. 'tighten a screw' or the full request")
    p.add_argument("--parts", default=None, help="comma-separated candidate parts (default: the class's parts)")
    p.add_argument("--reasoner", default=None, help="reasoner name (default: offline); e.g. openai:gpt-4o, llamacpp, offline+smollm2")
    p.add_argument("--run-dir", type=out_path, default=None, help="write transcript.jsonl of the reasoning here")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_llm_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from llm_handover.core.text import check_object_name, check_part_names, check_task_text
    from llm_handover.llm.reasoner import make_reasoner
    from llm_handover.reasoning.task import reason_about_task, task_from_utterance

    obj = check_object_name(args.object)
    task = check_task_text(args.task)
    parts = check_part_names(s.strip() for s in args.parts.split(",")) if args.parts else None
    run_dir = None
    if args.run_dir is not None:
        from llm_handover.io.outputs import prepare_output_dir

        run_dir = prepare_output_dir(args.run_dir, what="--run-dir").path
    from llm_handover.llm.chat import ENV_DEADLINE, check_seconds, deadline_scope, env_seconds

    reasoner = make_reasoner(args.reasoner, run_dir=run_dir, **llm_options_from_args(args))
    with deadline_scope(check_seconds(args.deadline, "--deadline") or env_seconds(ENV_DEADLINE, None)):
        result = reason_about_task(obj, task_from_utterance(task), parts, reasoner)
    if args.json:
        from llm_handover.cli.common import print_json

        print_json(result.to_dict())
    else:
        lines = [result.post_handover_task,
                 f"functional parts : {', '.join(result.object_parts)}",
                 f"human grasp part : {result.human_grasp_part}",
                 f"robot grasp part : {result.robot_grasp_part}"]
        if not result.understood:
            lines.append(f"not understood   : {result.understanding} (the object's default)")
        lines.append(f"(parts {', '.join(result.parts)} [{result.parts_source}]; reasoner {result.reasoner}; "
                     f"{result.latency_s * 1000:.1f} ms; {result.n_calls} model calls)")
        if getattr(result, "fallback", None):
            lines.append(f"note: {result.fallback}")
        print_lines(lines)
    return 0
