"""Instructions generated from a path and its scene, shaped after R2R's.

A path is cut into legs where it turns (a heading change over 30°). An instruction says how to set off
(turn left / right / around), then, leg by leg, the turn, the room left or entered (through a doorway
or an open-plan opening) and at most one landmark passed (on which side), and where to stop ("stop next
to the small red ottoman"), keeping R2R's length (about 26 words) by dropping the least informative
clauses first. Landmarks are named by category (or a synonym) with attributes drawn from what the
scene holds: the object's colour and material, its size against its category's, round shapes, and where
it stands in its room (a corner, the middle, against a wall); rooms by type (or a synonym), sometimes by
their walls' colour or their floor. Every clause has many templates, verbs and spatial relations, and
each instruction of a path draws its own, so wording varies as between R2R's three annotators.
:meth:`InstructionGenerator.describe_with_mentions` returns, with the text, what every landmark phrase
refers to, so a test can check each is where the instruction says.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from trajwp.geometry import heading_towards, wrap_angle
from trajwp.sim.furniture import ROUND_CATEGORIES
from trajwp.sim.scene import Room, Scene
from trajwp.sim.semantics import FURNITURE_STYLE, ROOM_STYLE

_STRAIGHT = math.radians(30.0)
_AROUND = math.radians(135.0)
# What the same seed writes: bumped when a change rewords instructions (2: sequence words where they belong,
# no word twice in a row), so that a dataset generated before is not taken for this one's.
INSTRUCTIONS_VERSION = "instructions-2"
LANDMARK_DISTANCE = 1.0  # metres from the path segment to the object's footprint
STOP_DISTANCE = 2.0  # metres from the goal to the object it names
_MAX_CLAUSES = 3  # besides the stop: R2R's instructions are two or three short sentences
_STAIR_RISE = 0.5  # metres of height over one path segment that make it a climb
_STOREY = 1.5  # metres: a landmark more than this below or above a point is on another storey

CATEGORY_WORDS: dict[str, tuple[str, ...]] = {
    "bed": ("bed", "double bed", "mattress", "queen bed", "king size bed"),
    "sofa": ("sofa", "couch", "settee", "loveseat", "sectional", "davenport", "chesterfield", "divan"),
    "table": ("table", "coffee table", "side table", "dining table", "tabletop", "end table", "console table"),
    "round table": ("round table", "circular table", "pedestal table"),
    "chair": ("chair", "seat", "dining chair", "wooden chair", "kitchen chair"),
    "fridge": ("fridge", "refrigerator", "freezer"),
    "counter": ("counter", "countertop", "worktop", "kitchen cabinets", "kitchen counter", "cupboards"),
    "toilet": ("toilet", "commode", "lavatory bowl", "loo"),
    "bathtub": ("bathtub", "tub", "bath"),
    "sink": ("sink", "basin", "washbasin", "vanity"),
    "desk": ("desk", "writing desk", "workstation", "computer desk", "work table"),
    "shelf": ("shelf", "bookshelf", "bookcase", "shelving unit", "cabinet", "shelves", "display rack"),
    "plant": ("plant", "potted plant", "houseplant", "fern", "ficus", "greenery", "potted tree", "palm"),
    "tv stand": ("tv stand", "television stand", "media console", "tv cabinet"),
    "bench": ("bench", "long bench", "padded bench", "seating bench"),
    "low wall": ("low wall", "half wall", "knee wall", "stone divider"),
    "pillar": ("pillar", "column", "post", "support beam"),
    "armchair": ("armchair", "recliner", "lounge chair", "easy chair"),
    "stool": ("stool", "bar stool", "footstool"),
    "ottoman": ("ottoman", "pouf", "hassock"),
    "box": ("box", "cardboard box", "crate", "carton", "package", "storage box", "parcel"),
    "bin": ("bin", "trash can", "wastebasket", "garbage can", "bucket"),
    "lamp": ("lamp", "floor lamp", "standing lamp", "light", "lampshade", "reading lamp"),
    "kitchen island": ("kitchen island", "island", "breakfast bar"),
    "railing": ("railing", "rail", "banister", "balustrade"),
    "partition": ("partition", "divider", "screen", "half partition", "room divider"),
    "painting": ("painting", "picture", "artwork", "canvas", "framed print", "poster"),
    "mirror": ("mirror", "wall mirror", "looking glass"),
    "clock": ("clock", "wall clock"),
    "radiator": ("radiator", "heater", "heating unit"),
    "dresser": ("dresser", "chest of drawers", "bureau", "drawers"),
    "wardrobe": ("wardrobe", "closet", "armoire", "cupboard"),
    "nightstand": ("nightstand", "bedside table", "night table"),
    "stove": ("stove", "oven", "cooker", "range", "stovetop"),
    "washing machine": ("washing machine", "washer", "laundry machine"),
    "fireplace": ("fireplace", "hearth", "mantel", "mantelpiece"),
    "piano": ("piano", "upright piano", "keyboard"),
    "coat rack": ("coat rack", "coat stand", "hat stand"),
    "suitcase": ("suitcase", "luggage", "travel bag"),
    "laundry basket": ("laundry basket", "hamper", "clothes basket"),
    "umbrella stand": ("umbrella stand", "umbrella holder"),
    "vase": ("vase", "urn", "floor vase", "jar"),
}
# The only categories with a fixed shape word (the rest say "round" only when they are).
_ROUND = ROUND_CATEGORIES - {"plant", "coat rack"}  # a plant or a coat rack is not "round" in words
ROOM_WORDS: dict[str, tuple[str, ...]] = {
    "bedroom": ("bedroom", "bed room", "guest bedroom", "sleeping room", "master bedroom", "guest room"),
    "bathroom": ("bathroom", "restroom", "washroom", "bath", "powder room", "lavatory"),
    "kitchen": ("kitchen", "kitchenette", "cooking area", "galley"),
    "living room": ("living room", "lounge", "family room", "sitting room", "den", "parlor", "main room"),
    "dining room": ("dining room", "dining area", "dinette", "eating area", "dining space"),
    "office": ("office", "study", "workroom", "home office", "library", "studio"),
    "hallway": ("hallway", "hall", "corridor", "passage", "passageway", "entryway", "foyer"),
}
_NUMBERS = ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten", "eleven", "twelve")

_SET_OFF = {
    "left": (
        "turn left", "turn to your left", "make a left", "face left", "rotate left", "swing to the left",
        "look to your left", "orient yourself to the left", "spin to the left",
    ),
    "right": (
        "turn right", "turn to your right", "make a right", "face right", "rotate right", "swing to the right",
        "look to your right", "orient yourself to the right", "spin to the right",
    ),
    "around": (
        "turn around", "turn back", "face the opposite direction", "do a u-turn", "spin around",
        "reverse direction", "turn all the way around", "do an about-face",
    ),
}  # fmt: skip
_MOVE = (
    "walk forward",
    "go straight",
    "walk straight ahead",
    "head forward",
    "move ahead",
    "proceed forward",
    "continue straight",
    "keep going",
    "carry on",
    "advance",
    "walk slowly forward",
    "go directly ahead",
    "step forward",
    "move straight on",
    "head straight",
    "keep walking",
    "march forward",
    "go on ahead",
    "walk onward",
    "press on",
    "stride forward",
    "proceed straight ahead",
    "walk a couple of steps",
    "take a few steps forward",
    "go several steps ahead",
    "move along",
    "stroll forward",
)
_MOVE_FAR = (
    "walk about {n} meters",
    "go roughly {n} meters",
    "move forward {n} meters",
    "travel about {n} meters",
    "continue for nearly {n} meters",
    "walk approximately {n} meters",
)
_THROUGH_ROOM = ("through the {room}", "across the {room}", "along the {room}", "down the length of the {room}")
_EXIT = (
    "exit the {room}",
    "walk out of the {room}",
    "leave the {room}",
    "step out of the {room}",
    "depart the {room}",
    "get out of the {room}",
    "head out of the {room}",
    "make your exit from the {room}",
)
_ENTER = (
    "enter the {room}",
    "walk into the {room}",
    "go into the {room}",
    "continue into the {room}",
    "step inside the {room}",
    "head into the {room}",
    "make your way into the {room}",
    "get yourself into the {room}",
    "wander into the {room}",
    "move on to the {room}",
    "arrive in the {room}",
    "duck into the {room}",
    "venture into the {room}",
)
_THROUGH_DOOR = (
    "go through the doorway into the {room}",
    "pass through the door into the {room}",
    "walk through the entrance to the {room}",
    "cross the threshold into the {room}",
    "use the door to get into the {room}",
    "take the doorway that leads to the {room}",
)
_THROUGH_OPENING = (
    "walk through the opening into the {room}",
    "pass the wide archway into the {room}",
    "cross into the open {room}",
)
_TURN = {
    "left": (
        "turn left", "take a left", "go left", "bear left", "veer left", "hang a left", "turn slightly left",
        "pivot left", "swivel to the left", "curve left",
    ),
    "right": (
        "turn right", "take a right", "go right", "bear right", "veer right", "hang a right", "turn slightly right",
        "pivot right", "swivel to the right", "curve right",
    ),
    "around": ("turn around", "turn back around", "double back"),
}  # fmt: skip
_SHARP_TURN = (
    "make a sharp {side}",
    "turn hard {side}",
    "take a sharp {side} turn",
    "swing sharply to the {side}",
    "turn almost fully to the {side}",
)
_SLIGHT_TURN = (
    "bear slightly {side}",
    "veer a little to the {side}",
    "drift {side}",
    "angle gently to the {side}",
    "shift a bit to your {side}",
    "make a gradual {side}",
)
_PASS = (
    "walk past the {thing}",
    "go past the {thing} on your {side}",
    "pass the {thing}",
    "head toward the {thing}",
    "aim for the {thing}",
    "approach the {thing}",
    "walk by the {thing} on your {side}",
    "you will see the {thing} on your {side}",
    "notice the {thing} to your {side} as you walk",
    "curve around the {thing}",
    "keep the {thing} on your {side}",
    "move alongside the {thing}",
    "go around the {thing}",
    "stroll past the {thing} to your {side}",
    "pass by the {thing} on the {side}",
    "continue beside the {thing}",
    "skirt the {thing}",
    "walk beyond the {thing}",
    "move toward the {thing} and keep it to your {side}",
    "follow the path next to the {thing}",
    "head over to the {thing}",
    "go by the {thing} that is on your {side}",
    "walk just past the {thing}",
    "slip past the {thing}",
    "edge around the {thing}",
    "brush past the {thing}",
    "sidestep the {thing}",
    "weave around the {thing}",
    "work your way around the {thing}",
    "navigate around the {thing}",
    "keep clear of the {thing}",
    "avoid bumping into the {thing}",
    "leave the {thing} to your {side}",
    "keep the {thing} on your {side}-hand side",
)
_UP_STAIRS = (
    "go up the stairs",
    "climb the stairs",
    "head upstairs",
    "take the stairs up",
    "walk up the staircase",
    "go up the steps",
    "climb the flight of stairs to the upper floor",
    "ascend the staircase to the next level",
    "walk up to the landing and on to the second floor",
)
_DOWN_STAIRS = (
    "go down the stairs",
    "head downstairs",
    "take the stairs down",
    "walk down the staircase",
    "go down the steps",
    "descend the stairs",
    "take the flight of stairs down to the lower floor",
    "walk down past the landing to the ground floor",
    "go back down to the first level",
)
_STOP_AT = (
    "stop next to the {thing}",
    "wait by the {thing}",
    "stop in front of the {thing}",
    "stop near the {thing}",
    "halt beside the {thing}",
    "come to a stop by the {thing}",
    "wait near the {thing}",
    "stand next to the {thing}",
    "pause beside the {thing}",
    "your goal is the {thing}",
    "finish close to the {thing}",
    "stop when you reach the {thing}",
    "your destination is beside the {thing}",
    "wait right by the {thing}",
    "stop just short of the {thing}",
    "end up near the {thing}",
    "wait directly beside the {thing}",
    "stop close to the {thing}, which is your goal",
    "come to rest in front of the {thing}",
    "position yourself next to the {thing}",
    "stop facing the {thing}",
    "remain near the {thing}",
    "stop once you are alongside the {thing}",
    "come to a halt at the {thing}",
    "freeze beside the {thing}",
    "await further instructions beside the {thing}",
    "settle in next to the {thing}",
    "stop right in front of the {thing}",
    "halt as you arrive at the {thing}",
    "wait quietly beside the {thing}",
    "stop within reach of the {thing}",
    "hold your position by the {thing}",
    "finish your route at the {thing}",
    "stop beside the {thing} and wait",
)
_STOP_IN = (
    "stop in the {room}",
    "wait in the {room}",
    "stop once you are in the {room}",
    "stand inside the {room}",
    "stop as soon as you get into the {room}",
    "your goal is inside the {room}",
    "end your walk in the {room}",
    "stop somewhere in the {room}",
    "you are done once you reach the {room}",
)
_STOP_BARE = ("stop there", "stop after about {n} meters", "wait there", "halt", "that is your destination")
# Openers a sentence may start with (lower case; the sentence is capitalised after).
_OPENER = (
    "",
    "",
    "",
    "",
    "first, ",
    "now ",
    "carefully ",
    "slowly ",
    "from here, ",
    "from where you are, ",
    "okay, ",
    "next ",
    "right away ",
    "once inside, ",
    "at this point ",
    "go ahead and ",
    "please ",
    "you should ",
    "you need to ",
    "immediately ",
    "then ",
    "quickly ",
    "gently ",
    "just ",
    "again, ",
    "afterwards, ",
    "here, ",
    "eventually ",
    "finally, ",
    "soon after, ",
    "without stopping, ",
    "cautiously ",
    "steadily ",
    "briefly ",
    "directly ",
    "after a moment, ",
    "continuing on, ",
    "next up, ",
    "at that point, ",
    "moving on, ",
    "as a next step, ",
)
# Openers that follow on from something before them: never the first sentence's.
_FOLLOWING = frozenset(
    {
        "next ",
        "then ",
        "again, ",
        "afterwards, ",
        "eventually ",
        "finally, ",
        "soon after, ",
        "continuing on, ",
        "next up, ",
        "at that point, ",
        "moving on, ",
        "as a next step, ",
        "after a moment, ",
        "once inside, ",
    }
)
_JOIN = (
    ", and immediately ",
    " while heading onward, ",
    ". Once past that, ",
    ". Keep moving and ",
    " and ",
    ", then ",
    " and then ",
    ", ",
    ". Next, ",
    ". After that, ",
    ". Afterwards ",
    ". Now ",
    ". From there, ",
)
_LOCATION = {
    "corner": ("in the corner", "tucked in the corner"),
    "middle": ("in the middle of the room", "in the center of the room", "standing in the open"),
    "wall": ("against the wall", "along the wall", "by the wall"),
}
_ROOM_SIZE = {"large": ("large", "spacious", "big", "roomy", "wide"), "small": ("small", "tiny", "cramped", "little")}
_SIZE = {
    "large": ("large", "big", "huge", "wide", "massive", "bulky"),
    "small": ("small", "little", "tiny", "compact", "narrow", "mini"),
}
_HEIGHT = {"tall": ("tall", "high", "towering"), "low": ("low", "short", "squat")}
_SHADE = {"dark": ("dark", "deep"), "light": ("light", "pale", "soft"), "bright": ("bright", "vivid", "bold")}
_SHADE_WORDS = frozenset(word for words in _SHADE.values() for word in words)
_BETWEEN = (
    "walk between the {a} and the {b}",
    "go between the {a} and the {b}",
    "pass between the {a} and the {b}",
    "squeeze between the {a} and the {b}",
)


@dataclass(frozen=True)
class _Landmark:
    object_id: int
    category: str
    colour: str
    material: str | None
    centre: np.ndarray  # (x, z)
    rect: tuple[float, float, float, float]
    area: float
    height: float
    shade: str | None  # "dark" / "light" / "bright", from its RGB
    size: str | None  # "large" / "small" against its category's pieces in the scene
    tallness: str | None
    location: str | None  # "corner" / "middle" / "wall" of its room
    floor: float = 0.0  # height of the floor it stands on (its room's)


@dataclass(frozen=True)
class Mention:
    """What one phrase of an instruction refers to: ``relation`` is "pass" (segment ``segment`` of the
    path goes within ``LANDMARK_DISTANCE`` of it, on ``side``) or "stop" (the goal is within
    ``STOP_DISTANCE`` of it)."""

    phrase: str
    object_id: int
    relation: str
    segment: int
    side: str | None
    words: dict[
        str, str
    ]  # attribute -> the word used: category, colour, shade, material, size, height, shape, location


_NEUTRAL = {"white", "black", "gray", "ivory", "cream", "charcoal", "silver", "beige", "tan", "sand", "taupe"}


def shade_of(rgb: tuple[int, int, int], colour: str) -> str | None:
    """ "dark", "light" or "bright" for a chromatic colour by its HSV value and saturation; None otherwise."""
    high, low = max(rgb) / 255.0, min(rgb) / 255.0
    saturation = (high - low) / high if high > 0 else 0.0
    if colour in _NEUTRAL:
        return None
    if high < 0.45:
        return "dark"
    if saturation < 0.35 and high > 0.75:
        return "light"
    if saturation > 0.75 and high > 0.8:
        return "bright"
    return None


def _location(rect: tuple[float, float, float, float], room: Room | None) -> str | None:
    if room is None:
        return None
    x0, z0, x1, z1 = room.rect
    gap_x, gap_z = min(rect[0] - x0, x1 - rect[2]), min(rect[1] - z0, z1 - rect[3])
    if gap_x < 0.3 and gap_z < 0.3:  # walls on both axes, not two opposite walls of a narrow room
        return "corner"
    if min(gap_x, gap_z) < 0.3:
        return "wall"
    return "middle" if min(gap_x, gap_z) > 1.0 else None


def _landmarks(scene: Scene) -> list[_Landmark]:
    raw = []
    for obj in scene.objects.values():
        if obj.category not in CATEGORY_WORDS:
            continue
        lo, hi = scene.object_bounds(obj.id)
        rect = (float(lo[0]), float(lo[2]), float(hi[0]), float(hi[2]))
        raw.append((obj, rect, float(hi[1] - lo[1])))
    rooms = {room.id: room for room in scene.rooms}
    area_of = lambda r: (r[2] - r[0]) * (r[3] - r[1])  # noqa: E731
    kinds: dict[str, list[tuple[float, float]]] = {}  # category -> (area, height) of its pieces
    for obj, rect, height in raw:
        kinds.setdefault(obj.category, []).append((area_of(rect), height))
    # category -> (median area, median height), for categories with at least two pieces to compare
    medians = {c: tuple(np.median(np.array(v), axis=0)) for c, v in kinds.items() if len(v) >= 2}
    marks = []
    for obj, rect, height in raw:
        area = area_of(rect)
        size = tallness = None
        if obj.category in medians:
            median_area, median_height = medians[obj.category]
            size = "large" if area >= 1.15 * median_area else ("small" if area <= 0.85 * median_area else None)
            tallness = "tall" if height >= 1.1 * median_height else ("low" if height <= 0.9 * median_height else None)
        centre = np.array([(rect[0] + rect[2]) / 2, (rect[1] + rect[3]) / 2])
        room = rooms.get(obj.room)
        style = FURNITURE_STYLE[obj.category]
        colour = obj.colour or style.colour_name
        marks.append(
            _Landmark(
                obj.id,
                obj.category,
                colour,
                obj.material,
                centre,
                rect,
                area,
                height,
                shade_of(obj.rgb, colour),
                size,
                tallness,
                _location(rect, room),
                room.floor if room else scene.floor_height,
            )
        )
    return marks


def _on_storey(mark: _Landmark, height: float) -> bool:
    """Whether a landmark stands on the storey of a point at ``height`` (within a storey's height)."""
    return abs(mark.floor - height) < _STOREY


def _rect_distance(rect: tuple[float, float, float, float], point: np.ndarray) -> float:
    dx = max(rect[0] - point[0], 0.0, point[0] - rect[2])
    dz = max(rect[1] - point[1], 0.0, point[1] - rect[3])
    return math.hypot(dx, dz)


def segment_distances(rects: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances (metres, sampled at 9 points) from the floor segment a-b to footprint rectangles.

    Args:
        rects: (L, 4) axis-aligned rectangles (x0, z0, x1, z1).

    Returns:
        (L,) the least distance from a sample of the segment to each rectangle.
    """
    points = a + np.linspace(0.0, 1.0, 9)[:, None] * (b - a)  # (9, 2)
    rects = np.asarray(rects, dtype=np.float64).reshape(-1, 1, 4)
    dx = np.maximum(np.maximum(rects[..., 0] - points[:, 0], 0.0), points[:, 0] - rects[..., 2])
    dz = np.maximum(np.maximum(rects[..., 1] - points[:, 1], 0.0), points[:, 1] - rects[..., 3])
    return np.hypot(dx, dz).min(axis=1)


def segment_distance(rect: tuple[float, float, float, float], a: np.ndarray, b: np.ndarray) -> float:
    """:func:`segment_distances` for one rectangle."""
    return float(segment_distances(np.asarray([rect]), a, b)[0])


def _turn_word(delta: float) -> str | None:
    """Direction of a heading change (radians, + = left) in words; None for straight on."""
    if abs(delta) <= _STRAIGHT:
        return None
    if abs(delta) >= _AROUND:
        return "around"
    return "left" if delta > 0 else "right"


class InstructionGenerator:
    """Writes instructions for paths in one scene.

    Args:
        scene: the scene (rooms and objects give the words; a scan without semantics gets turns and
            distances only).
    """

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.landmarks = _landmarks(scene)
        self._rects = np.array([m.rect for m in self.landmarks], dtype=np.float64).reshape(-1, 4)

    def _room(self, point: np.ndarray) -> Room | None:
        """The room of a world point [x, y, z] (on its own storey)."""
        return self.scene.room_at(float(point[0]), float(point[2]), float(point[1]))

    def describe(self, nodes: np.ndarray, start_heading: float, rng: np.random.Generator) -> str:
        """One instruction for the path through ``nodes`` ((K, 3) world points) starting at ``start_heading``."""
        return self.describe_with_mentions(nodes, start_heading, rng)[0]

    def describe_with_mentions(
        self, nodes: np.ndarray, start_heading: float, rng: np.random.Generator
    ) -> tuple[str, list[Mention]]:
        """The instruction and what each of its landmark phrases refers to."""
        xyz = np.asarray(nodes, dtype=np.float64)
        xz, heights = xyz[:, [0, 2]], xyz[:, 1]
        headings = [heading_towards(*(b - a)) for a, b in itertools.pairwise(xz)]
        rooms = [self._room(p) for p in xyz]
        pick = lambda options: options[int(rng.integers(len(options)))]  # noqa: E731
        mentions: list[Mention] = []
        # (priority, clause): the lowest priorities are dropped first to keep the length
        clauses: list[tuple[float, str]] = []

        first = _turn_word(float(wrap_angle(headings[0] - start_heading)))
        if first:
            clauses.append((3.0, pick(_SET_OFF[first])))
        if rooms[0] and rooms[1] is not rooms[0]:
            clauses.append((2.5, pick(_EXIT).format(room=self._room_name(rooms[0], rng))))
        elif not first or rng.random() < 0.4:
            move = pick(_MOVE)
            if rooms[0] and rng.random() < 0.4:
                move += " " + pick(_THROUGH_ROOM).format(room=self._room_name(rooms[0], rng))
            clauses.append((1.0, move))
        mentioned: set[int] = set()
        climbing = 0
        for i in range(len(headings)):
            rise = heights[i + 1] - heights[i]
            direction = 0 if abs(rise) < _STAIR_RISE else (1 if rise > 0 else -1)
            if direction and direction != climbing:
                clauses.append((3.5, pick(_UP_STAIRS if direction > 0 else _DOWN_STAIRS)))  # always kept
            climbing = direction
            if i > 0:
                turn = _turn_word(float(wrap_angle(headings[i] - headings[i - 1])))
                entered = rooms[i] if rooms[i] and rooms[i] is not rooms[i - 1] else None
                if entered:
                    clauses.append((2.5, self._entering(rooms[i - 1], entered, turn, rng, pick)))
                elif turn:
                    clauses.append(
                        (2.0, self._turn_phrase(turn, float(wrap_angle(headings[i] - headings[i - 1])), pick))
                    )
                elif rng.random() < 0.4:
                    length = float(np.linalg.norm(xz[i + 1] - xz[i]))
                    if 2 <= round(length) < len(_NUMBERS):
                        clauses.append((1.2 + rng.random(), pick(_MOVE_FAR).format(n=_NUMBERS[round(length)])))
            near = self._near(xz[i], xz[i + 1], mentioned, heights[i])
            if not near or rng.random() >= 0.6:
                continue
            mark = near[0]
            side = self._side(xz[i], xz[i + 1], mark.centre)
            other = [m for m in near[1:] if self._side(xz[i], xz[i + 1], m.centre) != side]
            phrase, words = self._phrase(mark, rng)
            mentioned.add(mark.object_id)
            mentions.append(Mention(phrase, mark.object_id, "pass", i, side, words))
            if other and rng.random() < 0.35:
                second, second_words = self._phrase(other[0], rng)
                mentioned.add(other[0].object_id)
                mentions.append(
                    Mention(second, other[0].object_id, "pass", i, "right" if side == "left" else "left", second_words)
                )
                clauses.append((2.0 + rng.random(), pick(_BETWEEN).format(a=phrase, b=second)))
            else:
                clauses.append((2.0 + rng.random(), pick(_PASS).format(thing=phrase, side=side)))
        while len(clauses) > _MAX_CLAUSES:
            clauses.pop(int(np.argmin([p for p, _ in clauses])))
        kept = [c for _, c in clauses]
        mentions = [m for m in mentions if any(m.phrase in c for c in kept)]
        stop, stop_mention = self._stop(xz, rooms, rng, pick, float(heights[-1]))
        if stop_mention:
            mentions.append(stop_mention)
        return self._text(kept, stop, rng, pick), mentions

    @staticmethod
    def _turn_phrase(turn: str, delta: float, pick) -> str:
        """A turn in words, saying how sharp it is (over 100°: sharp; under 50°: slight)."""
        if turn != "around" and abs(delta) > math.radians(100.0):
            return pick(_SHARP_TURN).format(side=turn)
        if turn != "around" and abs(delta) < math.radians(50.0):
            return pick(_SLIGHT_TURN).format(side=turn)
        return pick(_TURN[turn])

    def _room_name(self, room: Room, rng: np.random.Generator) -> str:
        """A room by type (a synonym), sometimes by its size, its walls' colour or its floor."""
        name = ROOM_WORDS[room.type][int(rng.integers(len(ROOM_WORDS[room.type])))]
        size = _ROOM_SIZE.get("large" if room.area >= 18 else "small" if room.area <= 8 else "")
        if size and rng.random() < 0.3:
            name = f"{size[int(rng.integers(len(size)))]} {name}"
        style = ROOM_STYLE.get(room.type)
        roll = rng.random()
        if style and roll < 0.15:
            return f"{name} with the {style['wall'].colour_name} walls"
        if style and roll < 0.3:
            return f"{name} with the {style['floor'].colour_name} floor"
        return name

    def _entering(self, left: Room | None, entered: Room, turn: str | None, rng, pick) -> str:
        room = self._room_name(entered, rng)
        door = self._door_between(left, entered)
        if door is not None and rng.random() < 0.5:
            clause = pick(_THROUGH_OPENING if door.get("open_plan") else _THROUGH_DOOR).format(room=room)
        elif turn and rng.random() < 0.5:
            return f"{pick(_TURN[turn])} into the {room}"
        else:
            clause = pick(_ENTER).format(room=room)
        return f"{pick(_TURN[turn])} and {clause}" if turn else clause

    def _door_between(self, a: Room | None, b: Room) -> dict | None:
        if a is None:
            return None
        for door in self.scene.doors:
            if sorted(door["rooms"]) == sorted((a.id, b.id)):
                return door
        return None

    def _phrase(self, mark: _Landmark, rng: np.random.Generator) -> tuple[str, dict[str, str]]:
        """A landmark's noun phrase, with up to two attributes and sometimes where it stands."""
        words = {"category": CATEGORY_WORDS[mark.category][int(rng.integers(len(CATEGORY_WORDS[mark.category])))]}
        options = ["colour", "colour"]
        if mark.material:
            options.append("material")
        if mark.size:
            options.append("size")
        if mark.tallness:
            options.append("height")
        if mark.category in _ROUND and "round" not in words["category"] and "circular" not in words["category"]:
            options.append("shape")
        chosen = {str(o) for o in rng.choice(options, size=min(len(options), int(rng.integers(1, 3))), replace=False)}
        if "colour" in chosen:
            words["colour"] = mark.colour
            if mark.shade and rng.random() < 0.4:
                shade = _SHADE[mark.shade][int(rng.integers(len(_SHADE[mark.shade])))]
                if not _SHADE_WORDS & set(mark.colour.split()):  # not "dark dark brown"
                    words["shade"] = shade
        if "material" in chosen and mark.material:
            words["material"] = mark.material
        if "size" in chosen and mark.size:
            words["size"] = _SIZE[mark.size][int(rng.integers(len(_SIZE[mark.size])))]
        if "height" in chosen and mark.tallness:
            words["height"] = _HEIGHT[mark.tallness][int(rng.integers(len(_HEIGHT[mark.tallness])))]
        if "shape" in chosen:
            words["shape"] = "round"
        order = ("size", "height", "shape", "shade", "colour", "material", "category")
        for key in order[:-1]:  # not "the stone stone divider"
            if key in words and set(words[key].split()) & set(words["category"].split()):
                del words[key]
        phrase = " ".join(words[k] for k in order if k in words)
        if mark.location and rng.random() < 0.25:
            words["location"] = _LOCATION[mark.location][int(rng.integers(len(_LOCATION[mark.location])))]
            phrase += " " + words["location"]
        return phrase, words

    def _near(self, a: np.ndarray, b: np.ndarray, mentioned: set[int], height: float) -> list[_Landmark]:
        """Landmarks on the storey at ``height`` within ``LANDMARK_DISTANCE`` of the floor segment a-b
        not yet named, largest first."""
        close = segment_distances(self._rects, a, b) <= LANDMARK_DISTANCE
        near = [
            m
            for m, ok in zip(self.landmarks, close, strict=True)
            if ok and m.object_id not in mentioned and _on_storey(m, height)
        ]
        return sorted(near, key=lambda m: -m.area)

    @staticmethod
    def _side(a: np.ndarray, b: np.ndarray, point: np.ndarray) -> str:
        d = b - a
        left = np.array([d[1], -d[0]])  # the direction's left in (x, z): a +90° yaw
        return "left" if float((point - a) @ left) > 0 else "right"

    def _stop(
        self, xz: np.ndarray, rooms: list[Room | None], rng, pick, height: float = 0.0
    ) -> tuple[str, Mention | None]:
        goal = xz[-1]
        near = [m for m in self.landmarks if _rect_distance(m.rect, goal) <= STOP_DISTANCE and _on_storey(m, height)]
        if near:
            best = min(near, key=lambda m: _rect_distance(m.rect, goal))
            phrase, words = self._phrase(best, rng)
            return pick(_STOP_AT).format(thing=phrase), Mention(
                phrase, best.object_id, "stop", len(xz) - 2, None, words
            )
        if rooms[-1]:
            return pick(_STOP_IN).format(room=self._room_name(rooms[-1], rng)), None
        metres = int(round(float(np.linalg.norm(np.diff(xz, axis=0), axis=1).sum())))
        return pick(_STOP_BARE).format(n=_NUMBERS[metres] if metres < len(_NUMBERS) else str(metres)), None

    @staticmethod
    def _text(clauses: list[str], stop: str, rng, pick) -> str:
        """Clauses joined into sentences of one or two, then the stop."""
        sentences = []
        for start in range(0, len(clauses), 2):
            pair = clauses[start : start + 2]
            opener = pick(_OPENER) if start > 0 or rng.random() < 0.3 else ""
            after = sentences[-1].split()[-1] if sentences else ""
            text = _placed(opener, first=start == 0, last=start + 2 >= len(clauses), after=after) + pair[0]
            if len(pair) == 2:
                text += pick(_JOIN) + pair[1]
            sentences.append(text)
        sentences.append(stop)
        return " ".join(_capitalise(s) + "." for s in sentences).replace(". .", ".")


def _placed(opener: str, first: bool, last: bool, after: str = "") -> str:
    """``opener`` where it fits its sentence's place: nothing that follows on ("then", "next",
    "finally") opens the first sentence, "first" opens no later one, "finally" only the last before
    the stop, and none repeats ``after``, the word that ends the sentence before ("... to your right.
    Right away ..."). (The opener is drawn as before and only then placed, so the rest of an instruction
    keeps its draws.)"""
    if (first and opener in _FOLLOWING) or (opener and opener.split()[0].strip(",") == after.lower()):
        return ""
    if (opener == "first, " and not first) or (opener == "finally, " and not last):
        return "then "
    return opener


def _capitalise(sentence: str) -> str:
    """Upper-case the first letter of the sentence and of every sentence a join starts inside it."""
    parts = sentence.split(". ")
    return ". ".join(p[:1].upper() + p[1:] for p in parts)
