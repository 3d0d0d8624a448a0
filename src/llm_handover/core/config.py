"""Frozen configuration dataclasses to and from plain data (JSON / TOML / YAML), strictly.

Every stage config is a frozen dataclass with its defaults and units in its field names. These helpers
turn any of them (nested ones included) into a JSON-able dict, rebuild one from such a dict (unknown keys
raise :class:`~llm_handover.errors.ConfigError` naming the known ones; lists become the tuples or arrays the
fields declare) and read override files.
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from functools import lru_cache
from pathlib import Path
from typing import Any, Mapping, TypeVar

import numpy as np

from llm_handover.errors import ConfigError

C = TypeVar("C")


def config_to_dict(cfg: Any) -> dict[str, Any]:
    """Every field of a (nested) config dataclass as JSON-able values (tuples and arrays as lists)."""
    return {f.name: _plain(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}


def _plain(v: Any) -> Any:
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return config_to_dict(v)
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (tuple, list)):
        return [_plain(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


@lru_cache(maxsize=None)
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def check_known_options(cls: type, options: Mapping[str, Any], what: str) -> None:
    """Raise :class:`ConfigError` naming the keys of ``options`` that are no init field of the dataclass
    ``cls`` (a backend's keyword options): ``unknown <what> option(s) [...]; known: [...]``."""
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    bad = sorted(set(options) - names)
    if bad:
        raise ConfigError(f"unknown {what} option(s) {bad}; known: {sorted(names)}")


def config_from_dict(cls: type[C], data: Mapping[str, Any], where: str = "") -> C:
    """Build ``cls`` from ``data`` (as :func:`config_to_dict` writes it); missing keys keep their defaults."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"config section {where or cls.__name__!r} must be a table/object, got {type(data).__name__}")
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    bad = sorted(set(data) - names)
    if bad:
        raise ConfigError(f"unknown key(s) {bad} in config section {where or cls.__name__!r}; known: {sorted(names)}")
    hints = _hints(cls)
    kw = {k: _typed(hints.get(k, Any), v, f"{where}.{k}" if where else k) for k, v in data.items()}
    try:
        return cls(**kw)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"config section {where or cls.__name__!r}: {e}") from None


def _typed(tp: Any, v: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if v is None:
            return None
        return _typed(args[0], v, where) if len(args) == 1 else v
    if dataclasses.is_dataclass(tp):
        return v if isinstance(v, tp) else config_from_dict(tp, v, where)
    if tp is np.ndarray:
        return np.asarray(v, float)
    if origin is tuple:
        if not isinstance(v, (list, tuple)):
            raise ConfigError(f"config value {where} must be a list, got {v!r}")
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_typed(args[0], x, where) for x in v)
        if args and len(args) != len(v):
            raise ConfigError(f"config value {where} must have {len(args)} items, got {len(v)}")
        return tuple(_typed(a, x, where) for a, x in zip(args, v)) if args else tuple(v)
    if tp is float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(f"config value {where} must be a number, got {v!r}")
        return float(v)
    if tp is int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(f"config value {where} must be an integer, got {v!r}")
        return v
    if tp is bool and not isinstance(v, bool):
        raise ConfigError(f"config value {where} must be true or false, got {v!r}")
    if tp is str and not isinstance(v, str):
        raise ConfigError(f"config value {where} must be a string, got {v!r}")
    return v


def deep_merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``over`` laid on top, section by section."""
    out = dict(base)
    for k, v in over.items():
        out[k] = deep_merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) else v
    return out


def read_config_file(path: str | Path) -> dict[str, Any]:
    """A TOML (``.toml``), YAML (``.yaml``/``.yml``) or JSON (anything else) file as a dict."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file {p} does not exist; pass a .toml, .yaml or .json file")
    text = p.read_text()
    try:
        if p.suffix == ".toml":
            import tomllib

            doc = tomllib.loads(text)
        elif p.suffix in (".yaml", ".yml"):
            import yaml

            doc = yaml.safe_load(text) or {}
        else:
            doc = json.loads(text)
    except ImportError as e:
        raise ConfigError(f"cannot read {p}: {e}; install PyYAML for YAML or use TOML/JSON") from None
    except Exception as e:  # the parsers' own errors (tomllib, yaml, json) differ
        raise ConfigError(f"config file {p} does not parse: {e}") from None
    if not isinstance(doc, dict):
        raise ConfigError(f"config file {p} must hold a table/object at the top, got {type(doc).__name__}")
    return doc
