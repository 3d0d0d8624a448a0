"""Output folders that never overwrite an input or another run: :func:`prepare_output_dir`.

The rules (docs/conventions.md, "Output folders"):

* the folder must not be, contain or lie inside an input folder (the scene being read), must not be a
  file, a device (``/dev/null``), a symlink loop, a name too long for the filesystem, or unwritable --
  each is an :class:`~llm_handover.errors.OutputPathError` (exit 2) before anything runs;
* a folder that already holds another run's files (``result.json``, ``transcript.jsonl``, masks, a
  scene's images ...) or that another live run holds is never written into: a folder the user named is
  refused (``on_taken="refuse"``: a script that reads ``<out>/result.json`` afterwards must not find an
  older run's), a default folder (``runs/<timestamp>``, the demo's ``out/demo``) is replaced by a new
  sibling ``<out>-2`` (``-3``, ...) and the run says so (``on_taken="new"``: a log warning and
  ``OutputDir.redirected_from``);
* a folder is claimed by creating ``.llm-handover.lock`` with ``O_CREAT | O_EXCL``, so two runs started
  at once on one ``--out`` never share it; the lock is removed when the process exits.

Default run folders (``runs/<timestamp>``) go through the same function, so two runs started in the
same second get ``runs/<timestamp>`` and ``runs/<timestamp>-2``.
"""

from __future__ import annotations

import atexit
import errno
import logging
import os
import stat
import threading
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from llm_handover.errors import OutputPathError

log = logging.getLogger(__name__)

LOCK_NAME = ".llm-handover.lock"
#: names a run or a scene writes; a folder holding any of them belongs to an earlier run or is a scene
RUN_FILES = (
    "result.json", "config.json", "transcript.jsonl", "overlay.png", "scene3d.html", "simulation.json",
    "color.png", "depth.png", "depth.npy", "intrinsics.json", "camera_pose.json", "meta.json",
    "object_mask.png", "parts", "index.json",
)
MAX_SIBLINGS = 1000

_CLAIMED: dict[Path, str] = {}
_LOCK = threading.Lock()


@dataclass(frozen=True)
class OutputDir:
    """A claimed output folder. ``redirected_from``: the folder asked for, when it was taken."""

    path: Path
    redirected_from: Path | None = None
    reason: str = ""

    def __fspath__(self) -> str:
        return str(self.path)

    def __truediv__(self, other: str) -> Path:
        return self.path / other

    def release(self) -> None:
        """Remove the folder's lock (also done at process exit); the folder then counts as an earlier run's."""
        release_output_dir(self.path)


def _resolve(p: Path, what: str) -> Path:
    try:
        return Path(os.path.realpath(p, strict=False))
    except (OSError, RuntimeError) as e:
        raise OutputPathError(f"{what} {p}: cannot be resolved ({e}); a symbolic link loop?") from None


def _check_name_lengths(p: Path, what: str) -> None:
    try:
        name_max = os.pathconf(p.anchor or "/", "PC_NAME_MAX")
        path_max = os.pathconf(p.anchor or "/", "PC_PATH_MAX")
    except (OSError, ValueError):
        name_max, path_max = 255, 4096
    for part in p.parts:
        if len(os.fsencode(part)) > name_max:
            raise OutputPathError(f"{what}: the name {part[:40]!r}... is longer than the filesystem allows "
                                  f"({name_max} bytes); choose a shorter folder name")
    if len(os.fsencode(str(p))) > path_max:
        raise OutputPathError(f"{what}: the path is longer than the filesystem allows ({path_max} bytes)")


def _inside(a: Path, b: Path) -> bool:
    """Whether ``a`` is ``b`` or lies inside it (both resolved)."""
    return a == b or b in a.parents


def _occupied(d: Path, extra_names: tuple[str, ...] = ()) -> str:
    """Why ``d`` cannot be written into ("" when it can): another run's or a scene's files in it."""
    try:
        names = set(os.listdir(d))
    except OSError:
        return ""
    hit = [n for n in (*RUN_FILES, *extra_names) if n in names]
    if hit:
        return f"holds an earlier run's or a scene's files ({', '.join(hit[:3])})"
    return ""


_CREATED: set[Path] = set()


def _try_claim(d: Path, extra_names: tuple[str, ...] = ()) -> str:
    """Create ``d`` (if needed) and its lock exclusively; "" on success, else why not."""
    try:
        if not os.path.lexists(d):
            d.mkdir(parents=True, exist_ok=True)
            _CREATED.add(d)
    except FileExistsError:
        return "exists and is not a folder"
    except OSError as e:
        raise OutputPathError(f"{d}: cannot create the output folder ({os.strerror(e.errno) if e.errno else e})") from None
    st = os.stat(d)
    if not stat.S_ISDIR(st.st_mode):
        return "exists and is not a folder"
    lock = d / LOCK_NAME
    try:
        fd = os.open(lock, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    except FileExistsError:
        return "is in use by another run (it holds " + LOCK_NAME + ")"
    except OSError as e:
        if e.errno in (errno.EACCES, errno.EROFS, errno.EPERM):
            raise OutputPathError(f"{d}: the output folder is not writable ({os.strerror(e.errno)}); "
                                  "choose another --out") from None
        if e.errno == errno.ENOSPC:
            raise OutputPathError(f"{d}: no space left on the device; free some or choose another --out") from None
        raise OutputPathError(f"{d}: cannot write into the output folder ({os.strerror(e.errno) if e.errno else e})") from None
    try:
        os.write(fd, f"{os.getpid()}\n".encode())
    finally:
        os.close(fd)
    why = _occupied(d, extra_names)
    if why:
        _unlink(lock)
        return why
    return ""


def _unlink(p: Path) -> None:
    try:
        os.unlink(p)
    except OSError:
        pass


def _release(d: Path) -> None:
    """Remove ``d``'s lock, and ``d`` itself when this process created it and nothing was written."""
    _unlink(d / LOCK_NAME)
    if d in _CREATED:
        _CREATED.discard(d)
        try:
            d.rmdir()  # only when empty
        except OSError:
            pass


def _release_all() -> None:
    with _LOCK:
        for d in list(_CLAIMED):
            _release(d)
        _CLAIMED.clear()


atexit.register(_release_all)


def release_all() -> None:
    """Remove every lock this process holds (the CLI does at the end of each command)."""
    _release_all()


def release_output_dir(path: str | os.PathLike) -> None:
    """Remove the lock of a folder this process claimed (also done at process exit)."""
    d = _resolve(Path(path), "output folder")
    with _LOCK:
        if _CLAIMED.pop(d, None) is not None:
            _release(d)


def prepare_output_dir(
    out: str | os.PathLike,
    inputs: Iterable[str | os.PathLike | None] = (),
    what: str = "--out",
    extra_names: Iterable[str] = (),
    on_taken: str = "refuse",
) -> OutputDir:
    """Claim ``out`` for writing (see the module docstring); returns the folder actually used.

    ``inputs``: input files or folders (a file's parent folder counts as an input folder). An
    :class:`OutputDir` (already claimed, e.g. by the CLI before it calls the library) is returned as it
    is; a plain path is always claimed anew, so a folder claimed earlier -- in this process too -- is taken.
    ``extra_names``: more entries that mark the folder as taken (``demo``: its ``scene`` and ``run``).
    ``on_taken``: "refuse" (:class:`OutputPathError`) or "new" (a numbered sibling) for a taken folder."""
    extra = tuple(extra_names)
    if on_taken not in ("refuse", "new"):
        raise ValueError(f"on_taken={on_taken!r}; use 'refuse' or 'new'")
    if isinstance(out, OutputDir):
        return out
    if out is None or str(out).strip() == "":
        raise OutputPathError(f"{what} is empty; give a folder, e.g. {what} runs/first")
    asked = Path(out)
    _check_name_lengths(asked.absolute(), what)
    try:
        st = os.stat(asked)
    except FileNotFoundError:
        st = None
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise OutputPathError(f"{what} {asked}: is a symbolic link loop; choose a real folder") from None
        if e.errno == errno.ENAMETOOLONG:
            raise OutputPathError(f"{what} {asked}: the name is too long for the filesystem") from None
        if e.errno == errno.ENOTDIR:
            raise OutputPathError(f"{what} {asked}: a parent of it is a file, not a folder") from None
        raise OutputPathError(f"{what} {asked}: cannot be used ({os.strerror(e.errno) if e.errno else e})") from None
    if st is not None and not stat.S_ISDIR(st.st_mode):
        kind = "a file" if stat.S_ISREG(st.st_mode) else "a device or special file"
        raise OutputPathError(f"{what} {asked}: is {kind}, not a folder; choose a folder path")
    if st is None and os.path.islink(asked):
        raise OutputPathError(f"{what} {asked}: is a broken symbolic link; choose a real folder")
    target = _resolve(asked, what)
    for inp in inputs:
        if inp is None:
            continue
        ip = Path(inp)
        folder = ip if ip.is_dir() else ip.parent
        rf = _resolve(folder, "input")
        # a scene folder: neither it nor anything inside it; an input file: not its own folder
        if target == rf or (ip.is_dir() and _inside(target, rf)):
            raise OutputPathError(
                f"{what} {asked}: is {'the' if target == rf else 'inside the'} input folder {folder}; "
                "outputs never go into an input folder -- choose a separate folder")
    why = _try_claim(target, extra)
    if not why:
        with _LOCK:
            _CLAIMED[target] = str(asked)
        return OutputDir(asked)
    if why == "exists and is not a folder":
        raise OutputPathError(f"{what} {asked}: {why}; choose a folder path")
    if on_taken == "refuse":
        raise OutputPathError(f"{what} {asked}: {why}; it is never overwritten -- choose a new folder or remove it")
    for i in range(2, MAX_SIBLINGS):
        cand = target.with_name(f"{target.name}-{i}")
        if os.path.lexists(cand) and not cand.is_dir():
            continue
        if cand.is_dir() and (_occupied(cand, extra) or (cand / LOCK_NAME).exists()):
            continue
        if not _try_claim(cand, extra):
            shown = (asked.parent / cand.name if asked.name not in ("", ".", "..")
                     and _resolve(asked.parent, what) == cand.parent else cand)
            with _LOCK:
                _CLAIMED[cand] = str(shown)
            log.warning("%s %s %s; writing to %s instead", what, asked, why, shown)
            return OutputDir(shown, redirected_from=asked, reason=why)
    raise OutputPathError(f"{what} {asked}: {why}, and so do {MAX_SIBLINGS} numbered siblings; choose a new folder")
