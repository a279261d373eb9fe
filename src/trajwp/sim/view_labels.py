"""What each view of a panorama holds, read from its semantic render: the labels a view encoder learns
and the privileged node features of the navigator's diagnosis.

A view's labels are a multi-hot vector over :data:`CONCEPTS`, grouped as :data:`LABEL_GROUPS`: the
categories of the objects it sees, their colours and materials (as an instruction names them: "the tan
aluminum storage box"), the types of the rooms it sees, and those rooms' wall colours and floors ("the
study with the sage walls"). An object is seen when it covers at least :data:`MIN_VIEW_SHARE` of the
view's pixels. The view's dominant room (the room whose objects cover most of its pixels) is the
single-label target :func:`dominant_rooms` gives.
"""

from __future__ import annotations

import functools
import math
import re

import numpy as np

from trajwp.sim.scene import Scene
from trajwp.sim.semantics import (
    CATEGORIES,
    FURNITURE_COLOURS,
    FURNITURE_STYLE,
    ROOM_STYLE,
    ROOM_TYPES,
    TEXTURE_MATERIALS,
)

MIN_VIEW_SHARE = 0.005  # of a view's pixels, for an object to count as seen in it

LABEL_GROUPS: dict[str, tuple[str, ...]] = {
    "category": CATEGORIES[1:],
    "colour": tuple(
        sorted({name for _, name in FURNITURE_COLOURS} | {s.colour_name for s in FURNITURE_STYLE.values()})
    ),
    "material": tuple(sorted({m for names in TEXTURE_MATERIALS.values() for m in names})),
    "room": ROOM_TYPES,
    "wall": tuple(sorted({style["wall"].colour_name for style in ROOM_STYLE.values()})),
    "floor": tuple(sorted({style["floor"].colour_name for style in ROOM_STYLE.values()})),
}
CONCEPTS: tuple[str, ...] = tuple(f"{group}:{name}" for group, names in LABEL_GROUPS.items() for name in names)
CONCEPT_INDEX: dict[str, int] = {concept: i for i, concept in enumerate(CONCEPTS)}
GROUP_SLICES: dict[str, slice] = {
    group: slice(CONCEPT_INDEX[f"{group}:{names[0]}"], CONCEPT_INDEX[f"{group}:{names[-1]}"] + 1)
    for group, names in LABEL_GROUPS.items()
}


def object_concepts(scene: Scene) -> np.ndarray:
    """(max_id + 1, len(CONCEPTS)) bool: the concepts each object id stands for (row 0: nothing).

    A piece of furniture gives its category, its colour (its own, or its category's) and its material;
    every object of a room gives the room's type; a wall or floor of a typed room its wall colour or floor.
    """
    table = np.zeros((max(scene.objects, default=0) + 1, len(CONCEPTS)), bool)
    room_type = {room.id: room.type for room in scene.rooms}
    for obj in scene.objects.values():
        row = table[obj.id]
        names = [f"category:{obj.category}"]
        colour = obj.colour or (FURNITURE_STYLE[obj.category].colour_name if obj.category in FURNITURE_STYLE else None)
        names += [f"colour:{colour}"] if colour else []
        names += [f"material:{obj.material}"] if obj.material else []
        kind = room_type.get(obj.room)
        if kind is not None:
            names.append(f"room:{kind}")
            if obj.category in ("wall", "floor") and kind in ROOM_STYLE:
                names.append(f"{obj.category}:{ROOM_STYLE[kind][obj.category].colour_name}")
        for name in names:
            if name in CONCEPT_INDEX:
                row[CONCEPT_INDEX[name]] = True
    return table


def _pixel_counts(semantic: np.ndarray, objects: int) -> np.ndarray:
    """(V, objects) pixels of each object id in each view of a (V, N, N) semantic render."""
    views = semantic.shape[0]
    ids = np.asarray(semantic, np.int64).reshape(views, -1)
    if ids.size and (ids.min() < 0 or ids.max() >= objects):
        raise ValueError(f"semantic ids in [{ids.min()}, {ids.max()}] outside the scene's objects [0, {objects - 1}]")
    offsets = (np.arange(views) * objects)[:, None]
    return np.bincount((ids + offsets).ravel(), minlength=views * objects).reshape(views, objects)


def view_labels(semantic: np.ndarray, concepts: np.ndarray) -> np.ndarray:
    """(V, len(CONCEPTS)) float32 multi-hot labels of a (V, N, N) semantic render, with ``concepts``
    from :func:`object_concepts` of the rendered scene."""
    counts = _pixel_counts(semantic, len(concepts))
    seen = counts >= MIN_VIEW_SHARE * semantic[0].size
    seen[:, 0] = False  # nothing hit
    return (seen.astype(np.float32) @ concepts.astype(np.float32) > 0).astype(np.float32)


def near_view_labels(
    semantic: np.ndarray, depth: np.ndarray, concepts: np.ndarray, radius: float, hfov_deg: float
) -> np.ndarray:
    """(V, len(CONCEPTS)) float32 multi-hot labels of what each view sees within ``radius`` metres of the
    agent along the floor: the :func:`view_labels` of a (V, N, N) semantic render with every pixel whose
    horizontal distance is beyond ``radius`` taken as nothing hit. A pixel's horizontal distance is its
    depth (metres along the optical axis, 0 where nothing was hit: the (V, N, N) ``depth``) times the
    length of its ray's horizontal part (square views of ``hfov_deg``). The object beside the agent
    ("stop beside the green ottoman") is in them; one across the room is not. The share that makes an
    object seen is of the whole view's pixels, as in :func:`view_labels`.

    Raises:
        ValueError: the two renders' shapes differ, they are not square views, or ``radius`` is not > 0."""
    if semantic.shape != depth.shape or semantic.ndim != 3 or semantic.shape[1] != semantic.shape[2]:
        raise ValueError(f"semantic render {semantic.shape} and depth {depth.shape}: not the same (V, N, N) views")
    if not radius > 0:
        raise ValueError(f"near radius {radius} m: must be > 0")
    side = semantic.shape[1]
    half = math.tan(math.radians(hfov_deg) / 2.0)
    across = ((np.arange(side) + 0.5) / side * 2.0 - 1.0) * half  # each column's ray, x per metre of depth
    horizontal = np.asarray(depth) * np.sqrt(1.0 + across**2)[None, None, :]
    near = np.where(horizontal <= radius, semantic, 0)
    return view_labels(near, concepts)


def dominant_rooms(semantic: np.ndarray, concepts: np.ndarray) -> np.ndarray:
    """(V,) int64 index into ``LABEL_GROUPS["room"]`` of the room type covering most of each view's
    pixels, -1 where no room's objects are seen."""
    counts = _pixel_counts(semantic, len(concepts)).astype(np.float64)
    rooms = concepts[:, GROUP_SLICES["room"]].astype(np.float64)
    per_room = counts[:, 1:] @ rooms[1:]
    best = per_room.argmax(axis=1)
    return np.where(per_room.max(axis=1) > 0, best, -1).astype(np.int64)


def concept_phrase(concept: str) -> str:
    """The words a concept is named by ("category:tv stand" -> "tv stand")."""
    return concept.split(":", 1)[1]


def _named_phrases() -> list[tuple[list[int], re.Pattern[str]]]:
    """Each concept name's pattern with the concepts it names (the same words may name several:
    "cream", a colour and a wall colour), longest names first: a name inside a longer one ("kitchen"
    in "kitchen island") is read only where the longer one does not cover it."""
    named: dict[str, list[int]] = {}
    for index, concept in enumerate(CONCEPTS):
        named.setdefault(concept_phrase(concept), []).append(index)
    longest_first = sorted(named.items(), key=lambda item: -len(item[0]))
    return [(indices, re.compile(rf"\b{re.escape(name)}\b")) for name, indices in longest_first]


_PHRASES = _named_phrases()


def mentioned_concepts(instruction: str) -> np.ndarray:
    """(len(CONCEPTS),) float32: 1 where the instruction names the concept by its own name (whole words,
    any case), as a text encoder that knows the concepts' names would read it; synonyms ("couch") are
    left to the navigator's learned text encoder. Each word counts for the longest name it is part
    of: "the kitchen island" names the island, not the kitchen."""
    text = instruction.lower()
    found = np.zeros(len(CONCEPTS), np.float32)
    for indices, phrase in _PHRASES:
        if phrase.search(text):
            found[indices] = 1.0
            text = phrase.sub(lambda match: " " * len(match.group()), text)
    return found


_SENTENCE_END = re.compile(r"[.!?]+")


@functools.lru_cache(maxsize=65536)  # the navigator asks again for every batch the instruction is in
def sentence_mentions(instruction: str, sentences: int) -> np.ndarray:
    """(sentences, len(CONCEPTS)) float32, read-only: the concepts each of the instruction's last
    ``sentences`` sentences names (:func:`mentioned_concepts` of each), the last sentence (where the
    instruction says where to stop) in row 0, the one before it in row 1; rows past the instruction's
    first sentence are zeros. Sentences end at ".", "!" or "?"."""
    sentence_texts = [text for text in _SENTENCE_END.split(instruction) if text.strip()]
    found = np.zeros((sentences, len(CONCEPTS)), np.float32)
    for row, text in enumerate(reversed(sentence_texts[-sentences:])):
        found[row] = mentioned_concepts(text)
    found.flags.writeable = False
    return found
