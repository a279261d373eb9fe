"""The ``cluttered`` style of the procedural apartments: geometry as awkward as a Matterport3D scan's.

On top of the rooms and doors of the ``clean`` style, a cluttered apartment has

- furniture at any yaw, and round or irregular pieces (round tables, pillars, plants, armchairs,
  stools, ottomans, bins, lamps), so obstacle edges do not line up with the polar grid;
- visible-but-unreachable geometry between the agent's climb height (0.2 m) and the cameras (1.25 m):
  half-height partitions, kitchen islands, railings, low shelves, free-standing sofas, the enclosing low
  walls of the ``clean`` style;
- floor clutter (boxes, bins, chairs pulled out, ottomans) and passages of ``passage_width`` between
  free-standing pieces and the walls;
- open-plan openings instead of some doors, L-shaped rooms (a full-height wall stub into the room) and
  walls off the axes (a diagonal wall across a corner);
- door thresholds below the climb height.

Placement is bookkept on a 5 cm occupancy raster per room, so any footprint (rotated rectangle, disc)
can be tested against every earlier one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from trajwp.sim.scene import Room
from trajwp.sim.semantics import FURNITURE_COLOURS, FURNITURE_STYLE, TEXTURE_MATERIALS, SurfaceStyle, surface_style
from trajwp.world.builder import SceneBuilder
from trajwp.world.furniture import ROUND_CATEGORIES, Placement, box_mesh, furniture_parts, place_parts

_CELL = 0.05  # metres: the occupancy raster of a room
_DOOR_CLEAR = 1.0  # metres kept free in front of a door, each side
_AGENT_CLEARANCE = 0.22  # metres: the agent's radius, the navigability grid's cell and its rasterisation


@dataclass(frozen=True)
class Footprint:
    """A piece's floor footprint: a rectangle ``w`` x ``d`` turned by ``angle`` (radians, the
    :class:`Placement` convention) about (x, z), or a disc of radius ``w / 2`` when ``round``."""

    x: float
    z: float
    w: float
    d: float
    angle: float = 0.0
    round: bool = False

    def contains(self, px: np.ndarray, pz: np.ndarray, grow: float = 0.0) -> np.ndarray:
        """bool mask of the points (px, pz) inside the footprint grown by ``grow`` metres."""
        dx, dz = px - self.x, pz - self.z
        if self.round:
            return np.hypot(dx, dz) <= self.w / 2 + grow
        c, s = math.cos(self.angle), math.sin(self.angle)
        # the inverse of Placement.apply: world offset -> local (x, z)
        lx, lz = dx * c - dz * s, dx * s + dz * c
        return (np.abs(lx) <= self.w / 2 + grow) & (np.abs(lz) <= self.d / 2 + grow)

    def half_extent(self) -> tuple[float, float]:
        """Half of the axis-aligned bounding box's (x, z) size, metres."""
        if self.round:
            return self.w / 2, self.w / 2
        c, s = abs(math.cos(self.angle)), abs(math.sin(self.angle))
        return 0.5 * (self.w * c + self.d * s), 0.5 * (self.w * s + self.d * c)


class RoomPlan:
    """The occupancy raster of one room: what is taken, what must stay free (doorways)."""

    def __init__(self, room: Room, doors: list[dict], wall_thickness: float) -> None:
        t = wall_thickness / 2
        x0, z0, x1, z1 = room.rect
        self.inner = (x0 + t, z0 + t, x1 - t, z1 - t)
        xs = np.arange(self.inner[0] + _CELL / 2, self.inner[2], _CELL)
        zs = np.arange(self.inner[1] + _CELL / 2, self.inner[3], _CELL)
        self.px, self.pz = np.meshgrid(xs, zs)
        self.taken = np.zeros(self.px.shape, bool)
        self.keep_out = np.zeros(self.px.shape, bool)
        self.door_cells: list[np.ndarray] = []  # per door, the cells just inside it
        for door in doors:
            if room.id not in door["rooms"]:
                continue
            s0, s1 = door["span"]
            line = door["line"]
            along, across = (self.pz, self.px) if door["axis"] == "x" else (self.px, self.pz)
            self.keep_out |= (np.abs(across - line) <= _DOOR_CLEAR) & (along >= s0 - 0.2) & (along <= s1 + 0.2)
            self.door_cells.append((np.abs(across - line) <= 0.4) & (along >= s0 + 0.15) & (along <= s1 - 0.15))

    def inside(self, shape: Footprint, margin: float = 0.0) -> bool:
        hx, hz = shape.half_extent()
        x0, z0, x1, z1 = self.inner
        return (
            shape.x - hx >= x0 + margin - 1e-6
            and shape.x + hx <= x1 - margin + 1e-6
            and shape.z - hz >= z0 + margin - 1e-6
            and shape.z + hz <= z1 - margin + 1e-6
        )

    def fits(self, shape: Footprint, gap: float, wall_margin: float = 0.0) -> bool:
        """Inside the room (``wall_margin`` from its walls), ``gap`` from everything taken, off the doorways."""
        if not self.inside(shape, wall_margin):
            return False
        if (shape.contains(self.px, self.pz, gap) & self.taken).any():
            return False
        return not (shape.contains(self.px, self.pz) & self.keep_out).any()

    def take(self, shape: Footprint) -> None:
        self.taken |= shape.contains(self.px, self.pz)

    def doors_connected(self) -> bool:
        """Whether every doorway of the room still reaches every other through free floor the agent
        fits (``_AGENT_CLEARANCE`` from anything taken and from the walls)."""
        if len(self.door_cells) < 2:
            return True
        padded = np.pad(self.taken, 1, constant_values=True)
        free = (ndimage.distance_transform_edt(~padded) * _CELL > _AGENT_CLEARANCE)[1:-1, 1:-1]
        labels, _ = ndimage.label(free)
        reached = [set(np.unique(labels[cells & free])) - {0} for cells in self.door_cells]
        if any(not r for r in reached):
            return False
        return bool(set.intersection(*reached))

    def take_if_passable(self, shape: Footprint) -> bool:
        """Take ``shape`` unless it cuts one doorway of the room off from another; True when taken."""
        before = self.taken.copy()
        self.take(shape)
        if self.doors_connected():
            return True
        self.taken = before
        return False


@dataclass(frozen=True)
class _Piece:
    category: str
    size: tuple[tuple[float, float], tuple[float, float], tuple[float, float]]  # w, d, h ranges (metres)
    mode: str  # "wall" backs onto a wall, "corner", "free" anywhere at any yaw, "passage" a passage off a wall
    count: tuple[int, int]
    chance: float
    clutter: bool = False  # scaled by the clutter density


# Per room type, what a cluttered room holds beyond its wall furniture.
_CLUTTER: dict[str, list[_Piece]] = {
    "living room": [
        _Piece("painting", ((0.6, 1.2), (0.03, 0.03), (1.9, 2.1)), "wall", (1, 2), 0.8),
        _Piece("fireplace", ((1.2, 1.6), (0.4, 0.5), (1.0, 1.2)), "wall", (1, 1), 0.35),
        _Piece("piano", ((1.4, 1.5), (0.55, 0.6), (1.1, 1.25)), "wall", (1, 1), 0.2),
        _Piece("vase", ((0.25, 0.35), (0.25, 0.35), (0.5, 0.8)), "corner", (1, 1), 0.4, True),
        _Piece("radiator", ((0.8, 1.2), (0.1, 0.1), (0.65, 0.7)), "wall", (1, 1), 0.3),
        _Piece("sofa", ((1.8, 2.3), (0.85, 0.95), (0.8, 0.9)), "passage", (1, 1), 0.6),
        _Piece("armchair", ((0.75, 0.9), (0.75, 0.9), (0.8, 0.95)), "free", (1, 2), 0.8),
        _Piece("round table", ((0.6, 0.9), (0.6, 0.9), (0.42, 0.5)), "free", (1, 1), 0.6),
        _Piece("partition", ((1.2, 2.4), (0.08, 0.1), (0.9, 1.15)), "passage", (1, 1), 0.5),
        _Piece("railing", ((1.5, 2.5), (0.06, 0.06), (0.9, 1.0)), "passage", (1, 1), 0.3),
        _Piece("ottoman", ((0.45, 0.6), (0.45, 0.6), (0.38, 0.45)), "free", (1, 2), 0.5, True),
        _Piece("lamp", ((0.35, 0.45), (0.35, 0.45), (1.4, 1.7)), "corner", (1, 2), 0.6, True),
        _Piece("pillar", ((0.3, 0.45), (0.3, 0.45), (2.4, 2.4)), "free", (1, 1), 0.25),
    ],
    "kitchen": [
        _Piece("stove", ((0.6, 0.75), (0.6, 0.65), (0.88, 0.92)), "wall", (1, 1), 0.8),
        _Piece("washing machine", ((0.6, 0.6), (0.6, 0.6), (0.85, 0.85)), "wall", (1, 1), 0.3),
        _Piece("clock", ((0.3, 0.35), (0.03, 0.03), (2.0, 2.1)), "wall", (1, 1), 0.5),
        _Piece("kitchen island", ((1.2, 2.0), (0.7, 1.0), (0.88, 0.95)), "passage", (1, 1), 0.7),
        _Piece("stool", ((0.35, 0.4), (0.35, 0.4), (0.62, 0.75)), "free", (1, 3), 0.7, True),
        _Piece("bin", ((0.3, 0.4), (0.3, 0.4), (0.35, 0.6)), "corner", (1, 1), 0.7, True),
        _Piece("box", ((0.3, 0.6), (0.3, 0.5), (0.25, 0.5)), "free", (1, 2), 0.4, True),
    ],
    "dining room": [
        _Piece("painting", ((0.6, 1.2), (0.03, 0.03), (1.9, 2.1)), "wall", (1, 2), 0.8),
        _Piece("clock", ((0.3, 0.35), (0.03, 0.03), (2.0, 2.1)), "wall", (1, 1), 0.4),
        _Piece("vase", ((0.25, 0.35), (0.25, 0.35), (0.5, 0.8)), "corner", (1, 1), 0.5, True),
        _Piece("round table", ((1.0, 1.3), (1.0, 1.3), (0.74, 0.77)), "free", (1, 1), 0.5),
        _Piece("shelf", ((0.9, 1.3), (0.35, 0.45), (0.8, 1.0)), "passage", (1, 1), 0.5),
        _Piece("partition", ((1.2, 2.0), (0.08, 0.1), (0.9, 1.15)), "passage", (1, 1), 0.3),
        _Piece("pillar", ((0.3, 0.45), (0.3, 0.45), (2.4, 2.4)), "free", (1, 1), 0.25),
        _Piece("plant", ((0.45, 0.6), (0.45, 0.6), (1.0, 1.0)), "free", (1, 2), 0.5, True),
    ],
    "bedroom": [
        _Piece("wardrobe", ((1.0, 1.6), (0.55, 0.65), (1.9, 2.1)), "wall", (1, 1), 0.6),
        _Piece("dresser", ((0.9, 1.4), (0.45, 0.55), (0.8, 1.1)), "wall", (1, 1), 0.6),
        _Piece("nightstand", ((0.4, 0.5), (0.35, 0.45), (0.5, 0.6)), "wall", (1, 2), 0.7),
        _Piece("mirror", ((0.5, 0.8), (0.03, 0.03), (1.9, 2.0)), "wall", (1, 1), 0.4),
        _Piece("suitcase", ((0.4, 0.5), (0.25, 0.3), (0.6, 0.7)), "free", (1, 1), 0.4, True),
        _Piece("laundry basket", ((0.4, 0.45), (0.4, 0.45), (0.5, 0.55)), "corner", (1, 1), 0.4, True),
        _Piece("armchair", ((0.7, 0.85), (0.7, 0.85), (0.8, 0.9)), "free", (1, 1), 0.4),
        _Piece("ottoman", ((0.4, 0.55), (0.4, 0.55), (0.38, 0.45)), "free", (1, 1), 0.5, True),
        _Piece("box", ((0.3, 0.6), (0.3, 0.5), (0.25, 0.5)), "free", (1, 3), 0.6, True),
        _Piece("lamp", ((0.35, 0.45), (0.35, 0.45), (1.4, 1.7)), "corner", (1, 1), 0.5, True),
        _Piece("bin", ((0.25, 0.35), (0.25, 0.35), (0.3, 0.45)), "free", (1, 1), 0.4, True),
    ],
    "office": [
        _Piece("painting", ((0.6, 1.0), (0.03, 0.03), (1.9, 2.1)), "wall", (1, 1), 0.6),
        _Piece("clock", ((0.3, 0.35), (0.03, 0.03), (2.0, 2.1)), "wall", (1, 1), 0.4),
        _Piece("radiator", ((0.8, 1.2), (0.1, 0.1), (0.65, 0.7)), "wall", (1, 1), 0.4),
        _Piece("armchair", ((0.7, 0.85), (0.7, 0.85), (0.8, 0.9)), "free", (1, 1), 0.5),
        _Piece("shelf", ((0.8, 1.2), (0.35, 0.4), (0.8, 1.0)), "passage", (1, 1), 0.5),
        _Piece("box", ((0.3, 0.6), (0.3, 0.5), (0.25, 0.5)), "free", (1, 3), 0.7, True),
        _Piece("bin", ((0.25, 0.35), (0.25, 0.35), (0.3, 0.45)), "free", (1, 1), 0.6, True),
        _Piece("stool", ((0.35, 0.4), (0.35, 0.4), (0.45, 0.5)), "free", (1, 1), 0.4, True),
    ],
    "bathroom": [
        _Piece("mirror", ((0.5, 0.8), (0.03, 0.03), (1.9, 2.0)), "wall", (1, 1), 0.8),
        _Piece("washing machine", ((0.6, 0.6), (0.6, 0.6), (0.85, 0.85)), "wall", (1, 1), 0.3),
        _Piece("laundry basket", ((0.4, 0.45), (0.4, 0.45), (0.5, 0.55)), "corner", (1, 1), 0.5, True),
        _Piece("bin", ((0.22, 0.3), (0.22, 0.3), (0.3, 0.4)), "corner", (1, 1), 0.6, True),
        _Piece("stool", ((0.3, 0.35), (0.3, 0.35), (0.45, 0.5)), "free", (1, 1), 0.3, True),
    ],
    "hallway": [
        _Piece("coat rack", ((0.4, 0.45), (0.4, 0.45), (1.7, 1.8)), "corner", (1, 1), 0.6),
        _Piece("umbrella stand", ((0.22, 0.28), (0.22, 0.28), (0.5, 0.6)), "corner", (1, 1), 0.4, True),
        _Piece("mirror", ((0.5, 0.8), (0.03, 0.03), (1.9, 2.0)), "wall", (1, 1), 0.5),
        _Piece("painting", ((0.6, 1.2), (0.03, 0.03), (1.9, 2.1)), "wall", (1, 2), 0.6),
        _Piece("suitcase", ((0.4, 0.5), (0.25, 0.3), (0.6, 0.7)), "free", (1, 1), 0.3, True),
        _Piece("plant", ((0.4, 0.55), (0.4, 0.55), (1.0, 1.0)), "free", (1, 2), 0.6, True),
        _Piece("box", ((0.3, 0.5), (0.3, 0.45), (0.25, 0.45)), "free", (1, 2), 0.5, True),
        _Piece("ottoman", ((0.4, 0.5), (0.4, 0.5), (0.38, 0.45)), "free", (1, 1), 0.4, True),
        _Piece("railing", ((1.2, 2.0), (0.06, 0.06), (0.9, 1.0)), "passage", (1, 1), 0.25),
    ],
}

# Wall furniture of every room type (the clean style's table, placed on the same raster).
_WALL_PIECES: dict[str, list[_Piece]] = {
    "bedroom": [
        _Piece("rug", ((1.6, 2.2), (1.2, 1.6), (0.01, 0.01)), "rug", (1, 1), 0.7),
        _Piece("bed", ((1.4, 1.8), (1.9, 2.1), (0.45, 0.55)), "wall", (1, 1), 1.0),
        _Piece("shelf", ((0.8, 1.2), (0.35, 0.45), (1.7, 2.0)), "wall", (1, 1), 0.8),
        _Piece("desk", ((1.0, 1.3), (0.55, 0.65), (0.72, 0.76)), "wall", (1, 1), 0.4),
        _Piece("plant", ((0.45, 0.6), (0.45, 0.6), (1.0, 1.0)), "corner", (1, 1), 0.6),
    ],
    "bathroom": [
        _Piece("bathtub", ((1.5, 1.7), (0.7, 0.8), (0.5, 0.6)), "wall", (1, 1), 0.8),
        _Piece("toilet", ((0.4, 0.45), (0.65, 0.7), (0.75, 0.8)), "wall", (1, 1), 1.0),
        _Piece("sink", ((0.55, 0.7), (0.45, 0.5), (0.85, 0.9)), "wall", (1, 1), 1.0),
    ],
    "kitchen": [
        _Piece("fridge", ((0.7, 0.8), (0.65, 0.75), (1.75, 1.9)), "wall", (1, 1), 1.0),
        _Piece("counter", ((1.6, 2.6), (0.6, 0.65), (0.88, 0.92)), "wall", (1, 2), 1.0),
        _Piece("sink", ((0.6, 0.8), (0.55, 0.6), (0.88, 0.92)), "wall", (1, 1), 0.7),
        _Piece("table", ((1.0, 1.4), (0.7, 0.9), (0.74, 0.77)), "free", (1, 1), 0.4),
    ],
    "living room": [
        _Piece("rug", ((2.0, 2.8), (1.5, 2.0), (0.01, 0.01)), "rug", (1, 1), 0.8),
        _Piece("tv stand", ((1.2, 1.6), (0.4, 0.45), (0.45, 0.55)), "wall", (1, 1), 0.9),
        _Piece("sofa", ((1.8, 2.4), (0.85, 0.95), (0.8, 0.9)), "wall", (1, 1), 0.6),
        _Piece("table", ((0.9, 1.2), (0.5, 0.7), (0.42, 0.47)), "free", (1, 1), 0.5),
        _Piece("shelf", ((0.8, 1.2), (0.35, 0.4), (1.7, 2.0)), "wall", (1, 2), 0.6),
        _Piece("plant", ((0.5, 0.7), (0.5, 0.7), (1.0, 1.0)), "corner", (1, 2), 0.8),
        _Piece("bench", ((1.0, 1.4), (0.35, 0.45), (0.43, 0.47)), "wall", (1, 1), 0.4),
    ],
    "dining room": [
        _Piece("table", ((1.4, 2.0), (0.85, 1.0), (0.74, 0.77)), "free", (1, 1), 0.6),
        _Piece("shelf", ((0.9, 1.3), (0.4, 0.45), (1.6, 1.9)), "wall", (1, 1), 0.6),
        _Piece("bench", ((1.2, 1.5), (0.35, 0.45), (0.43, 0.47)), "wall", (1, 1), 0.4),
    ],
    "office": [
        _Piece("desk", ((1.2, 1.6), (0.6, 0.75), (0.72, 0.76)), "wall", (1, 2), 1.0),
        _Piece("shelf", ((0.8, 1.2), (0.35, 0.4), (1.8, 2.0)), "wall", (1, 2), 0.9),
        _Piece("plant", ((0.45, 0.6), (0.45, 0.6), (1.0, 1.0)), "corner", (1, 1), 0.6),
        _Piece("rug", ((1.4, 1.8), (1.0, 1.4), (0.01, 0.01)), "rug", (1, 1), 0.4),
    ],
    "hallway": [
        _Piece("rug", ((1.8, 2.6), (0.7, 0.9), (0.01, 0.01)), "rug", (1, 1), 0.6),
        _Piece("bench", ((1.0, 1.3), (0.35, 0.4), (0.43, 0.47)), "wall", (1, 1), 0.5),
        _Piece("shelf", ((0.8, 1.0), (0.3, 0.35), (1.6, 1.9)), "wall", (1, 1), 0.4),
    ],
}
_CHAIR = (0.45, 0.45, 0.9)


def piece_style(category: str, rng: np.random.Generator) -> tuple[SurfaceStyle, str]:
    """A colour drawn for one piece (its category's own a quarter of the time) and a material matching its
    texture."""
    base = FURNITURE_STYLE.get(category, surface_style(category, None))
    if rng.random() < 0.25:
        rgb, name = base.rgb, base.colour_name
    else:
        rgb, name = FURNITURE_COLOURS[int(rng.integers(len(FURNITURE_COLOURS)))]
    materials = TEXTURE_MATERIALS[base.texture]
    return SurfaceStyle(rgb, name, base.texture), materials[int(rng.integers(len(materials)))]


class ClutteredFurnisher:
    """Furnishes one room of a cluttered apartment (see the module docstring).

    Args:
        passage_width: (low, high) metres of the passages left beside free-standing pieces.
        density: 0-1, how much floor clutter (0: none beyond the furniture).
    """

    def __init__(
        self,
        builder: SceneBuilder,
        room: Room,
        plan: RoomPlan,
        rng: np.random.Generator,
        passage_width: tuple[float, float],
        density: float,
    ) -> None:
        self.builder, self.room, self.plan, self.rng = builder, room, plan, rng
        self.passage_width, self.density = passage_width, density

    def _gap(self) -> float:
        return float(self.rng.uniform(*self.passage_width))

    def _candidate(self, w: float, d: float, mode: str, round_: bool) -> tuple[Placement, Footprint]:
        rng = self.rng
        x0, z0, x1, z1 = self.plan.inner
        if mode in ("wall", "corner"):
            k = int(rng.integers(4))  # back towards +z, +x, -z, -x
            fw, fd = (w, d) if k % 2 == 0 else (d, w)
            lo_x, hi_x, lo_z, hi_z = x0 + fw / 2, x1 - fw / 2, z0 + fd / 2, z1 - fd / 2
            if mode == "corner":
                x, z = (lo_x, hi_x)[int(rng.integers(2))], (lo_z, hi_z)[int(rng.integers(2))]
            else:
                x, z = rng.uniform(lo_x, max(lo_x, hi_x)), rng.uniform(lo_z, max(lo_z, hi_z))
            x, z = [(x, hi_z), (hi_x, z), (x, lo_z), (lo_x, z)][k]
            placement = Placement(float(x), float(z), k)
        else:
            yaw = float(rng.uniform(-math.pi, math.pi))
            placement = Placement(0.0, 0.0, 0, yaw)
            shape = Footprint(0.0, 0.0, w, d, placement.angle, round_)
            hx, hz = shape.half_extent()
            if mode == "passage":  # a passage of passage_width between the piece and one wall
                gap = self._gap()
                side = int(rng.integers(4))
                x = rng.uniform(x0 + hx, max(x0 + hx, x1 - hx))
                z = rng.uniform(z0 + hz, max(z0 + hz, z1 - hz))
                x, z = [(x, z0 + gap + hz), (x, z1 - gap - hz), (x0 + gap + hx, z), (x1 - gap - hx, z)][side]
            else:
                x = rng.uniform(x0 + hx, max(x0 + hx, x1 - hx))
                z = rng.uniform(z0 + hz, max(z0 + hz, z1 - hz))
            placement = Placement(float(x), float(z), 0, yaw)
        return placement, Footprint(placement.x, placement.z, w, d, placement.angle, round_)

    def place(self, piece: _Piece) -> bool:
        """Try to place one of ``piece``; True when it went in."""
        rng = self.rng
        w, d, h = (float(rng.uniform(*r)) for r in piece.size)
        round_ = piece.category in ROUND_CATEGORIES
        if round_:
            d = w
        for _ in range(40):
            placement, shape = self._candidate(w, d, "free" if piece.mode == "rug" else piece.mode, round_)
            if piece.mode == "rug":  # flat: anywhere, under anything
                break
            gap = 0.02 if piece.clutter and rng.random() < 0.3 else self._gap()
            if self.plan.fits(shape, gap if piece.mode != "passage" else 0.3) and self.plan.take_if_passable(shape):
                break
        else:
            return False
        style, material = piece_style(piece.category, rng)
        parts = place_parts(furniture_parts(piece.category, w, d, h), placement)
        self.builder.add(piece.category, self.room, parts, style=style, material=material)
        if piece.category in ("table", "round table", "desk", "kitchen island") and piece.mode != "rug":
            self._chairs_around(placement, w, d, piece.category)
        return True

    def _chairs_around(self, table: Placement, w: float, d: float, category: str) -> None:
        """Chairs (stools at an island) round a table, some pulled out and turned."""
        rng = self.rng
        cw, cd, ch = _CHAIR
        seat = "stool" if category == "kitchen island" else "chair"
        # (x, z, k) in the table's frame: a chair's back (its local +z) turned away from the table
        offsets = [(dx, d / 2 + cd / 2 + 0.05, 0) for dx in (-w / 4, w / 4)]
        offsets += [(dx, -(d / 2 + cd / 2 + 0.05), 2) for dx in (-w / 4, w / 4)]
        if category == "round table":
            offsets = [(0.0, d / 2 + cd / 2 + 0.05, 0), (0.0, -(d / 2 + cd / 2 + 0.05), 2)]
        style, material = piece_style(seat, rng)
        for dx, dz, k in offsets:
            if rng.random() < 0.25:
                continue
            pulled = float(rng.uniform(0.0, 0.35)) if rng.random() < 0.5 else 0.0
            jitter = float(rng.uniform(-0.5, 0.5)) if pulled else float(rng.uniform(-0.1, 0.1))
            local = np.array([[dx, dz + math.copysign(pulled, dz)]])
            x, z = table.apply(local)[0]
            placement = Placement(float(x), float(z), k, table.angle + jitter)
            shape = Footprint(placement.x, placement.z, cw, cd, placement.angle, seat == "stool")
            if not self.plan.fits(shape, 0.02) or not self.plan.take_if_passable(shape):
                continue
            size = (cw, cd, ch) if seat == "chair" else (0.38, 0.38, 0.7)
            parts = place_parts(furniture_parts(seat, *size), placement)
            self.builder.add(seat, self.room, parts, style=style, material=material)

    def furnish(self) -> None:
        rng = self.rng
        for piece in _WALL_PIECES[self.room.type] + _CLUTTER[self.room.type]:
            chance = piece.chance * (2 * self.density if piece.clutter else 1.0)
            if rng.random() >= min(1.0, chance):
                continue
            count = int(rng.integers(piece.count[0], piece.count[1] + 1))
            if piece.clutter:
                count = max(1, int(round(count * (0.5 + self.density) * self.room.area / 14.0)))
            for _ in range(count):
                self.place(piece)


def threshold_mesh(door: dict, wall_thickness: float, height: float) -> tuple[np.ndarray, np.ndarray]:
    """A door threshold: a strip ``height`` metres high across the opening, a little wider than the wall."""
    s0, s1 = door["span"]
    line, t = door["line"], wall_thickness / 2 + 0.04
    if door["axis"] == "x":
        return box_mesh((line - t, 0.0, s0, line + t, height, s1))
    return box_mesh((s0, 0.0, line - t, s1, height, line + t))


def rotated_wall(a: np.ndarray, b: np.ndarray, thickness: float, height: float) -> tuple[np.ndarray, np.ndarray]:
    """A full-height wall from floor point ``a`` to ``b`` (x, z), any direction."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    length = float(np.linalg.norm(b - a))
    direction = (b - a) / length
    centre = 0.5 * (a + b)
    # Local +x along the wall: Placement.apply maps local +x to (cos, -sin) of its angle.
    angle = math.atan2(-direction[1], direction[0])
    placement = Placement(float(centre[0]), float(centre[1]), 0, angle)
    return place_parts([(-length / 2, 0.0, -thickness / 2, length / 2, height, thickness / 2)], placement)[0]


def wall_footprint(a: np.ndarray, b: np.ndarray, thickness: float) -> Footprint:
    """The floor footprint of :func:`rotated_wall`."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    direction = b - a
    angle = math.atan2(-direction[1], direction[0])
    centre = 0.5 * (a + b)
    return Footprint(float(centre[0]), float(centre[1]), float(np.linalg.norm(direction)), thickness, angle)


def room_walls_off_axis(
    room: Room,
    plan: RoomPlan,
    rng: np.random.Generator,
    thickness: float,
    height: float,
    diagonal_probability: float,
    stub_probability: float,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Full-height walls inside a room: a diagonal across a door-free corner (a wall off the axes) and a
    stub from a wall into the room (an L-shaped room). Marked taken on ``plan``."""
    x0, z0, x1, z1 = plan.inner
    meshes = []
    if room.area > 9 and rng.random() < diagonal_probability:
        cx, cz = (x0, x1)[int(rng.integers(2))], (z0, z1)[int(rng.integers(2))]
        ax, bz = float(rng.uniform(0.8, 1.5)), float(rng.uniform(0.8, 1.5))
        sx, sz = (1 if cx == x0 else -1), (1 if cz == z0 else -1)
        a = np.array([cx + sx * ax, cz])
        b = np.array([cx, cz + sz * bz])
        near = (np.abs(plan.px - cx) <= ax + 0.5) & (np.abs(plan.pz - cz) <= bz + 0.5)
        if min(x1 - x0, z1 - z0) > 2 * max(ax, bz) + 0.8 and not (plan.keep_out & near).any():
            shape = wall_footprint(a, b, thickness)
            # the corner behind it is closed off: take the whole triangle's bounding box
            behind = (sx * (plan.px - cx) >= 0) & (sz * (plan.pz - cz) >= 0)
            behind &= (sx * (plan.px - cx) / ax + sz * (plan.pz - cz) / bz) <= 1.0 + 0.1
            plan.taken |= behind | shape.contains(plan.px, plan.pz)
            meshes.append(rotated_wall(a, b, thickness, height))
    if room.area > 14 and rng.random() < stub_probability:
        along_x = (x1 - x0) >= (z1 - z0)  # the stub runs across the room's long side
        if along_x:
            x = float(rng.uniform(x0 + 0.35 * (x1 - x0), x0 + 0.65 * (x1 - x0)))
            start = (z0, z1)[int(rng.integers(2))]
            length = float(rng.uniform(0.35, 0.55)) * (z1 - z0)
            end = start + (length if start == z0 else -length)
            a, b = np.array([x, start]), np.array([x, end])
        else:
            z = float(rng.uniform(z0 + 0.35 * (z1 - z0), z0 + 0.65 * (z1 - z0)))
            start = (x0, x1)[int(rng.integers(2))]
            length = float(rng.uniform(0.35, 0.55)) * (x1 - x0)
            end = start + (length if start == x0 else -length)
            a, b = np.array([start, z]), np.array([end, z])
        shape = wall_footprint(a, b, thickness)
        if plan.fits(shape, 0.6) and plan.take_if_passable(shape):
            lo, hi = np.minimum(a, b), np.maximum(a, b)
            t = thickness / 2
            box = (lo[0] - t, 0.0, lo[1] - t, hi[0] + t, height, hi[1] + t)
            meshes.append(box_mesh(box))
    return meshes
