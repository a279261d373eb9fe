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
    "round table",
    "pillar",
    "armchair",
    "stool",
    "ottoman",
    "box",
    "bin",
    "lamp",
    "kitchen island",
    "railing",
    "partition",
    "threshold",
    "painting",
    "mirror",
    "clock",
    "radiator",
    "dresser",
    "wardrobe",
    "nightstand",
    "stove",
    "washing machine",
    "fireplace",
    "piano",
    "coat rack",
    "suitcase",
    "laundry basket",
    "umbrella stand",
    "vase",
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
    "round table": SurfaceStyle((150, 100, 55), "brown", Texture.STRIPES),
    "pillar": SurfaceStyle((215, 210, 200), "white", Texture.PLAIN),
    "armchair": SurfaceStyle((90, 120, 90), "green", Texture.SPECKLE),
    "stool": SurfaceStyle((120, 80, 40), "brown", Texture.STRIPES),
    "ottoman": SurfaceStyle((120, 60, 60), "maroon", Texture.SPECKLE),
    "box": SurfaceStyle((190, 150, 100), "tan", Texture.PLAIN),
    "bin": SurfaceStyle((80, 80, 85), "gray", Texture.PLAIN),
    "lamp": SurfaceStyle((240, 225, 180), "ivory", Texture.PLAIN),
    "kitchen island": SurfaceStyle((230, 230, 225), "white", Texture.GRID),
    "railing": SurfaceStyle((60, 60, 60), "black", Texture.PLAIN),
    "partition": SurfaceStyle((200, 195, 185), "beige", Texture.PLAIN),
    "threshold": SurfaceStyle((120, 100, 80), "brown", Texture.STRIPES),
    "painting": SurfaceStyle((200, 120, 60), "orange", Texture.CHECKER),
    "mirror": SurfaceStyle((210, 225, 235), "silver", Texture.PLAIN),
    "clock": SurfaceStyle((245, 245, 245), "white", Texture.PLAIN),
    "radiator": SurfaceStyle((235, 235, 235), "white", Texture.GRID),
    "dresser": SurfaceStyle((150, 100, 60), "brown", Texture.STRIPES),
    "wardrobe": SurfaceStyle((230, 220, 200), "cream", Texture.STRIPES),
    "nightstand": SurfaceStyle((120, 80, 50), "brown", Texture.STRIPES),
    "stove": SurfaceStyle((40, 40, 40), "black", Texture.PLAIN),
    "washing machine": SurfaceStyle((245, 245, 245), "white", Texture.PLAIN),
    "fireplace": SurfaceStyle((160, 70, 50), "red", Texture.CHECKER),
    "piano": SurfaceStyle((20, 20, 20), "black", Texture.PLAIN),
    "coat rack": SurfaceStyle((100, 70, 40), "brown", Texture.STRIPES),
    "suitcase": SurfaceStyle((40, 70, 140), "blue", Texture.PLAIN),
    "laundry basket": SurfaceStyle((210, 190, 150), "beige", Texture.GRID),
    "umbrella stand": SurfaceStyle((60, 60, 60), "black", Texture.PLAIN),
    "vase": SurfaceStyle((30, 100, 160), "blue", Texture.PLAIN),
}

# Materials a surface texture reads as (what an instruction may call a piece: "the wooden table").
TEXTURE_MATERIALS: dict[Texture, tuple[str, ...]] = {
    Texture.PLAIN: (
        "metal", "plastic", "painted", "ceramic", "lacquered", "glossy", "steel", "chrome", "enamel",
        "porcelain", "aluminum", "matte",
    ),
    Texture.STRIPES: (
        "wooden", "oak", "walnut", "pine", "teak", "bamboo", "cherry", "maple", "mahogany", "birch", "cedar",
        "timber",
    ),
    Texture.CHECKER: ("tiled", "checkered", "patterned", "mosaic", "plaid"),
    Texture.SPECKLE: (
        "fabric", "velvet", "linen", "woolen", "leather", "upholstered", "suede", "cotton", "tweed", "corduroy",
        "felt", "plush",
    ),
    Texture.GRID: ("wicker", "rattan", "slatted", "woven", "latticed", "cane", "mesh", "paneled"),
}  # fmt: skip

# Colours a ``cluttered`` scene draws each piece of furniture from: (RGB, the name an instruction says).
FURNITURE_COLOURS: tuple[tuple[tuple[int, int, int], str], ...] = (
    ((245, 245, 245), "white"),
    ((25, 25, 28), "black"),
    ((128, 128, 136), "gray"),
    ((200, 40, 40), "red"),
    ((40, 70, 200), "blue"),
    ((40, 150, 60), "green"),
    ((240, 210, 50), "yellow"),
    ((240, 140, 30), "orange"),
    ((130, 50, 160), "purple"),
    ((240, 150, 190), "pink"),
    ((120, 75, 40), "brown"),
    ((215, 190, 150), "beige"),
    ((245, 235, 210), "cream"),
    ((25, 35, 90), "navy"),
    ((30, 140, 140), "teal"),
    ((110, 120, 40), "olive"),
    ((120, 20, 40), "maroon"),
    ((190, 160, 120), "tan"),
    ((190, 190, 200), "silver"),
    ((210, 170, 50), "golden"),
    ((250, 245, 225), "ivory"),
    ((60, 210, 200), "turquoise"),
    ((190, 170, 225), "lavender"),
    ((60, 60, 66), "charcoal"),
    ((220, 20, 60), "crimson"),
    ((130, 30, 50), "burgundy"),
    ((220, 180, 40), "mustard"),
    ((160, 230, 190), "mint"),
    ((250, 190, 150), "peach"),
    ((250, 120, 100), "coral"),
    ((190, 180, 130), "khaki"),
    ((140, 200, 240), "sky blue"),
    ((180, 80, 40), "rust"),
    ((220, 200, 160), "sand"),
    ((110, 40, 90), "plum"),
    ((60, 40, 130), "indigo"),
    ((20, 130, 80), "emerald"),
    ((0, 160, 110), "jade"),
    ((240, 170, 0), "amber"),
    ((185, 110, 60), "copper"),
    ((140, 100, 50), "bronze"),
    ((200, 160, 220), "lilac"),
    ((220, 30, 160), "magenta"),
    ((250, 35, 0), "scarlet"),
    ((250, 130, 115), "salmon"),
    ((110, 125, 145), "slate"),
    ((100, 230, 240), "aqua"),
    ((150, 220, 50), "lime"),
    ((200, 150, 200), "mauve"),
    ((200, 120, 30), "ochre"),
    ((170, 150, 130), "taupe"),
    ((60, 40, 30), "espresso"),
)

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
