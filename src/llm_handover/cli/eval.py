"""``llm-handover eval {parts,reasoning,grasps,handover,all} --data DIR --out DIR``.

Each kind is a module ``llm_handover.evaluation.<kind>`` that defines ``KIND``, ``HELP``,
``add_arguments(parser)`` for its own flags (beyond ``--data``/``--out``) and ``run_cli(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path

_KINDS = ["parts", "reasoning", "grasps", "handover"]


def _modules():
    out = []
    for kind in _KINDS:
        try:
            out.append(importlib.import_module(f"llm_handover.evaluation.{kind}"))
        except ModuleNotFoundError as e:
            if e.name != f"llm_handover.evaluation.{kind}":
                raise
    return out


def _common(p: argparse.ArgumentParser, data_required: bool) -> None:
    p.add_argument("--data", type=Path, required=data_required, help="dataset folder (with index.json)")
    p.add_argument("--out", type=Path, required=True, help="folder for the Markdown/JSON tables and plots")


HELP = "paper-style evaluation tables (Markdown + JSON + plots)"


def register(sub) -> None:
    p = sub.add_parser("eval", help=HELP, description=(
        "Paper-style evaluations on a dataset folder: each KIND writes its Markdown table, JSON and plots "
        "into --out; `all` runs every kind into its own sub-folder."))
    esub = p.add_subparsers(dest="eval_kind", metavar="KIND", required=True)
    modules = _modules()
    for m in modules:
        ep = esub.add_parser(m.KIND, help=m.HELP, description=getattr(m, "DESCRIPTION", None) or m.HELP)
        _common(ep, data_required=getattr(m, "NEEDS_DATA", True))
        m.add_arguments(ep)
        ep.set_defaults(func=m.run_cli)
    ap = esub.add_parser("all", help="every evaluation above, each into its own sub-folder of --out",
                         description="Every evaluation (" + ", ".join(m.KIND for m in modules) + "), each "
                                     "into its own sub-folder of --out; the kinds' flags are accepted too.")
    _common(ap, data_required=True)
    seen: set[str] = {"data", "out", "help"}
    for m in modules:  # union of the kinds' flags, so `all` accepts them too
        tmp = argparse.ArgumentParser(add_help=False)
        m.add_arguments(tmp)
        for action in tmp._actions:
            if action.dest not in seen:
                seen.add(action.dest)
                ap._add_action(action)

    def run_all(args: argparse.Namespace) -> int:
        rc = 0
        for m in modules:
            sub_args = argparse.Namespace(**vars(args))
            sub_args.out = Path(args.out) / m.KIND
            rc = max(rc, int(m.run_cli(sub_args) or 0))
        return rc

    ap.set_defaults(func=run_all)
