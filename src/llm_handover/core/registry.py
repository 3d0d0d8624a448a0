"""One registry shape for every stage's backends (segmenters, part segmenters, grasp generators,
selectors, reasoners, handover constraints).

A :class:`Registry` maps a name to an object (a class or a factory function). Register with
``@REG.register("name")`` on the object itself, or ``REG.register("name", "package.module:attr")`` for an
optional backend whose module is imported only when the name is chosen (its heavy imports stay out of
the runtime until then). An unknown name raises :class:`~llm_handover.errors.UnknownNameError` listing the
known names. A registry is a read-only mapping: ``name in REG``, ``list(REG)``, ``REG[name]``.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping
from typing import Any, Callable, Generic, TypeVar, overload

from llm_handover.errors import ConfigError, UnknownNameError

T = TypeVar("T")


class Registry(Mapping[str, T], Generic[T]):
    """Named backends of one kind (``kind`` is what an error message calls a name, e.g. "grasp backend")."""

    def __init__(self, kind: str):
        self.kind = kind
        self._entries: dict[str, T | str] = {}

    @overload
    def register(self, name: str) -> Callable[[T], T]: ...

    @overload
    def register(self, name: str, obj: T | str) -> T | str: ...

    def register(self, name: str, obj: Any = None) -> Any:
        """Register ``obj`` under ``name`` (a decorator when ``obj`` is omitted). ``obj`` may be a
        ``"module:attribute"`` string, imported on first use. Registering a taken name is a ConfigError."""
        if not name or not isinstance(name, str):
            raise ConfigError(f"a {self.kind} needs a non-empty string name, got {name!r}")

        def add(o: Any) -> Any:
            if name in self._entries and self._entries[name] is not o:
                raise ConfigError(f"{self.kind} {name!r} is registered twice; pick another name")
            if isinstance(o, str) and ":" not in o:
                raise ConfigError(f"lazy {self.kind} {name!r} must be 'module:attribute', got {o!r}")
            self._entries[name] = o
            return o

        return add if obj is None else add(obj)

    def get(self, name: str, default: Any = None) -> T:  # type: ignore[override]
        """The object registered as ``name`` (importing a lazy one now); UnknownNameError when none is."""
        try:
            entry = self._entries[name]
        except (KeyError, TypeError):
            raise UnknownNameError(self.kind, name, self._entries) from None
        if isinstance(entry, str):
            module, _, attr = entry.partition(":")
            entry = getattr(importlib.import_module(module), attr)
            self._entries[name] = entry
        return entry  # type: ignore[return-value]

    def __getitem__(self, name: str) -> T:
        return self.get(name)

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def names(self) -> tuple[str, ...]:
        return tuple(self._entries)

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}: {', '.join(self._entries)})"
