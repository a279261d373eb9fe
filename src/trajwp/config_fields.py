"""Config dataclasses from JSON / YAML mappings, every field checked against its annotation.

The config dataclasses validate their values at construction (``horizon > 0``); this module makes sure
a value read from a user's file has the field's type first (``horizon: "twelve"`` or ``12.5``,
``lr: [1, 2]``, ``lr: .inf``: a float must be finite), and names the field, so that no wrong type
reaches the arithmetic as a traceback.
Where a file is involved, :func:`config_in_file` prefixes its path to the message.
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Literal, Union, get_args, get_origin

from trajwp.errors import TrajwpError


def config_from_json(cls: type, data: Any, section: str | None = None) -> Any:
    """A config dataclass from a (partial) mapping; missing fields keep their defaults, nested
    dataclasses come from nested mappings, lists become tuples where the field is a tuple.

    Raises:
        TrajwpError: not a mapping, an unknown field, or a value of the wrong type (named with its
            section, e.g. ``TWPConfig.guidance.steps``), or one that fails the class's validation.
    """
    section = section or cls.__name__
    if not isinstance(data, dict):
        raise TrajwpError(f"{section} must be a mapping of its fields, got {data!r}")
    hints = typing.get_type_hints(cls)
    known = {f.name for f in dataclasses.fields(cls) if f.init}
    kwargs = {}
    for key, value in data.items():
        if key not in known:
            raise TrajwpError(f"{section}: unknown field {key!r} (known: {', '.join(sorted(known))})")
        kwargs[key] = field_value(hints[key], value, f"{section}.{key}")
    return cls(**kwargs)


def field_value(hint: Any, value: Any, where: str) -> Any:
    """``value`` as the annotation ``hint`` wants it (an int for a float field becomes a float, a list
    for a tuple field a tuple).

    Raises:
        TrajwpError: ``value`` is not of that type, naming ``where``.
    """
    origin, args = get_origin(hint), get_args(hint)
    if hint is Any:
        return value
    if dataclasses.is_dataclass(hint):
        return value if isinstance(value, hint) else config_from_json(hint, value, where)
    if origin in (Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        if float in args and isinstance(value, float) and not math.isfinite(value):
            raise TrajwpError(f"{where} must be a finite number, got {value!r}")
        for option in (a for a in args if a is not type(None)):
            try:
                return field_value(option, value, where)
            except TrajwpError:
                continue
        raise TrajwpError(f"{where} must be {describe(hint)}, got {value!r}")
    if origin is Literal:
        if value in args and type(value) in {type(a) for a in args}:
            return value
        raise TrajwpError(f"{where} must be one of {', '.join(map(repr, args))}, got {value!r}")
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise TrajwpError(f"{where} must be a list, got {value!r}")
        if origin is tuple and not (len(args) == 2 and args[1] is Ellipsis):
            if args and len(value) != len(args):
                raise TrajwpError(f"{where} must be a list of {len(args)} values, got {value!r}")
            items = [field_value(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=False))]
            return tuple(items) if args else tuple(value)
        item = args[0] if args else Any
        items = [field_value(item, v, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            raise TrajwpError(f"{where} must be a mapping, got {value!r}")
        return value
    if hint is bool:
        if isinstance(value, bool):
            return value
    elif hint is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif hint is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if not math.isfinite(value):  # YAML's .inf / .nan, JSON's Infinity / NaN
                raise TrajwpError(f"{where} must be a finite number, got {value!r}")
            return float(value)
    elif hint is str:
        if isinstance(value, str):
            return value
    elif isinstance(hint, type):
        if isinstance(value, hint):
            return value
    else:
        return value
    raise TrajwpError(f"{where} must be {describe(hint)}, got {value!r}")


def describe(hint: Any) -> str:
    """An annotation in words: ``int | None`` -> "an integer or null"."""
    names = {bool: "true or false", int: "an integer", float: "a number", str: "a string", type(None): "null"}
    if hint in names:
        return names[hint]
    origin, args = get_origin(hint), get_args(hint)
    if origin in (Union, types.UnionType):
        return " or ".join(describe(a) for a in args)
    if origin is Literal:
        return "one of " + ", ".join(map(repr, args))
    if origin in (tuple, list):
        return "a list"
    if dataclasses.is_dataclass(hint):
        return f"a mapping of {hint.__name__} fields"
    return getattr(hint, "__name__", str(hint))


@contextmanager
def config_in_file(path: str | Path | None) -> Iterator[None]:
    """Prefix a config error raised in the block with the file it came from."""
    try:
        yield
    except TrajwpError as exc:
        if path is None or str(exc).startswith(str(path)):
            raise
        raise TrajwpError(f"{path}: {exc}") from exc


def config_to_json(config: Any) -> dict[str, Any]:
    """A config as its JSON reads back (tuples as lists), so a saved one compares equal to it."""
    return json.loads(json.dumps(dataclasses.asdict(config)))
