"""``llm-handover`` entry point.

Verbs are discovered: every module in :mod:`llm_handover.cli` that defines ``register(subparsers)`` adds
its sub-command. Only the verb being run is registered in full (its flags may need heavy imports, e.g. the
backend names); the others get a one-line entry from their module's ``HELP``, so ``--help`` and
``--version`` import neither numpy nor scipy. ``-v``/``-q`` work anywhere on the command line. The CLI
configures logging and progress bars; library code only logs. A :class:`HandoverError` becomes one
``error: ...`` line on stderr and a non-zero exit code (:func:`handle_error`).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import pkgutil
import sys
from collections.abc import Sequence

from llm_handover import __version__

log = logging.getLogger("llm_handover")

#: Verb modules, in the order they appear in ``--help``; any other module with ``register`` follows.
_ORDER = ["demo", "run", "reason", "perceive", "dataset", "eval"]
_NOT_VERBS = ("main", "common")
_VERBOSITY_FLAGS = ("-v", "--verbose", "-q", "--quiet")


def _verb_modules() -> list[str]:
    import llm_handover.cli as pkg

    found = [m.name for m in pkgutil.iter_modules(pkg.__path__) if m.name not in _NOT_VERBS]
    return [m for m in _ORDER if m in found] + sorted(m for m in found if m not in _ORDER)


def _selected_verb(argv: Sequence[str], verbs: Sequence[str]) -> str | None:
    """The verb named on the command line: its first argument that is not an option."""
    for a in argv:
        if a == "--":
            return None
        if not a.startswith("-"):
            return a if a in verbs else None
    return None


def _add_verbosity(p: argparse.ArgumentParser, level: int) -> None:
    # one dest per parser level: argparse copies a sub-parser's namespace over its parent's, so a shared
    # dest would lose the count given before the verb
    g = p.add_argument_group("output")
    g.add_argument("-v", "--verbose", dest=f"verbose_{level}", action="count", default=0,
                   help="more log output on stderr (-vv: debug); allowed anywhere on the command line")
    g.add_argument("-q", "--quiet", dest=f"quiet_{level}", action="count", default=0,
                   help="errors only, and no progress bars")


class _HelpFormatter(argparse.HelpFormatter):
    """Appends "(default: X)" to an option's help unless the help already names its default or the default
    is None/False (a flag)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        d = action.default
        if (action.option_strings and d is not None and d is not False and d != argparse.SUPPRESS
                and "default" not in text
                and "%(default)" not in text and not isinstance(action, argparse._CountAction)):
            text += " (default: %(default)s)"
        return text


def _finish_parsers(parser: argparse.ArgumentParser, level: int = 1) -> None:
    """-v/-q and the defaults-showing help formatter on every (sub-)parser below ``parser``."""
    parser.formatter_class = _HelpFormatter
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in dict.fromkeys(action.choices.values()):  # aliases map to the same parser
                _add_verbosity(sub, level)
                _finish_parsers(sub, level + 1)


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The full parser (every verb registered) when ``argv`` is None; else only the verb ``argv`` names
    is registered in full."""
    parser = argparse.ArgumentParser(
        prog="llm-handover",
        description="Task-oriented robot-to-human handovers from one RGB-D image: task reasoning, object "
                    "and part segmentation in 3D, parallel-jaw grasps for a Franka Panda, task-aware grasp "
                    "selection, the handover pose, and a PyBullet simulation of it.",
        epilog="Run `llm-handover COMMAND --help` for a command's options.",
    )
    parser.add_argument("--version", action="version", version=f"llm-handover {__version__}")
    _add_verbosity(parser, 0)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    verbs = _verb_modules()
    chosen = None if argv is None else _selected_verb(argv, verbs)
    for name in verbs:
        module = importlib.import_module(f"llm_handover.cli.{name}")
        register = getattr(module, "register", None)
        if register is None:
            continue
        short = getattr(module, "HELP", None)
        if argv is None or name == chosen or short is None:
            register(sub)
        else:
            sub.add_parser(name, help=short, description=short)
    _finish_parsers(parser)
    return parser


def _log_level(args: argparse.Namespace) -> int:
    verbose = sum(v for k, v in vars(args).items() if k.startswith("verbose_"))
    quiet = sum(v for k, v in vars(args).items() if k.startswith("quiet_"))
    if quiet:
        return logging.ERROR
    return logging.WARNING - 10 * min(verbose, 2)


def handle_error(e: BaseException) -> int:
    """The exit code for an exception that left a command, after one ``error: ...`` line on stderr
    (:func:`report_error`: by error class, 1 runtime failure, 2 usage or input error)."""
    if isinstance(e, BrokenPipeError):  # e.g. `llm-handover ... | head`: the reader left; not an error of ours
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    if isinstance(e, KeyboardInterrupt):
        print("error: interrupted", file=sys.stderr)
        return 130
    return report_error(e)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    level = _log_level(args)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    _redact_logs()
    from llm_handover.core import progress

    progress.configure(enabled=level <= logging.WARNING)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        rc = args.func(args)
    except (Exception, KeyboardInterrupt) as e:  # noqa: BLE001 - every failure: one line and an exit code
        return handle_error(e)
    finally:
        from llm_handover.io.outputs import release_all

        release_all()  # the output folders' locks (io.outputs)
    return int(rc or 0)


def _redact_logs() -> None:
    """Every log line the CLI prints has secrets redacted and terminal escapes removed."""
    from llm_handover.llm.chat import RedactingFilter

    for h in logging.getLogger().handlers:
        if not any(isinstance(f, RedactingFilter) for f in h.filters):
            h.addFilter(RedactingFilter())


#: exit codes (README, "Exit codes"): 0 success, 1 runtime failure of the pipeline, 2 usage or input error
EXIT_RUNTIME, EXIT_USAGE = 1, 2


def exit_code_for(exc: BaseException) -> int:
    """The exit code of an exception, by class: a :class:`HandoverError` carries its own (``exit_code``:
    input/usage families 2, pipeline families 1); an OS error on a path we were given is 2 (a missing or
    unreadable file, a full or read-only disk); anything else is an internal error, 1."""
    from llm_handover.errors import HandoverError

    if isinstance(exc, HandoverError):
        return int(getattr(exc, "exit_code", EXIT_RUNTIME))
    if isinstance(exc, OSError):
        return EXIT_USAGE
    return EXIT_RUNTIME


def error_line(exc: BaseException) -> str:
    """One printable line for stderr: ``error: <message>`` (secrets redacted, control characters removed)."""
    from llm_handover.core.text import printable
    from llm_handover.errors import HandoverError
    from llm_handover.llm.chat import redact

    if isinstance(exc, HandoverError):
        msg = str(exc)
    elif isinstance(exc, OSError):
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        msg = f"{where}{exc.strerror or exc}"
    else:  # a bug: say so, and where to look
        msg = f"internal error {type(exc).__name__}: {exc} (please report it; -vv prints the traceback)"
    return "error: " + " ".join(printable(redact(msg)).split())[:2000]


def report_error(exc: BaseException) -> int:
    """Print :func:`error_line` on stderr (the traceback too at -vv) and return :func:`exit_code_for`."""
    from llm_handover.errors import HandoverError

    if not isinstance(exc, (HandoverError, OSError)) or log.isEnabledFor(logging.DEBUG):
        log.debug("traceback", exc_info=exc)
    print(error_line(exc), file=sys.stderr)
    return exit_code_for(exc)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
