"""Procedural apartments, deterministic by seed.

A rectangular footprint (up to about 20 x 15 m) is split into 3-8 axis-aligned rooms, optionally along a
hallway; adjacent rooms are joined by door openings 0.8-1.2 m wide on a random spanning tree plus a
few extra doors, so every room is reachable. Walls are 2.5-3 m high, each room owning the half of the
wall on its side (so a wall shows its room's colour). Furniture is placed by room type, clear of the
doorways; low obstacles (benches, low walls) below the camera's height make some regions visible but
unreachable, as in the paper's Figure 4.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from trajwp.errors import TrajwpError
from trajwp.sim.builder import SceneBuilder
from trajwp.sim.furniture import Box, Placement, box_mesh, furniture_parts, place_parts, quad_mesh
from trajwp.sim.scene import Room, Scene

logger = logging.getLogger(__name__)

GENERATOR_VERSION = "apartment-1"
GRID = 0.05  # room boundaries snap to this, metres

Rect = tuple[float, float, float, float]  # x0, z0, x1, z1


@dataclass(frozen=True)
class ApartmentConfig:
    """Settings of the apartment generator (metres unless stated).

    Attributes:
        min_rooms, max_rooms: number of rooms, drawn uniformly (3-8).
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
    """

    min_rooms: int = 3
    max_rooms: int = 8
    max_footprint: tuple[float, float] = (20.0, 15.0)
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

    def __post_init__(self) -> None:
        if not 1 <= self.min_rooms <= self.max_rooms:
            raise TrajwpError(
                f"ApartmentConfig rooms must satisfy 1 <= min_rooms <= max_rooms, got {self.min_rooms}, {self.max_rooms}"
            )
        if not 0 < self.door_width[0] <= self.door_width[1]:
            raise TrajwpError(f"ApartmentConfig.door_width must be an increasing positive range, got {self.door_width}")
        if not self.door_height < self.wall_height[0]:
            raise TrajwpError(f"ApartmentConfig.door_height must be below the walls, got {self.door_height}")


def _snap(v: float) -> float:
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
    cut = _snap((x0 if along_x else z0) + fraction * length)
    if along_x:
        a, b = (x0, z0, cut, z1), (cut, z0, x1, z1)
    else:
        a, b = (x0, z0, x1, cut), (x0, cut, x1, z1)
    return _split(a, first, rng, min_side) + _split(b, count - first, rng, min_side)


def _layout(cfg: ApartmentConfig, rng: np.random.Generator) -> tuple[list[Rect], int | None]:
    """Room rectangles and the index of the hallway (None without one)."""
    n = int(rng.integers(cfg.min_rooms, cfg.max_rooms + 1))
    area = n * rng.uniform(*cfg.room_area)
    aspect = rng.uniform(1.0, 1.6)
    width = _snap(float(np.clip(math.sqrt(area * aspect), 2 * cfg.min_room_side, cfg.max_footprint[0])))
    depth = _snap(float(np.clip(area / width, cfg.min_room_side, cfg.max_footprint[1])))
    x0, z0 = _snap(-width / 2), _snap(-depth / 2)
    x1, z1 = _snap(x0 + width), _snap(z0 + depth)
    hall_width = _snap(rng.uniform(*cfg.hallway_width))
    if n >= 5 and rng.random() < cfg.hallway_probability and depth >= 2 * cfg.min_room_side + hall_width:
        hz0 = _snap(z0 + rng.uniform(0.4, 0.6) * (depth - hall_width))
        hz0 = float(np.clip(hz0, z0 + cfg.min_room_side, z1 - cfg.min_room_side - hall_width))
        hz1 = _snap(hz0 + hall_width)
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
        width = round(min(_snap(rng.uniform(*cfg.door_width)), widest), 4)
        centre = _snap(rng.uniform(lo + margin + width / 2, max(lo + margin + width / 2, hi - margin - width / 2)))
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


# Per room type: (category, width range, depth range, height range, placement, count range, chance).
_FURNISHING: dict[str, list[tuple[str, tuple, tuple, tuple, str, tuple[int, int], float]]] = {
    "bedroom": [
        ("rug", (1.6, 2.2), (1.2, 1.6), (0.01, 0.01), "free", (1, 1), 0.7),
        ("bed", (1.4, 1.8), (1.9, 2.1), (0.45, 0.55), "wall", (1, 1), 1.0),
        ("shelf", (0.8, 1.2), (0.35, 0.45), (1.7, 2.0), "wall", (1, 1), 0.8),
        ("desk", (1.0, 1.3), (0.55, 0.65), (0.72, 0.76), "wall", (1, 1), 0.4),
        ("plant", (0.45, 0.6), (0.45, 0.6), (1.0, 1.0), "corner", (1, 1), 0.6),
    ],
    "bathroom": [
        ("bathtub", (1.5, 1.7), (0.7, 0.8), (0.5, 0.6), "wall", (1, 1), 0.8),
        ("toilet", (0.4, 0.45), (0.65, 0.7), (0.75, 0.8), "wall", (1, 1), 1.0),
        ("sink", (0.55, 0.7), (0.45, 0.5), (0.85, 0.9), "wall", (1, 1), 1.0),
        ("plant", (0.35, 0.45), (0.35, 0.45), (1.0, 1.0), "corner", (1, 1), 0.3),
    ],
    "kitchen": [
        ("fridge", (0.7, 0.8), (0.65, 0.75), (1.75, 1.9), "wall", (1, 1), 1.0),
        ("counter", (1.6, 2.6), (0.6, 0.65), (0.88, 0.92), "wall", (1, 2), 1.0),
        ("sink", (0.6, 0.8), (0.55, 0.6), (0.88, 0.92), "wall", (1, 1), 0.7),
        ("table", (1.0, 1.4), (0.7, 0.9), (0.74, 0.77), "center", (1, 1), 0.6),
    ],
    "living room": [
        ("rug", (2.0, 2.8), (1.5, 2.0), (0.01, 0.01), "free", (1, 1), 0.8),
        ("sofa", (1.8, 2.4), (0.85, 0.95), (0.8, 0.9), "wall", (1, 1), 1.0),
        ("tv stand", (1.2, 1.6), (0.4, 0.45), (0.45, 0.55), "wall", (1, 1), 0.9),
        ("table", (0.9, 1.2), (0.5, 0.7), (0.42, 0.47), "center", (1, 1), 0.7),
        ("shelf", (0.8, 1.2), (0.35, 0.4), (1.7, 2.0), "wall", (1, 2), 0.6),
        ("plant", (0.5, 0.7), (0.5, 0.7), (1.0, 1.0), "corner", (1, 2), 0.8),
        ("bench", (1.0, 1.4), (0.35, 0.45), (0.43, 0.47), "wall", (1, 1), 0.4),
    ],
    "dining room": [
        ("table", (1.4, 2.0), (0.85, 1.0), (0.74, 0.77), "center", (1, 1), 1.0),
        ("shelf", (0.9, 1.3), (0.4, 0.45), (1.6, 1.9), "wall", (1, 1), 0.6),
        ("plant", (0.5, 0.6), (0.5, 0.6), (1.0, 1.0), "corner", (1, 1), 0.6),
        ("bench", (1.2, 1.5), (0.35, 0.45), (0.43, 0.47), "wall", (1, 1), 0.4),
    ],
    "office": [
        ("desk", (1.2, 1.6), (0.6, 0.75), (0.72, 0.76), "wall", (1, 2), 1.0),
        ("shelf", (0.8, 1.2), (0.35, 0.4), (1.8, 2.0), "wall", (1, 2), 0.9),
        ("plant", (0.45, 0.6), (0.45, 0.6), (1.0, 1.0), "corner", (1, 1), 0.6),
        ("rug", (1.4, 1.8), (1.0, 1.4), (0.01, 0.01), "free", (1, 1), 0.4),
    ],
    "hallway": [
        ("rug", (1.8, 2.6), (0.7, 0.9), (0.01, 0.01), "free", (1, 1), 0.6),
        ("bench", (1.0, 1.3), (0.35, 0.4), (0.43, 0.47), "wall", (1, 1), 0.5),
        ("plant", (0.4, 0.5), (0.4, 0.5), (1.0, 1.0), "corner", (1, 1), 0.5),
        ("shelf", (0.8, 1.0), (0.3, 0.35), (1.6, 1.9), "wall", (1, 1), 0.4),
    ],
}
_CHAIRS_AT = {"table": (0.45, 0.45, 0.9), "desk": (0.45, 0.45, 0.9)}
_GAP = 0.45  # free space kept between pieces of furniture, so the agent passes between them


class _Furnisher:
    """Places furniture in one room, clear of walls, doorways and earlier pieces."""

    def __init__(self, room: Room, doors: list[dict], cfg: ApartmentConfig, rng: np.random.Generator) -> None:
        self.room, self.rng = room, rng
        t = cfg.wall_thickness / 2
        x0, z0, x1, z1 = room.rect
        self.inner = (x0 + t, z0 + t, x1 - t, z1 - t)
        self.taken: list[Rect] = []  # footprints, already grown by the gap
        self.keep_out: list[Rect] = []
        for door in doors:
            if room.id not in door["rooms"]:
                continue
            s0, s1 = door["span"]
            line, clear = door["line"], 1.0
            if door["axis"] == "x":
                self.keep_out.append((line - clear, s0 - 0.2, line + clear, s1 + 0.2))
            else:
                self.keep_out.append((s0 - 0.2, line - clear, s1 + 0.2, line + clear))

    @staticmethod
    def _overlap(a: Rect, b: Rect) -> bool:
        return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]

    def _free(self, rect: Rect, gap: float, use_keep_out: bool) -> bool:
        ix0, iz0, ix1, iz1 = self.inner
        if rect[0] < ix0 - 1e-6 or rect[1] < iz0 - 1e-6 or rect[2] > ix1 + 1e-6 or rect[3] > iz1 + 1e-6:
            return False
        grown = (rect[0] - gap, rect[1] - gap, rect[2] + gap, rect[3] + gap)
        if any(self._overlap(grown, other) for other in self.taken):
            return False
        return not (use_keep_out and any(self._overlap(rect, k) for k in self.keep_out))

    def _candidate(self, w: float, d: float, mode: str) -> Placement:
        """A random placement: "wall" backs onto a wall, "corner" into a corner, "center" keeps 0.9 m
        from the walls, "free" goes anywhere."""
        rng = self.rng
        k = int(rng.integers(4))  # back towards +z, +x, -z, -x
        fw, fd = (w, d) if k % 2 == 0 else (d, w)
        margin = 0.9 if mode == "center" else 0.0
        ix0, iz0, ix1, iz1 = self.inner
        lo_x, hi_x = ix0 + fw / 2 + margin, ix1 - fw / 2 - margin
        lo_z, hi_z = iz0 + fd / 2 + margin, iz1 - fd / 2 - margin
        if mode == "corner":
            x, z = (lo_x, hi_x)[int(rng.integers(2))], (lo_z, hi_z)[int(rng.integers(2))]
        else:
            x, z = rng.uniform(lo_x, max(lo_x, hi_x)), rng.uniform(lo_z, max(lo_z, hi_z))
        if mode in ("wall", "corner"):
            x, z = [(x, hi_z), (hi_x, z), (x, lo_z), (lo_x, z)][k]
        return Placement(float(x), float(z), k)

    @staticmethod
    def footprint(placement: Placement, w: float, d: float) -> Rect:
        fw, fd = (w, d) if placement.k % 2 == 0 else (d, w)
        return (placement.x - fw / 2, placement.z - fd / 2, placement.x + fw / 2, placement.z + fd / 2)

    def place(self, w: float, d: float, mode: str, gap: float = _GAP, attempts: int = 40) -> Placement | None:
        flat = mode == "free"  # rugs: anywhere, under anything, even in doorways
        for _ in range(attempts):
            placement = self._candidate(w, d, mode)
            rect = self.footprint(placement, w, d)
            if flat or self._free(rect, gap, use_keep_out=True):
                if not flat:
                    self.taken.append(rect)
                return placement
        return None

    def place_at(self, placement: Placement, w: float, d: float, gap: float) -> bool:
        rect = self.footprint(placement, w, d)
        if not self._free(rect, gap, use_keep_out=True):
            return False
        self.taken.append(rect)
        return True


def _chairs_around(furnisher: _Furnisher, table: Placement, w: float, d: float) -> list[Placement]:
    """Chairs facing a table from its long sides (and ends when there is room)."""
    cw, cd, _ = _CHAIRS_AT["table"]
    fw, fd = (w, d) if table.k % 2 == 0 else (d, w)
    offset_z, offset_x = fd / 2 + cd / 2 + 0.05, fw / 2 + cd / 2 + 0.05
    # A chair's back is its local +z: k turns the back away from the table, so the seat faces it.
    spots = [Placement(table.x + dx, table.z + offset_z, 0) for dx in (-fw / 4, fw / 4)]
    spots += [Placement(table.x + dx, table.z - offset_z, 2) for dx in (-fw / 4, fw / 4)]
    spots += [Placement(table.x + offset_x, table.z, 1), Placement(table.x - offset_x, table.z, 3)]
    return [spot for spot in spots if furnisher.place_at(spot, cw, cd, gap=0.02)]


def _low_wall(room: Room, doors: list[dict], cfg: ApartmentConfig, rng: np.random.Generator) -> list[tuple[Box, bool]]:
    """A low wall across the room, cutting off a door-free strip (visible but unreachable) when there is
    one, else a partial low wall; (box, encloses) pairs."""
    x0, z0, x1, z1 = room.rect
    t = cfg.wall_thickness / 2
    height = float(rng.uniform(0.6, 1.0))
    depth = float(rng.uniform(1.2, 1.7))
    thickness = 0.12

    def door_near(axis: str, line: float, lo: float, hi: float) -> bool:
        return any(
            d["axis"] == axis and abs(d["line"] - line) < 1e-6 and d["span"][1] > lo and d["span"][0] < hi
            for d in doors
            if room.id in d["rooms"]
        )

    options = []
    if z1 - z0 > depth + 3.0:
        for side, z_wall in (("z0", z0 + t + depth), ("z1", z1 - t - depth)):
            zl, zh = (z0, z_wall + 1.0) if side == "z0" else (z_wall - 1.0, z1)
            line = z0 if side == "z0" else z1
            if not door_near("z", line, x0, x1) and not door_near("x", x0, zl, zh) and not door_near("x", x1, zl, zh):
                options.append((x0 + t, height, z_wall - thickness / 2, x1 - t, height, z_wall + thickness / 2))
    if x1 - x0 > depth + 3.0:
        for side, x_wall in (("x0", x0 + t + depth), ("x1", x1 - t - depth)):
            xl, xh = (x0, x_wall + 1.0) if side == "x0" else (x_wall - 1.0, x1)
            line = x0 if side == "x0" else x1
            if not door_near("x", line, z0, z1) and not door_near("z", z0, xl, xh) and not door_near("z", z1, xl, xh):
                options.append((x_wall - thickness / 2, height, z0 + t, x_wall + thickness / 2, height, z1 - t))
    if options:
        a0, h, b0, a1, _, b1 = options[int(rng.integers(len(options)))]
        return [((a0, 0.0, b0, a1, h, b1), True)]
    cx, cz = room.center
    span = 0.5 * min(x1 - x0, z1 - z0)
    return [((cx - span / 2, 0.0, cz - thickness / 2, cx + span / 2, height, cz + thickness / 2), False)]


def _furnish(
    builder: SceneBuilder, room: Room, doors: list[dict], cfg: ApartmentConfig, rng: np.random.Generator
) -> None:
    furnisher = _Furnisher(room, doors, cfg, rng)
    if room.type in ("living room", "dining room") and room.area > 16 and rng.random() < cfg.low_wall_probability:
        for box, encloses in _low_wall(room, doors, cfg, rng):
            x0, _, z0, x1, _, z1 = box
            rect = (x0, z0, x1, z1)
            if encloses:  # the strip behind it is out of reach: keep everything else out of it
                furnisher.taken.append(rect)
            elif not furnisher._free(rect, _GAP, use_keep_out=True):
                continue
            else:
                furnisher.taken.append(rect)
            builder.add("low wall", room, [box_mesh(box)])
    for category, w_range, d_range, h_range, mode, count_range, chance in _FURNISHING[room.type]:
        if rng.random() >= chance:
            continue
        for _ in range(int(rng.integers(count_range[0], count_range[1] + 1))):
            w, d, h = (float(rng.uniform(*r)) for r in (w_range, d_range, h_range))
            placement = furnisher.place(w, d, mode)
            if placement is None:
                continue
            builder.add(category, room, place_parts(furniture_parts(category, w, d, h), placement))
            if category in _CHAIRS_AT and room.type in ("kitchen", "dining room", "office"):
                chair_w, chair_d, chair_h = _CHAIRS_AT[category]
                chairs = _chairs_around(furnisher, placement, w, d) if category == "table" else []
                for chair in chairs:
                    builder.add("chair", room, place_parts(furniture_parts("chair", chair_w, chair_d, chair_h), chair))


def generate_apartment(seed: int, config: ApartmentConfig | None = None) -> Scene:
    """A procedural apartment; the same ``seed`` and ``config`` always give the same scene."""
    cfg = config or ApartmentConfig()
    rng = np.random.default_rng(seed)
    rects, hallway = _layout(cfg, rng)
    types = _room_types(rects, hallway, rng)
    rooms = [Room(i, room_type, rect) for i, (room_type, rect) in enumerate(zip(types, rects, strict=True))]
    doors = _doors(rects, hallway, cfg, rng)
    height = _snap(rng.uniform(*cfg.wall_height))
    builder = SceneBuilder()
    for room in rooms:
        x0, z0, x1, z1 = room.rect
        builder.add("floor", room, [quad_mesh(x0, z0, x1, z1, 0.0, up=True)])
        builder.add("ceiling", room, [quad_mesh(x0, z0, x1, z1, height, up=False)])
        builder.add("wall", room, _room_walls(room, doors, height, cfg))
    for room in rooms:
        _furnish(builder, room, doors, cfg, rng)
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
