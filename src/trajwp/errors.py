"""Errors raised for a user's mistake (bad file, field or value).

The command line turns a :class:`TrajwpError` into a one-line message and a non-zero exit, without a
traceback; anything else is a bug and keeps its traceback.
"""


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


MAX_SEED = 2**32 - 1  # numpy's SeedSequence and torch's manual_seed both take [0, 2**32)


def require_seed(owner: str, seed: object) -> None:
    """Config validation of a random seed: an integer in [0, :data:`MAX_SEED`]."""
    require(
        isinstance(seed, int) and not isinstance(seed, bool) and 0 <= seed <= MAX_SEED,
        owner,
        "seed",
        seed,
        f"an integer in [0, {MAX_SEED}]",
    )
