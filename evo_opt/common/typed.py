"""Settings as types: dataclasses whose fields say what they accept (:func:`setting`), filled from a Hydra node by
:func:`validated`: OmegaConf's structured merge converts and type-checks each value (and refuses unknown keys), then
each field's own check runs; the first failure is one line naming the key, the value and what was expected.

    >>> from dataclasses import dataclass
    >>> @dataclass(frozen=True)
    ... class Chunk:
    ...     episodes: int = setting(20, "a positive integer", at_least(1))
    >>> validated(Chunk, {"episodes": "25"}, "chunk.")
    Chunk(episodes=25)
    >>> validated(Chunk, {"episodes": 0}, "chunk.")
    Traceback (most recent call last):
    ...
    ValueError: chunk.episodes=0: expected a positive integer
"""

from __future__ import annotations

import dataclasses
import math
import re
import typing
from collections.abc import Callable

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import ConfigKeyError, MissingMandatoryValue, OmegaConfBaseException

MAX_EPISODES = 100_000  # per command: days of rollouts on any machine, and far below what exhausts memory


def setting(default, expected: str, ok: Callable[[object], bool] = lambda value: True):
    """A dataclass field with its default, what it accepts in words (the error says it) and the check itself."""
    factory = {"default_factory": lambda: list(default)} if isinstance(default, list) else {"default": default}
    return dataclasses.field(metadata={"expected": expected, "ok": ok}, **factory)


def at_least(low: int, high: int | None = None) -> Callable[[object], bool]:
    """An integer (not a bool) in ``[low, high]``."""
    return lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= low and (high is None or v <= high)


def optional(check: Callable[[object], bool]) -> Callable[[object], bool]:
    return lambda v: v is None or check(v)


def one_of(*choices) -> Callable[[object], bool]:
    return lambda v: v in choices


def finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def list_of(check: Callable[[object], bool]) -> Callable[[object], bool]:
    """A non-empty list whose every item passes ``check``."""
    return lambda v: bool(v) and all(check(x) for x in v)


def validated(schema: type, node, prefix: str = ""):
    """``node`` (a mapping or DictConfig) as an instance of the dataclass ``schema``, its missing keys at their
    defaults: ValueError (one line, keys named from ``prefix``) for an unknown key, a value of the wrong type or one
    that its field's check refuses."""
    base = _writable(OmegaConf.structured(schema))  # frozen dataclasses give read-only nodes
    try:
        value = OmegaConf.to_object(OmegaConf.merge(base, node))
    except ConfigKeyError as exc:
        key = exc.full_key or "?"
        raise ValueError(f"{prefix}{key}: unknown setting (expected one of {', '.join(_fields_at(schema, key))})") from None
    except MissingMandatoryValue as exc:
        raise ValueError(f"{prefix}{exc.full_key}: missing (expected {_expected(schema, exc.full_key)})") from None
    except OmegaConfBaseException as exc:
        key = re.sub(r"\[\d+\]$", "", exc.full_key or "")
        raw = OmegaConf.select(OmegaConf.create(node) if not isinstance(node, DictConfig) else node, key) if key else node
        raw = OmegaConf.to_container(raw) if OmegaConf.is_config(raw) else raw
        raise ValueError(f"{prefix}{key}={raw!r}: expected {_expected(schema, key)}") from None
    _check(value, prefix)
    return value


def _check(value, prefix: str) -> None:
    for f in dataclasses.fields(value):
        item = getattr(value, f.name)
        if dataclasses.is_dataclass(item):
            _check(item, f"{prefix}{f.name}.")
        elif "ok" in f.metadata and not f.metadata["ok"](item):
            raise ValueError(f"{prefix}{f.name}={item!r}: expected {f.metadata['expected']}")
    # a schema's checks of one setting against another: (name, value, expected, ok) from its related_checks()
    for name, item, expected, ok in getattr(value, "related_checks", lambda: ())():
        if not ok:
            raise ValueError(f"{prefix}{name}={item!r}: expected {expected}")


def _schema_at(schema: type, path: list[str]) -> type | None:
    """The dataclass at ``path`` (field names) inside ``schema``, None where there is none."""
    for part in path:
        schema = typing.get_type_hints(schema).get(part)
        if not dataclasses.is_dataclass(schema):
            return None
    return schema


def _expected(schema: type, key: str) -> str:
    *path, name = key.split(".")
    parent = _schema_at(schema, path) if key else None
    f = next((f for f in dataclasses.fields(parent) if f.name == name), None) if parent else None
    return f.metadata.get("expected", "a value of its type") if f is not None else f"the settings of {schema.__name__}"


def _fields_at(schema: type, key: str) -> list[str]:
    parent = _schema_at(schema, key.split(".")[:-1])
    return [f.name for f in dataclasses.fields(parent)] if parent is not None else []


def _writable(node: DictConfig) -> DictConfig:
    OmegaConf.set_readonly(node, False)
    for key in node:
        child = node._get_node(key)
        if isinstance(child, DictConfig):
            _writable(child)
    return node
