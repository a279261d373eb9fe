"""Procedural apartments, deterministic by seed.

A rectangular footprint (up to 24 x 18 m with 5-10 rooms; the clean style's 20 x 15 m with 3-8) is
split into axis-aligned rooms, optionally along a hallway; adjacent rooms are joined by door openings
0.8-1.2 m wide on a random spanning tree plus a few extra doors, so every room is reachable. Walls are 2.5-3 m high, each room owning the half of the
wall on its side (so a wall shows its room's colour). Furniture is placed by room type, clear of the
doorways; low obstacles (benches, low walls) below the camera's height make some regions visible but
unreachable, as in the paper's Figure 4.

Two styles share the layout: ``clean`` (axis-aligned boxes, quarter turns: the first benchmark, kept
byte-identical for a seed) and ``cluttered``, the default (yawed and round furniture, floor clutter,
partitions and islands below camera height, open-plan openings, L-shaped rooms, walls off the axes,
door thresholds; :mod:`trajwp.world.clutter`).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from trajwp.errors import require, require_finite_fields
from trajwp.sim.scene import Room, Scene
from trajwp.world.builder import SceneBuilder
from trajwp.world.clutter import ClutteredFurnisher, Footprint, RoomPlan, room_walls_off_axis, threshold_mesh
from trajwp.world.furnishing import furnish_room, low_wall_boxes
from trajwp.world.furniture import box_mesh, quad_mesh

logger = logging.getLogger(__name__)

GENERATOR_VERSION = "apartment-1"  # the clean style's; scenes of the cluttered style say CLUTTERED_VERSION
CLUTTERED_VERSION = "apartment-2"
STYLES = ("clean", "cluttered")
MIN_PASSAGE = 0.25  # metres: the agent (radius 0.1) on a 5 cm grid needs this much free floor
GRID = 0.05  # room boundaries snap to this, metres

Rect = tuple[float, float, float, float]  # x0, z0, x1, z1


@dataclass(frozen=True)
class ApartmentConfig:
    """Settings of the apartment generator (metres unless stated).

    Attributes:
        min_rooms, max_rooms: number of rooms, drawn uniformly (5-10; the clean style's 3-8).
        max_footprint: (x, z) extent of the apartment at most.
        room_area: (low, high) m² per room the footprint is sized from.
        min_room_side: no room side shorter than this.
        hallway_probability: chance of a hallway strip when there are at least 5 rooms.
        hallway_width: (low, high) width of the hallway.
        wall_height: (low, high) wall height, one per apartment.
        wall_thickness: full thickness of an inner wall (each room owns half).
        door_width: (low, high) door opening width.
        door_height: top of the door opening (a lintel above it).
        extra_door_probability: chance of a door on an adjacency beyond the spanning tree.
        low_wall_probability: chance a large living or dining room gets a low wall.
        style: ``cluttered`` (the default) or ``clean`` (the first benchmark's scenes).
        clutter_density: 0-1, how much floor clutter a cluttered room gets.
        passage_width: (low, high) passages beside free-standing pieces, metres (cluttered).
        open_plan_probability: chance a door between living areas becomes an open-plan opening (cluttered).
        diagonal_wall_probability: chance a room gets a diagonal wall across a corner (cluttered).
        stub_wall_probability: chance a large room gets a wall stub that makes it L-shaped (cluttered).
        threshold_height: (low, high) door thresholds' height, below the agent's climb (cluttered).
    """

    min_rooms: int = 5
    max_rooms: int = 10
    max_footprint: tuple[float, float] = (24.0, 18.0)
    room_area: tuple[float, float] = (10.0, 20.0)
    min_room_side: float = 2.2
    hallway_probability: float = 0.6
    hallway_width: tuple[float, float] = (1.3, 1.8)
    wall_height: tuple[float, float] = (2.5, 3.0)
    wall_thickness: float = 0.1
    door_width: tuple[float, float] = (0.8, 1.2)
    door_height: float = 2.1
    extra_door_probability: float = 0.25
    low_wall_probability: float = 0.6
    style: str = "cluttered"
    clutter_density: float = 0.5
    passage_width: tuple[float, float] = (0.5, 0.8)
    open_plan_probability: float = 0.5
    diagonal_wall_probability: float = 0.3
    stub_wall_probability: float = 0.35
    threshold_height: tuple[float, float] = (0.02, 0.05)

    @classmethod
    def preset(cls, style: str = "cluttered", clutter_density: float = 0.5) -> ApartmentConfig:
        """A style's settings: ``cluttered`` apartments (the defaults) have 5-10 rooms in up to 24 x 18 m,
        as Matterport3D's houses are large enough for R2R-CE's 9 m episodes; ``clean`` ones are the first
        benchmark's (3-8 rooms, up to 20 x 15 m)."""
        if style == "clean":
            return cls(
                style=style, clutter_density=clutter_density, min_rooms=3, max_rooms=8, max_footprint=(20.0, 15.0)
            )
        return cls(style=style, clutter_density=clutter_density)

    def __post_init__(self) -> None:
        require_finite_fields(self)
        name = type(self).__name__
        require(self.style in STYLES, name, "style", self.style, f"one of {', '.join(STYLES)}")
        require(0.0 <= self.clutter_density <= 1.0, name, "clutter_density", self.clutter_density, "in [0, 1]")
        require(
            MIN_PASSAGE <= self.passage_width[0] <= self.passage_width[1],
            name,
            "passage_width",
            self.passage_width,
            f"an increasing range from at least {MIN_PASSAGE} m (narrower passages do not fit the agent)",
        )
        require(
            0.0 <= self.threshold_height[0] <= self.threshold_height[1] < 0.2,
            name,
            "threshold_height",
            self.threshold_height,
            "an increasing range below the agent's 0.2 m climb",
        )
        require(
            1 <= self.min_rooms <= self.max_rooms,
            name,
            "max_rooms",
            self.max_rooms,
            f">= min_rooms ({self.min_rooms}) >= 1",
        )
        require(
            0 < self.door_width[0] <= self.door_width[1],
            name,
            "door_width",
            self.door_width,
            "an increasing positive range",
        )
        require(self.door_height < self.wall_height[0], name, "door_height", self.door_height, "below the lowest wall")


def snap_to_grid(v: float) -> float:
    return round(round(v / GRID) * GRID, 4)


def _split(rect: Rect, count: int, rng: np.random.Generator, min_side: float) -> list[Rect]:
    """Binary space partition of ``rect`` into up to ``count`` rooms, no side below ``min_side``."""
    x0, z0, x1, z1 = rect
    if count <= 1:
        return [rect]
    along_x = (x1 - x0) >= (z1 - z0)
    length = (x1 - x0) if along_x else (z1 - z0)
    if length < 2 * min_side:
        return [rect]
    first = max(1, min(count - 1, int(round(count * rng.uniform(0.35, 0.65)))))
    fraction = np.clip(first / count + rng.uniform(-0.08, 0.08), min_side / length, 1 - min_side / length)
    cut = snap_to_grid((x0 if along_x else z0) + fraction * length)
    if along_x:
        a, b = (x0, z0, cut, z1), (cut, z0, x1, z1)
    else:
        a, b = (x0, z0, x1, cut), (x0, cut, x1, z1)
    return _split(a, first, rng, min_side) + _split(b, count - first, rng, min_side)


def room_layout(cfg: ApartmentConfig, rng: np.random.Generator) -> tuple[list[Rect], int | None]:
    """Room rectangles and the index of the hallway (None without one)."""
    n = int(rng.integers(cfg.min_rooms, cfg.max_rooms + 1))
    area = n * rng.uniform(*cfg.room_area)
    aspect = rng.uniform(1.0, 1.6)
    width = snap_to_grid(float(np.clip(math.sqrt(area * aspect), 2 * cfg.min_room_side, cfg.max_footprint[0])))
    depth = snap_to_grid(float(np.clip(area / width, cfg.min_room_side, cfg.max_footprint[1])))
    x0, z0 = snap_to_grid(-width / 2), snap_to_grid(-depth / 2)
    x1, z1 = snap_to_grid(x0 + width), snap_to_grid(z0 + depth)
    hall_width = snap_to_grid(rng.uniform(*cfg.hallway_width))
    if n >= 5 and rng.random() < cfg.hallway_probability and depth >= 2 * cfg.min_room_side + hall_width:
        hz0 = snap_to_grid(z0 + rng.uniform(0.4, 0.6) * (depth - hall_width))
        hz0 = float(np.clip(hz0, z0 + cfg.min_room_side, z1 - cfg.min_room_side - hall_width))
        hz1 = snap_to_grid(hz0 + hall_width)
        rest = n - 1
        south = max(1, int(round(rest * (hz0 - z0) / (depth - hall_width))))
        north = max(1, rest - south)
        rooms = _split((x0, z0, x1, hz0), south, rng, cfg.min_room_side)
        rooms += _split((x0, hz1, x1, z1), north, rng, cfg.min_room_side)
        return [*rooms, (x0, hz0, x1, hz1)], len(rooms)
    return _split((x0, z0, x1, z1), n, rng, cfg.min_room_side), None


def _room_types(rects: list[Rect], hallway: int | None, rng: np.random.Generator) -> list[str]:
    areas = np.array([(r[2] - r[0]) * (r[3] - r[1]) for r in rects])
    order = [i for i in np.argsort(-areas) if i != hallway]
    types: list[str | None] = [None] * len(rects)
    if hallway is not None:
        types[hallway] = "hallway"
    types[order[0]] = "living room"
    if len(order) > 1:
        types[order[-1]] = "bathroom"
    pool = list(rng.permutation(["kitchen", "bedroom", "office", "dining room"]))
    pool += list(rng.permutation(["bedroom", "office", "bathroom", "bedroom"]))
    for i in order[1:-1]:
        types[i] = str(pool.pop(0))
    return [str(t) for t in types]


def _shared_edges(rects: list[Rect]) -> list[tuple[int, int, str, float, float, float]]:
    """Adjacent room pairs: (a, b, axis, line, lo, hi): a wall on x = line (axis "x") or z = line
    (axis "z") shared over [lo, hi] along the other axis."""
    edges = []
    for a in range(len(rects)):
        for b in range(a + 1, len(rects)):
            ra, rb = rects[a], rects[b]
            for axis, (a_hi, b_lo, a_lo, b_hi, o0a, o1a, o0b, o1b) in (
                ("x", (ra[2], rb[0], ra[0], rb[2], ra[1], ra[3], rb[1], rb[3])),
                ("z", (ra[3], rb[1], ra[1], rb[3], ra[0], ra[2], rb[0], rb[2])),
            ):
                line = a_hi if abs(a_hi - b_lo) < 1e-6 else (a_lo if abs(a_lo - b_hi) < 1e-6 else None)
                if line is None:
                    continue
                lo, hi = max(o0a, o0b), min(o1a, o1b)
                if hi - lo > 1e-6:
                    edges.append((a, b, axis, line, lo, hi))
    return edges


def _doors(rects: list[Rect], hallway: int | None, cfg: ApartmentConfig, rng: np.random.Generator) -> list[dict]:
    margin = 0.3
    edges = [e for e in _shared_edges(rects) if e[5] - e[4] >= cfg.door_width[0] + 2 * margin]
    parent = list(range(len(rects)))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    doors = []
    for idx in rng.permutation(len(edges)):
        a, b, axis, line, lo, hi = edges[idx]
        joins = find(a) != find(b)
        extra = cfg.extra_door_probability if hallway not in (a, b) else 0.8
        if not joins and rng.random() >= extra:
            continue
        parent[find(a)] = find(b)
        widest = math.floor((hi - lo - 2 * margin) / GRID + 1e-9) * GRID
        width = round(min(snap_to_grid(rng.uniform(*cfg.door_width)), widest), 4)
        centre = snap_to_grid(
            rng.uniform(lo + margin + width / 2, max(lo + margin + width / 2, hi - margin - width / 2))
        )
        doors.append({"rooms": [a, b], "axis": axis, "line": line, "span": [centre - width / 2, centre + width / 2]})
    return doors


def _subtract(lo: float, hi: float, cuts: list[tuple[float, float]]) -> list[tuple[float, float]]:
    segments = [(lo, hi)]
    for c0, c1 in cuts:
        segments = [
            piece
            for s0, s1 in segments
            for piece in ((s0, min(s1, c0)), (max(s0, c1), s1))
            if piece[1] - piece[0] > 1e-6
        ]
    return segments


def _room_walls(
    room: Room, doors: list[dict], height: float, cfg: ApartmentConfig
) -> list[tuple[np.ndarray, np.ndarray]]:
    """The room's half of each of its walls, with door openings and lintels."""
    x0, z0, x1, z1 = room.rect
    t = cfg.wall_thickness / 2
    meshes = []
    sides = (  # axis, line, inward sign, extent along the other axis
        ("x", x0, 1, (z0, z1)),
        ("x", x1, -1, (z0, z1)),
        ("z", z0, 1, (x0, x1)),
        ("z", z1, -1, (x0, x1)),
    )
    for axis, line, inward, (lo, hi) in sides:
        cuts = [
            tuple(d["span"])
            for d in doors
            if room.id in d["rooms"] and d["axis"] == axis and abs(d["line"] - line) < 1e-6
        ]
        a, b = sorted((line, line + inward * t))
        pieces = [(s, 0.0, height) for s in _subtract(lo, hi, cuts)] + [(c, cfg.door_height, height) for c in cuts]
        for (s0, s1), y0, y1 in pieces:
            box = (a, y0, s0, b, y1, s1) if axis == "x" else (s0, y0, a, s1, y1, b)
            meshes.append(box_mesh(box))
    return meshes


_LIVING_AREAS = {"living room", "kitchen", "dining room", "hallway"}


def _open_plan(
    rects: list[Rect], types: list[str], doors: list[dict], cfg: ApartmentConfig, rng: np.random.Generator
) -> None:
    """Widen some doors between living areas to open-plan openings (the shared wall less 0.3 m a side)."""
    shared = {(a, b, axis, line): (lo, hi) for a, b, axis, line, lo, hi in _shared_edges(rects)}
    for door in doors:
        a, b = door["rooms"]
        key = (min(a, b), max(a, b), door["axis"], door["line"])
        if key not in shared or not {types[a], types[b]} <= _LIVING_AREAS or types[a] == types[b] == "hallway":
            continue
        if rng.random() < cfg.open_plan_probability:
            lo, hi = shared[key]
            door["span"] = [snap_to_grid(lo + 0.3), snap_to_grid(hi - 0.3)]
            door["open_plan"] = True


def generate_apartment(
    seed: int,
    config: ApartmentConfig | None = None,
    layout_seed: int | None = None,
    entrances: tuple[dict, ...] = (),
) -> Scene:
    """A procedural apartment; the same ``seed`` and ``config`` always give the same scene.

    Args:
        layout_seed: draw the room rectangles from this seed instead (the storeys of a house share
            their walls' plan); None draws everything from ``seed``.
        entrances: openings in the outer walls, as doors ``{"rooms": [room, -1], "axis", "line",
            "span"}`` (a stair tower's); furniture keeps clear of them.
    """
    cfg = config or ApartmentConfig()
    rng = np.random.default_rng(seed)
    rects, hallway = room_layout(cfg, rng if layout_seed is None else np.random.default_rng(layout_seed))
    types = _room_types(rects, hallway, rng)
    rooms = [Room(i, room_type, rect) for i, (room_type, rect) in enumerate(zip(types, rects, strict=True))]
    doors = _doors(rects, hallway, cfg, rng)
    height = snap_to_grid(rng.uniform(*cfg.wall_height))
    cluttered = cfg.style == "cluttered"
    if cluttered:
        _open_plan(rects, types, doors, cfg, rng)
    doors += [dict(door) for door in entrances]
    builder = SceneBuilder()
    for room in rooms:
        x0, z0, x1, z1 = room.rect
        builder.add("floor", room, [quad_mesh(x0, z0, x1, z1, 0.0, up=True)])
        builder.add("ceiling", room, [quad_mesh(x0, z0, x1, z1, height, up=False)])
        builder.add("wall", room, _room_walls(room, doors, height, cfg))
    if cluttered:
        _furnish_cluttered(builder, rooms, doors, height, cfg, rng)
        metadata = {"generator": CLUTTERED_VERSION, "style": cfg.style, "seed": int(seed), "wall_height": height}
    else:
        for room in rooms:
            furnish_room(builder, room, doors, rng, cfg.wall_thickness, cfg.low_wall_probability)
        metadata = {"generator": GENERATOR_VERSION, "seed": int(seed), "wall_height": height}
    scene = builder.build(rooms, doors, metadata)
    logger.debug(
        "generated apartment seed=%d: %d rooms, %d objects, %d triangles",
        seed,
        len(rooms),
        len(scene.objects),
        len(scene.faces),
    )
    return scene


def _furnish_cluttered(
    builder: SceneBuilder,
    rooms: list[Room],
    doors: list[dict],
    height: float,
    cfg: ApartmentConfig,
    rng: np.random.Generator,
) -> None:
    """Thresholds, walls off the axes, low walls and cluttered furniture (:mod:`trajwp.world.clutter`)."""
    for door in doors:
        if not door.get("open_plan"):
            mesh = threshold_mesh(door, cfg.wall_thickness, rng.uniform(*cfg.threshold_height))
            builder.add("threshold", rooms[door["rooms"][0]], [mesh])  # the first room's, as the wall's halves
    for room in rooms:
        plan = RoomPlan(room, doors, cfg.wall_thickness)
        walls = room_walls_off_axis(
            room, plan, rng, cfg.wall_thickness, height, cfg.diagonal_wall_probability, cfg.stub_wall_probability
        )
        if walls:
            builder.add("wall", room, walls)
        if room.type in ("living room", "dining room") and room.area > 16 and rng.random() < cfg.low_wall_probability:
            for box, encloses in low_wall_boxes(room, doors, cfg.wall_thickness, rng):
                x0, _, z0, x1, _, z1 = box
                shape = Footprint(0.5 * (x0 + x1), 0.5 * (z0 + z1), x1 - x0, z1 - z0)
                if encloses:  # it closes off a door-free strip by design
                    plan.take(shape)
                elif not (plan.fits(shape, cfg.passage_width[0]) and plan.take_if_passable(shape)):
                    continue
                builder.add("low wall", room, [box_mesh(box)])
        ClutteredFurnisher(builder, room, plan, rng, cfg.passage_width, cfg.clutter_density).furnish()
