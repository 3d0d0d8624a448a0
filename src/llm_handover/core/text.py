"""Text that comes from users or models: cleaning, bounds, and names that become file names.

* :func:`printable` -- text safe to print on a terminal: ANSI/OSC escape sequences and C0/C1 control
  characters removed (newlines and tabs kept only when asked), lone surrogates (invalid UTF-8 on the
  command line) replaced by U+FFFD.
* :func:`check_task_text`, :func:`check_object_name`, :func:`check_part_names` -- bounded, printable user
  inputs, or :class:`~llm_handover.errors.InputError` naming the input, the value and the fix.
* :func:`safe_filename` -- a part or object name as one path component (no separators, no ``..``, no
  leading dot, bounded length), so nothing a name says can write outside its folder.
"""

from __future__ import annotations

import re
import unicodedata
from collections.abc import Iterable

from llm_handover.errors import InputError

#: longest task text accepted (characters); a request is a sentence or two
MAX_TASK_CHARS = 2000
#: longest object or part name accepted (characters)
MAX_NAME_CHARS = 64
#: most part names one object may be given (the paper's classes have 2 or 3; 200 names ran for minutes)
MAX_PART_NAMES = 16

_ANSI = re.compile(r"\x1b(?:\[[0-?]*[ -/]*[@-~]|\][^\x07\x1b]*(?:\x07|\x1b\\)?|[@-Z\\-_])")
_SURROGATE = re.compile("[\ud800-\udfff]")


def printable(text: object, keep_newlines: bool = False) -> str:
    """``text`` without terminal escape sequences and control characters (see the module docstring)."""
    s = text if isinstance(text, str) else str(text)
    s = _SURROGATE.sub("\ufffd", s)
    s = _ANSI.sub("", s)
    out = []
    for ch in s:
        if ch in "\n\t" and keep_newlines:
            out.append(ch)
        elif ch in "\n\r\t":
            out.append(" ")
        elif unicodedata.category(ch) in ("Cc", "Cf") and ch not in "\u200d":
            continue  # C0/C1 controls, bidi overrides and other format characters
        else:
            out.append(ch)
    return "".join(out)


def _short(text: str, n: int = 40) -> str:
    return repr(text[:n] + ("..." if len(text) > n else ""))


def check_task_text(task: object, what: str = "--task") -> str:
    """The task text cleaned (:func:`printable`, whitespace collapsed), or :class:`InputError`."""
    if not isinstance(task, str):
        raise InputError(f"{what} must be text, got {type(task).__name__}")
    clean = " ".join(printable(task).split())
    if not clean:
        raise InputError(f"{what} is empty; say what the person will do with the object")
    if len(clean) > MAX_TASK_CHARS:
        raise InputError(f"{what} is {len(clean)} characters long (at most {MAX_TASK_CHARS}); shorten the request")
    return clean


def check_object_name(name: object, what: str = "--object") -> str:
    """An object name: printable, 1..MAX_NAME_CHARS characters, lower case, no path characters."""
    return _check_name(name, what, "e.g. --object hammer")


def _check_name(name: object, what: str, example: str) -> str:
    if not isinstance(name, str):
        raise InputError(f"{what} must be text, got {type(name).__name__}")
    clean = " ".join(printable(name).split()).strip().lower()
    if not clean:
        raise InputError(f"{what} is empty; {example}")
    if len(clean) > MAX_NAME_CHARS:
        raise InputError(f"{what} {_short(clean)} is {len(clean)} characters long (at most {MAX_NAME_CHARS}); {example}")
    if any(c in clean for c in "/\\\0") or clean in (".", "..") or ".." in clean:
        raise InputError(f"{what} {_short(clean)} contains path characters ('/', '\\\\' or '..'); {example}")
    if not any(c.isalnum() for c in clean):
        raise InputError(f"{what} {_short(clean)} has no letters or digits; {example}")
    return clean


def check_part_names(names: Iterable[object], what: str = "--parts") -> list[str]:
    """Part names: each a valid name (see :func:`check_object_name`), at most MAX_PART_NAMES, no repeats."""
    out = [_check_name(n, f"{what} entry", "e.g. --parts handle,blade") for n in names]
    if len(out) > MAX_PART_NAMES:
        raise InputError(f"{what} lists {len(out)} part names (at most {MAX_PART_NAMES}); name the object's parts only")
    return out


_UNSAFE_FILE_CHARS = re.compile(r"[^A-Za-z0-9 _+\-.]")


def safe_filename(name: str, what: str = "name") -> str:
    """``name`` as a single safe path component (letters, digits, space, ``_+-.``; others become ``_``).

    Raises :class:`InputError` when nothing usable is left."""
    s = _UNSAFE_FILE_CHARS.sub("_", printable(str(name))).strip(" .")
    s = s.replace("..", "_")
    if len(s) > MAX_NAME_CHARS * 2:
        s = s[: MAX_NAME_CHARS * 2]
    if not s or not any(c.isalnum() for c in s):
        raise InputError(f"{what} {_short(str(name))} cannot be used as a file name; use letters and digits")
    return s


def parse_target_pixel(text: str | None, what: str = "target_pixel") -> tuple[int, int] | None:
    """``"u,v"`` -> (u, v) integers (column, row); :class:`InputError` naming ``what`` and the value otherwise."""
    from llm_handover.errors import InputError

    if text is None:
        return None
    parts = [t.strip() for t in str(text).split(",")]
    if len(parts) != 2 or not all(t.lstrip("-").isdigit() for t in parts):
        raise InputError(f"{what} must be two integers u,v (column, row), got {text!r}")
    u, v = (int(t) for t in parts)
    if u < 0 or v < 0:
        raise InputError(f"{what} {text!r} is outside the image; u and v must be >= 0")
    return u, v
