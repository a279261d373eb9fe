"""Procedural two-storey homes: two apartments on one plan, joined by a stair tower.

The ground storey is an apartment (:func:`~trajwp.world.procedural.generate_apartment`); the upper one
shares its room rectangles (its rooms, doors and furniture are drawn afresh) and stands on the ground
storey's ceiling. A stair tower outside the +x wall joins them through an opening in each storey's
outer wall. Two kinds of staircase:

- ``straight``: one flight along the wall, a landing at each end (the storeys' openings are a flight
  apart, so it needs a long wall);
- ``landing``: two flights side by side with a half landing between them (a switchback); the upper
  opening is right above the lower one.

Steps rise 0.16-0.19 m (under the agent's 0.2 m climb) on 0.26-0.30 m treads, 1.1 m wide. The scene's
metadata marks it ``navigable_space: layered``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from trajwp.errors import SceneError, require, require_finite_fields
from trajwp.sim.scene import Room, Scene, SceneObject
from trajwp.world.builder import SceneBuilder
from trajwp.world.furniture import box_mesh, quad_mesh
from trajwp.world.procedural import ApartmentConfig, generate_apartment, room_layout, snap_to_grid

STAIR_KINDS = ("straight", "landing")
TWO_STOREY_VERSION = "house-1"
WALL = 0.1  # tower wall thickness, metres
SLAB = 0.2  # thickness of the floor between the storeys and of the top landing's slab, metres
MARGIN = 0.3  # an opening keeps this far from its room's corners, metres


@dataclass(frozen=True)
class StairConfig:
    """A staircase (metres).

    Attributes:
        rise: (low, high) step height, drawn per house; below the agent's climb.
        tread: (low, high) step depth.
        width: flight width.
        landing: landing depth along the flight.
        opening: width of the openings into the storeys.
    """

    rise: tuple[float, float] = (0.16, 0.19)
    tread: tuple[float, float] = (0.26, 0.30)
    width: float = 1.1
    landing: float = 1.2
    opening: float = 1.0

    def __post_init__(self) -> None:
        require_finite_fields(self)
        name = type(self).__name__
        require(0 < self.rise[0] <= self.rise[1] < 0.2, name, "rise", self.rise, "an increasing range in (0, 0.2) m")
        require(0 < self.tread[0] <= self.tread[1], name, "tread", self.tread, "an increasing positive range")
        require(self.width >= 0.6, name, "width", self.width, ">= 0.6 m")
        require(self.landing >= self.opening, name, "landing", self.landing, ">= opening")


def _steps(rise_total: float, rise: float) -> tuple[int, float]:
    """The number of risers and their exact height for a climb of ``rise_total``."""
    n = max(1, math.ceil(rise_total / rise - 1e-9))
    return n, rise_total / n


def _flight(x0: float, x1: float, z_start: float, direction: int, y0: float, n: int, rise: float, tread: float):
    """Solid step boxes of a flight climbing from ``y0`` along ``direction`` (+1 or -1) in z."""
    boxes = []
    for k in range(1, n):
        za, zb = z_start + direction * (k - 1) * tread, z_start + direction * k * tread
        boxes.append(box_mesh((x0, 0.0, min(za, zb), x1, y0 + k * rise, max(za, zb))))
    return boxes


def _boundary_rooms(rects: list[tuple[float, float, float, float]], x_edge: float) -> list[int]:
    return [i for i, r in enumerate(rects) if abs(r[2] - x_edge) < 1e-6]


def _fits(rects, rooms: list[int], z_centre: float, half: float) -> int | None:
    for i in rooms:
        if rects[i][1] + MARGIN <= z_centre - half and z_centre + half <= rects[i][3] - MARGIN:
            return i
    return None


def _place_openings(rects, kind: str, run: float, stairs: StairConfig, rng: np.random.Generator):
    """(ground room, ground z, upper room, upper z) of the two openings, or None where the plan has no
    outer wall long enough."""
    x_edge = max(r[2] for r in rects)
    rooms = _boundary_rooms(rects, x_edge)
    z_lo, z_hi = min(r[1] for r in rects), max(r[3] for r in rects)
    half = stairs.opening / 2
    offset = 0.0 if kind == "landing" else stairs.landing + run
    options = []
    for z in np.arange(z_lo + MARGIN + half, z_hi - MARGIN - half + 1e-9, 0.05):
        for sign in (1, -1) if kind == "straight" else (1,):
            zb = z + sign * offset
            # The tower runs from the landing at z along the flight (and back, for a switchback).
            far_end = z + sign * (offset + stairs.landing / 2) if kind == "straight" else z + run + 1.5 * stairs.landing
            tower = sorted((z - sign * stairs.landing / 2, far_end))
            a, b = _fits(rects, rooms, z, half), _fits(rects, rooms, zb, half)
            if a is not None and b is not None and z_lo <= tower[0] and tower[1] <= z_hi:
                options.append((a, snap_to_grid(float(z)), b, snap_to_grid(float(zb)), sign))
    if not options:
        return None
    return options[int(rng.integers(len(options)))]


def _merge(parts: list[tuple[Scene, float]], metadata: dict) -> Scene:
    """One scene of several, each raised by its height; object and room ids renumbered."""
    vertices, faces, face_object, colors, textures = [], [], [], [], []
    objects: dict[int, SceneObject] = {}
    rooms: list[Room] = []
    doors: list[dict] = []
    offset = 0
    for scene, lift in parts:
        id_base, room_base = len(objects), len(rooms)
        for obj in scene.objects.values():
            room = obj.room + room_base if obj.room >= 0 else -1
            objects[obj.id + id_base] = SceneObject(
                obj.id + id_base, obj.category, room, obj.name, obj.rgb, obj.texture, obj.colour, obj.material
            )
        rooms += [Room(r.id + room_base, r.type, r.rect, r.floor + lift) for r in scene.rooms]
        for door in scene.doors:
            moved = dict(door, floor=lift)
            moved["rooms"] = [r + room_base if r >= 0 else -1 for r in door["rooms"]]
            doors.append(moved)
        vertices.append(scene.vertices + np.array([0.0, lift, 0.0], np.float32))
        faces.append(scene.faces + offset)
        offset += len(scene.vertices)
        face_object.append(scene.face_object + id_base)
        colors.append(scene.face_colors)
        textures.append(scene.face_texture)
    return Scene(
        vertices=np.concatenate(vertices),
        faces=np.concatenate(faces),
        face_object=np.concatenate(face_object),
        face_colors=np.concatenate(colors),
        face_texture=np.concatenate(textures),
        objects=objects,
        rooms=rooms,
        floor_height=0.0,
        doors=doors,
        metadata=metadata,
    )


def generate_two_storey(
    seed: int, config: ApartmentConfig | None = None, kind: str | None = None, stairs: StairConfig | None = None
) -> Scene:
    """A two-storey home; the same arguments always give the same scene.

    Args:
        kind: ``straight`` or ``landing``; None draws one (a switchback where no wall is long enough for
            a straight flight).

    Raises:
        SceneError: the plan has no outer wall that takes the staircase (another seed will).
    """
    cfg = config or ApartmentConfig()
    stairs = stairs or StairConfig()
    require(kind is None or kind in STAIR_KINDS, "generate_two_storey", "kind", kind, f"one of {STAIR_KINDS}")
    rng = np.random.default_rng([seed, 2])
    rects, _ = room_layout(cfg, np.random.default_rng(seed))
    rise = float(rng.uniform(*stairs.rise))
    tread = round(float(rng.uniform(*stairs.tread)), 2)
    kinds = [kind] if kind else [str(k) for k in rng.permutation(STAIR_KINDS)]
    ground = generate_apartment(seed, cfg)
    ground_height = float(ground.metadata["wall_height"]) + SLAB  # floor to floor
    chosen = None
    for candidate in kinds:
        climb = ground_height if candidate == "straight" else ground_height / 2
        n, _ = _steps(climb, rise)
        run = (n - 1) * tread
        placed = _place_openings(rects, candidate, run, stairs, rng)
        if placed is not None:
            chosen = (candidate, placed)
            break
    if chosen is None:
        raise SceneError(f"house seed {seed}: no outer wall of the plan is long enough for a staircase")
    kind, (room_a, z_a, room_b, z_b, sign) = chosen
    x_edge = max(r[2] for r in rects)
    half = stairs.opening / 2
    ground = generate_apartment(
        seed, cfg, entrances=({"rooms": [room_a, -1], "axis": "x", "line": x_edge, "span": [z_a - half, z_a + half]},)
    )
    upper = generate_apartment(
        seed * 2 + 1,
        cfg,
        layout_seed=seed,
        entrances=({"rooms": [room_b, -1], "axis": "x", "line": x_edge, "span": [z_b - half, z_b + half]},),
    )
    upper_height = float(upper.metadata["wall_height"])
    tower = _stair_tower(x_edge, z_a, sign, kind, ground_height, upper_height, rise, tread, stairs)
    footprint = (min(r[0] for r in rects), min(r[1] for r in rects), x_edge, max(r[3] for r in rects))
    slab_builder = SceneBuilder()
    x0, z0, x1, z1 = footprint
    slab_builder.add("ceiling", None, [box_mesh((x0, ground_height - SLAB, z0, x1, ground_height, z1))])
    slab = slab_builder.build([], [], {})
    metadata = {
        "generator": TWO_STOREY_VERSION,
        "style": cfg.style,
        "seed": int(seed),
        "storeys": 2,
        "storey_heights": [0.0, round(ground_height, 4)],
        "stairs": kind,
        "navigable_space": "layered",
    }
    return _merge([(ground, 0.0), (upper, ground_height), (tower, 0.0), (slab, 0.0)], metadata)


def _stair_tower(
    x_edge: float,
    z_a: float,
    sign: int,
    kind: str,
    ground_height: float,
    upper_height: float,
    rise: float,
    tread: float,
    stairs: StairConfig,
) -> Scene:
    """The tower's walls, floor, ceiling and staircase, from the ground opening at z = ``z_a``."""
    builder = SceneBuilder()
    w, land = stairs.width, stairs.landing
    x0 = x_edge
    top = ground_height + upper_height
    if kind == "straight":
        n, step = _steps(ground_height, rise)
        run = (n - 1) * tread
        z_start = z_a + sign * land / 2
        z_end = z_start + sign * run
        lo, hi = sorted((z_a - sign * land / 2, z_end + sign * land))
        x1 = x0 + w
        steps = _flight(x0, x1, z_start, sign, 0.0, n, step, tread)
        za, zb = sorted((z_end, z_end + sign * land))
        steps.append(box_mesh((x0, 0.0, za, x1, ground_height, zb)))  # the top landing, solid
    else:
        n, step = _steps(ground_height / 2, rise)
        run = (n - 1) * tread
        lo, hi = z_a - land / 2, z_a + land / 2 + run + land
        x1 = x0 + 2 * w + WALL
        z_start = z_a + land / 2
        steps = _flight(x0, x0 + w, z_start, 1, 0.0, n, step, tread)
        z_mid = z_start + run
        steps.append(box_mesh((x0, 0.0, z_mid, x1, ground_height / 2, z_mid + land)))  # the half landing
        steps += _flight(x0 + w + WALL, x1, z_mid, -1, ground_height / 2, n, step, tread)
        # The top landing, a slab over the bottom one (2.4 m of headroom under it), and a rail-high
        # wall between the flights.
        steps.append(box_mesh((x0, ground_height - SLAB, lo, x1, ground_height, z_a + land / 2)))
        steps.append(box_mesh((x0 + w, 0.0, z_a + land / 2, x0 + w + WALL, ground_height / 2 + 1.0, z_mid)))
    room = Room(0, "hallway", (x0, lo, x1, hi))
    builder.add("floor", room, [quad_mesh(x0, lo, x1, hi, 0.0, up=True)])
    builder.add("floor", room, steps)
    builder.add("ceiling", room, [quad_mesh(x0, lo, x1, hi, top, up=False)])
    walls = [
        box_mesh((x1, 0.0, lo - WALL, x1 + WALL, top, hi + WALL)),
        box_mesh((x0, 0.0, lo - WALL, x1, top, lo)),
        box_mesh((x0, 0.0, hi, x1, top, hi + WALL)),
    ]
    builder.add("wall", room, walls)
    return builder.build([room], [], {})
