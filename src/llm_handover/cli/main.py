"""``llm-handover`` entry point.

Verbs are discovered: every module in :mod:`llm_handover.cli` that defines ``register(subparsers)`` adds
its sub-command. The CLI configures logging; library code only logs. A :class:`HandoverError` becomes
one ``error: ...`` line on stderr and a non-zero exit code.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import pkgutil
import sys

from llm_handover import __version__
from llm_handover.errors import HandoverError

log = logging.getLogger("llm_handover")

#: Verb modules, in the order they appear in ``--help``; any other module with ``register`` follows.
_ORDER = ["demo", "run", "reason", "perceive", "dataset", "eval"]


def _verb_modules() -> list[str]:
    import llm_handover.cli as pkg

    found = [m.name for m in pkgutil.iter_modules(pkg.__path__) if m.name not in ("main", "common")]
    return [m for m in _ORDER if m in found] + sorted(m for m in found if m not in _ORDER)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="llm-handover",
        description="Task-oriented robot-to-human handovers from one RGB-D image.",
    )
    parser.add_argument("--version", action="version", version=f"llm-handover {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _verb_modules():
        module = importlib.import_module(f"llm_handover.cli.{name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    _redact_logs()
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        rc = args.func(args)
    except BrokenPipeError:  # e.g. `llm-handover ... | head`: the reader left; not an error of ours
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # noqa: BLE001 - every failure becomes one line and an exit code
        return report_error(e)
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
    if isinstance(exc, HandoverError):
        return int(getattr(exc, "exit_code", EXIT_RUNTIME))
    if isinstance(exc, OSError):
        return EXIT_USAGE
    return EXIT_RUNTIME


def error_line(exc: BaseException) -> str:
    """One printable line for stderr: ``error: <message>`` (secrets redacted, control characters removed)."""
    from llm_handover.core.text import printable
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
    if not isinstance(exc, (HandoverError, OSError)) or log.isEnabledFor(logging.DEBUG):
        log.debug("traceback", exc_info=exc)
    print(error_line(exc), file=sys.stderr)
    return exit_code_for(exc)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
