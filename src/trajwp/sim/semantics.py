"""Object categories, room types and their colours and textures.

Category ids are stable: 0 is "unknown" (no semantics, or nothing hit), then the structural
categories, then the furniture. Structural surfaces (floor, wall, ceiling) take their colour from the
room type, so RGB tells a kitchen from a bedroom; furniture takes the colour of its category, with a
colour name that instructions can say ("the gray sofa").
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

ROOM_TYPES: tuple[str, ...] = (
    "bedroom",
    "bathroom",
    "kitchen",
    "living room",
    "dining room",
    "office",
    "hallway",
)

STRUCTURE_CATEGORIES: tuple[str, ...] = ("floor", "wall", "ceiling")
FURNITURE_CATEGORIES: tuple[str, ...] = (
    "bed",
    "sofa",
    "table",
    "chair",
    "fridge",
    "counter",
    "toilet",
    "bathtub",
    "sink",
    "desk",
    "shelf",
    "plant",
    "tv stand",
    "rug",
    "bench",
    "low wall",
)
CATEGORIES: tuple[str, ...] = ("unknown", *STRUCTURE_CATEGORIES, *FURNITURE_CATEGORIES)
CATEGORY_ID: dict[str, int] = {name: i for i, name in enumerate(CATEGORIES)}


class Texture(IntEnum):
    """Procedural surface patterns the renderer modulates a colour with (world-space, metres)."""

    PLAIN = 0
    STRIPES = 1  # wood planks, 0.2 m period
    CHECKER = 2  # tiles, 0.3 m squares
    SPECKLE = 3  # fabric and carpet
    GRID = 4  # shelving and panels


@dataclass(frozen=True)
class SurfaceStyle:
    """A colour (RGB uint8), its name as an instruction would say it, and a texture."""

    rgb: tuple[int, int, int]
    colour_name: str
    texture: Texture


FURNITURE_STYLE: dict[str, SurfaceStyle] = {
    "bed": SurfaceStyle((70, 110, 200), "blue", Texture.SPECKLE),
    "sofa": SurfaceStyle((128, 128, 136), "gray", Texture.SPECKLE),
    "table": SurfaceStyle((140, 90, 45), "brown", Texture.STRIPES),
    "chair": SurfaceStyle((200, 60, 50), "red", Texture.PLAIN),
    "fridge": SurfaceStyle((235, 235, 240), "white", Texture.PLAIN),
    "counter": SurfaceStyle((60, 60, 66), "black", Texture.GRID),
    "toilet": SurfaceStyle((250, 250, 245), "white", Texture.PLAIN),
    "bathtub": SurfaceStyle((175, 215, 235), "light blue", Texture.PLAIN),
    "sink": SurfaceStyle((190, 190, 200), "silver", Texture.PLAIN),
    "desk": SurfaceStyle((215, 175, 110), "beige", Texture.STRIPES),
    "shelf": SurfaceStyle((110, 70, 40), "dark brown", Texture.GRID),
    "plant": SurfaceStyle((40, 150, 60), "green", Texture.SPECKLE),
    "tv stand": SurfaceStyle((30, 30, 30), "black", Texture.PLAIN),
    "rug": SurfaceStyle((160, 40, 120), "purple", Texture.CHECKER),
    "bench": SurfaceStyle((230, 140, 30), "orange", Texture.STRIPES),
    "low wall": SurfaceStyle((150, 120, 100), "stone", Texture.GRID),
}

# Per room type: wall, floor and ceiling styles.
ROOM_STYLE: dict[str, dict[str, SurfaceStyle]] = {
    "bedroom": {
        "wall": SurfaceStyle((200, 180, 220), "lavender", Texture.PLAIN),
        "floor": SurfaceStyle((170, 120, 70), "wooden", Texture.STRIPES),
    },
    "bathroom": {
        "wall": SurfaceStyle((180, 225, 230), "pale blue", Texture.CHECKER),
        "floor": SurfaceStyle((225, 225, 225), "white tiled", Texture.CHECKER),
    },
    "kitchen": {
        "wall": SurfaceStyle((240, 225, 150), "yellow", Texture.PLAIN),
        "floor": SurfaceStyle((150, 150, 150), "gray tiled", Texture.CHECKER),
    },
    "living room": {
        "wall": SurfaceStyle((230, 215, 195), "cream", Texture.PLAIN),
        "floor": SurfaceStyle((130, 85, 50), "dark wooden", Texture.STRIPES),
    },
    "dining room": {
        "wall": SurfaceStyle((215, 165, 140), "terracotta", Texture.PLAIN),
        "floor": SurfaceStyle((190, 150, 100), "oak", Texture.STRIPES),
    },
    "office": {
        "wall": SurfaceStyle((190, 215, 185), "sage", Texture.PLAIN),
        "floor": SurfaceStyle((95, 100, 120), "carpeted", Texture.SPECKLE),
    },
    "hallway": {
        "wall": SurfaceStyle((235, 235, 230), "white", Texture.PLAIN),
        "floor": SurfaceStyle((180, 165, 140), "stone", Texture.CHECKER),
    },
}
CEILING_STYLE = SurfaceStyle((245, 245, 245), "white", Texture.PLAIN)
UNKNOWN_STYLE = SurfaceStyle((160, 160, 160), "gray", Texture.PLAIN)


def surface_style(category: str, room_type: str | None) -> SurfaceStyle:
    """The style of a surface of ``category`` in a room of ``room_type`` (None: outside any room)."""
    if category == "ceiling":
        return CEILING_STYLE
    if category in ("wall", "floor"):
        return ROOM_STYLE[room_type][category] if room_type in ROOM_STYLE else UNKNOWN_STYLE
    return FURNITURE_STYLE.get(category, UNKNOWN_STYLE)
