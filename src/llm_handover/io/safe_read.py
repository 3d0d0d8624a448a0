"""Reading input files without trusting them.

* Only regular files are opened (a FIFO, device, socket or directory in place of ``color.png`` is an
  error, not a read that blocks forever); the file is opened with ``O_NONBLOCK`` and checked again with
  ``fstat`` so a file swapped for a FIFO between the check and the open cannot block either.
* Every read is bounded in bytes (:data:`MAX_JSON_BYTES`, :data:`MAX_IMAGE_BYTES`).
* Images are bounded in pixels before decoding: the PNG header (IHDR) is read directly, other formats
  through PIL's lazy header; PIL's decompression-bomb limit becomes a typed error.
* JSON: invalid text, invalid UTF-8, nesting too deep for the parser, integers with thousands of digits
  all become :class:`~llm_handover.errors.SceneIOError` with the path.
"""

from __future__ import annotations

import errno
import io
import json
import os
import stat
import struct
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from llm_handover.errors import SceneIOError

MAX_JSON_BYTES = 4 * 1024 * 1024
MAX_IMAGE_BYTES = 256 * 1024 * 1024
MAX_NPY_BYTES = 512 * 1024 * 1024
#: largest image accepted, in pixels (8K x 8K); a 640x480 capture has 0.3 M
MAX_IMAGE_PIXELS = 64 * 1024 * 1024
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    return "not a regular file"


def check_regular_file(path: Path) -> os.stat_result:
    """``os.stat`` of ``path`` if it is a regular file (symlinks followed), else :class:`SceneIOError`."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        if os.path.islink(path):
            raise SceneIOError("is a broken symbolic link (its target does not exist)", path) from None
        raise SceneIOError("file not found", path) from None
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise SceneIOError("is a symbolic link loop; point it at a real file", path) from None
        raise SceneIOError(f"cannot be read ({os.strerror(e.errno) if e.errno else e})", path) from None
    if not stat.S_ISREG(st.st_mode):
        raise SceneIOError(f"is {_kind(st.st_mode)}, expected a regular file", path)
    return st


def exists(path: Path) -> bool:
    """Whether anything is at ``path`` (a symlink loop or broken link counts: reading it then says why)."""
    return os.path.lexists(path)


def read_bytes(path: Path, max_bytes: int) -> bytes:
    """The bytes of the regular file ``path`` (at most ``max_bytes``), never blocking on special files."""
    path = Path(path)
    st = check_regular_file(path)
    if st.st_size > max_bytes:
        raise SceneIOError(f"is {st.st_size / 1e6:.1f} MB, larger than the {max_bytes / 1e6:.0f} MB allowed", path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0))
    except OSError as e:
        raise SceneIOError(f"cannot be opened ({os.strerror(e.errno) if e.errno else e})", path) from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise SceneIOError("changed into a special file while being opened", path)
        chunks, total = [], 0
        while True:
            try:
                b = os.read(fd, 1 << 20)
            except OSError as e:
                raise SceneIOError(f"cannot be read ({os.strerror(e.errno) if e.errno else e})", path) from None
            if not b:
                break
            total += len(b)
            if total > max_bytes:
                raise SceneIOError(f"is larger than the {max_bytes / 1e6:.0f} MB allowed", path)
            chunks.append(b)
        return b"".join(chunks)
    finally:
        os.close(fd)


def read_json(path: Path, max_bytes: int = MAX_JSON_BYTES) -> Any:
    """Parsed JSON of ``path``, or :class:`SceneIOError` that says what is wrong with it."""
    raw = read_bytes(path, max_bytes)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SceneIOError(f"is not UTF-8 text ({e.reason} at byte {e.start}); save it as UTF-8 JSON", path) from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise SceneIOError(f"is not valid JSON ({e.msg} at line {e.lineno} column {e.colno}); rewrite it", path) from None
    except RecursionError:
        raise SceneIOError("nests JSON too deeply to be read; it is not a scene file", path) from None
    except ValueError as e:  # e.g. an integer with more digits than Python converts
        raise SceneIOError(f"holds a value JSON cannot be read as ({str(e)[:80]}); rewrite it", path) from None


def png_size(head: bytes) -> tuple[int, int] | None:
    """(width, height) from a PNG's IHDR chunk, None when ``head`` is not a PNG."""
    if len(head) < 24 or not head.startswith(_PNG_MAGIC) or head[12:16] != b"IHDR":
        return None
    w, h = struct.unpack(">II", head[16:24])
    return int(w), int(h)


def read_image(path: Path, max_pixels: int = MAX_IMAGE_PIXELS) -> np.ndarray:
    """Decoded pixels of an image file, bounded in bytes and pixels before any decoding."""
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    raw = read_bytes(path, MAX_IMAGE_BYTES)
    size = png_size(raw[:24])
    if size is not None and size[0] * size[1] > max_pixels:
        raise SceneIOError(
            f"PNG header declares {size[0]}x{size[1]} pixels, more than the {max_pixels / 1e6:.0f} M allowed; "
            "this is not a camera image (or it is a decompression bomb)", path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            with Image.open(io.BytesIO(raw)) as im:
                w, h = im.size
                if w * h > max_pixels or w <= 0 or h <= 0:
                    raise SceneIOError(f"declares {w}x{h} pixels, outside 1..{max_pixels / 1e6:.0f} M allowed", path)
                if im.mode == "P":  # a palette image: its indices are not grey levels
                    im = im.convert("RGBA" if "transparency" in im.info else "RGB")
                im.load()
                return np.array(im)
    except SceneIOError:
        raise
    except (Image.DecompressionBombError, Image.DecompressionBombWarning) as e:
        raise SceneIOError(f"is too large to decode safely ({e})", path) from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError, struct.error, EOFError, IndexError,
            TypeError, MemoryError) as e:
        raise SceneIOError(
            f"is not a readable image ({type(e).__name__}: {str(e)[:120]}); the file may be corrupt", path) from None


def read_npy(path: Path) -> np.ndarray:
    """A ``.npy`` array (no pickles), bounded in bytes."""
    raw = read_bytes(path, MAX_NPY_BYTES)
    try:
        return np.load(io.BytesIO(raw), allow_pickle=False)
    except (ValueError, OSError, EOFError, SyntaxError, TypeError, MemoryError) as e:
        raise SceneIOError(f"is not a readable .npy array ({str(e)[:120]})", path) from None
