"""Furniture placed by room type, clear of the walls, the doorways and each other.

Pieces back onto walls, sit in corners or stand in the middle; chairs go round tables; rugs lie
anywhere (the agent walks over them). Large living and dining rooms may get a low wall below camera
height that cuts off a door-free strip: visible but unreachable, as in the paper's Figure 4.
"""

from __future__ import annotations

import numpy as np

from trajwp.sim.scene import Room
from trajwp.world.builder import SceneBuilder
from trajwp.world.furniture import Box, Placement, box_mesh, furniture_parts, place_parts

Rect = tuple[float, float, float, float]  # x0, z0, x1, z1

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

    def __init__(self, room: Room, doors: list[dict], wall_thickness: float, rng: np.random.Generator) -> None:
        self.room, self.rng = room, rng
        t = wall_thickness / 2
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


def low_wall_boxes(
    room: Room, doors: list[dict], wall_thickness: float, rng: np.random.Generator
) -> list[tuple[Box, bool]]:
    """A low wall across the room, cutting off a door-free strip (visible but unreachable) when there is
    one, else a partial low wall; (box, encloses) pairs."""
    x0, z0, x1, z1 = room.rect
    t = wall_thickness / 2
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


def furnish_room(
    builder: SceneBuilder,
    room: Room,
    doors: list[dict],
    rng: np.random.Generator,
    wall_thickness: float = 0.1,
    low_wall_probability: float = 0.6,
) -> None:
    """Add the furniture of ``room`` (by its type) and perhaps a low wall to ``builder``."""
    furnisher = _Furnisher(room, doors, wall_thickness, rng)
    if room.type in ("living room", "dining room") and room.area > 16 and rng.random() < low_wall_probability:
        for box, encloses in low_wall_boxes(room, doors, wall_thickness, rng):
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
