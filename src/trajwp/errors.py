"""Errors raised for a user's mistake (bad file, field or value).

The command line turns a :class:`TrajwpError` into a one-line message and a non-zero exit, without a
traceback; anything else is a bug and keeps its traceback.
"""

import dataclasses
import math
import numbers


class TrajwpError(Exception):
    """A user-facing error whose message names the file, field or value at fault."""


class SceneError(TrajwpError):
    """A scene or mesh file that is missing, corrupt, or has no floor where one is expected."""


class NavigationError(TrajwpError):
    """A position off the navigable space, an unknown action, or an episode that is already over."""


class ObservationError(TrajwpError):
    """An observation that cannot be used: NaN or negative depth, a panorama of the wrong shape."""


def require(condition: bool, owner: str, field: str, value: object, rule: str) -> None:
    """Config validation: raise a :class:`TrajwpError` naming ``owner.field``, the rule and the value."""
    if not condition:
        raise TrajwpError(f"{owner}.{field} must be {rule}, got {value!r}")


def require_finite_fields(config: object) -> None:
    """Config validation of a whole dataclass: every float it holds (in tuples and lists too) is finite.

    Called first in a config's ``__post_init__``, so that ``lr: .inf`` or ``weight_decay: .nan`` is refused
    at construction, named, before any rule compares it (NaN fails every comparison, inf passes ``> 0``).
    Nested config dataclasses check their own fields.

    Raises:
        TrajwpError: the first non-finite value, named ``Owner.field`` (``Owner.field[1]`` in a tuple).
    """
    owner = type(config).__name__
    for field in dataclasses.fields(config):  # type: ignore[arg-type]
        for where, value in _floats(getattr(config, field.name), field.name):
            if not math.isfinite(value):
                raise TrajwpError(f"{owner}.{where} must be a finite number, got {value!r}")


def _floats(value: object, where: str):
    """(name, value) of every float in ``value``: itself, or the items of a tuple or list, recursively."""
    if isinstance(value, numbers.Real) and not isinstance(value, numbers.Integral):  # numpy's floats too
        yield where, float(value)
    elif isinstance(value, (tuple, list)):
        for index, item in enumerate(value):
            yield from _floats(item, f"{where}[{index}]")


MAX_SEED = 2**32 - 1  # numpy's SeedSequence and torch's manual_seed both take [0, 2**32)


def require_seed(owner: str, seed: object, name: str = "seed") -> None:
    """Config validation of a random seed (the field ``name``): an integer in [0, :data:`MAX_SEED`]."""
    require(
        isinstance(seed, int) and not isinstance(seed, bool) and 0 <= seed <= MAX_SEED,
        owner,
        name,
        seed,
        f"an integer in [0, {MAX_SEED}]",
    )
