"""Evenly spread subsets of a list: a split's episodes come scene by scene and a shard folder's samples
shard by shard, so the first N of either may all be one scene's."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TypeVar

import numpy as np

Item = TypeVar("Item")


def evenly_spaced(items: Sequence[Item], count: int) -> list[Item]:
    """``count`` of ``items`` evenly spaced over it, the first and the last among them (all of them when
    ``count`` is not smaller than the list)."""
    if count >= len(items):
        return list(items)
    return [items[i] for i in np.linspace(0, len(items) - 1, max(count, 0)).round().astype(int)]
