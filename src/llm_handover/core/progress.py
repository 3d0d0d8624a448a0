"""Progress bars for the long batch loops (evaluations, dataset generation).

Library code wraps its loops in :func:`progress`; nothing is drawn unless the CLI turned bars on with
:func:`configure` (``-q`` turns them off) *and* stderr is a terminal, so library users, tests and logs
redirected to a file see no bar. Bars are tqdm's, on stderr, with the rate and the ETA.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")

_enabled = False


def configure(enabled: bool) -> None:
    """Allow (or forbid) progress bars in this process; the CLI calls this from ``-q``/``-v``."""
    global _enabled
    _enabled = bool(enabled)


def enabled() -> bool:
    """True when a bar would be drawn now: allowed by :func:`configure` and stderr is a TTY."""
    return _enabled and hasattr(sys.stderr, "isatty") and sys.stderr.isatty()


def progress(iterable: Iterable[T], total: int | None = None, desc: str = "", unit: str = "it") -> Iterator[T]:
    """``iterable`` unchanged, with a tqdm bar on stderr when :func:`enabled` (else no tqdm import)."""
    if not enabled():
        yield from iterable
        return
    from tqdm import tqdm

    bar = tqdm(iterable, total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True,
               leave=True, mininterval=0.5)
    try:
        yield from bar
    finally:
        bar.close()
