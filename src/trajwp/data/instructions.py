"""Instructions generated from a path and its scene, shaped after R2R's.

A path's instruction says how to set off (turn left / right / around), which rooms it leaves and
enters, the turns at its nodes (from the heading change there), the salient objects it passes (by
colour and category, on which side) and where to stop ("stop next to the white fridge"). Every clause
has several templates, and each instruction of a path draws its own, so wording varies as between
R2R's three annotators. Example: "Turn around and walk out of the bedroom. Go past the gray sofa on
your left, then turn right into the kitchen. Stop next to the white fridge."
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from trajwp.geometry import heading_towards, wrap_angle
from trajwp.sim.scene import Scene
from trajwp.sim.semantics import FURNITURE_STYLE

_STRAIGHT = math.radians(30.0)
_AROUND = math.radians(135.0)
_LANDMARK_DISTANCE = 1.0  # metres from the path segment to the object's footprint
_STOP_DISTANCE = 2.0  # metres from the goal to the object it names

_SET_OFF = {
    "left": ["turn left", "turn to your left", "make a left"],
    "right": ["turn right", "turn to your right", "make a right"],
    "around": ["turn around", "turn around and face the other way", "turn back"],
}
_EXIT = ["exit the {room}", "walk out of the {room}", "leave the {room}", "go out of the {room}"]
_WALK = ["walk forward", "go straight ahead", "walk straight", "head forward"]
_ENTER = ["enter the {room}", "walk into the {room}", "go into the {room}", "continue into the {room}"]
_TURN = {
    "left": ["turn left", "take a left", "go left"],
    "right": ["turn right", "take a right", "go right"],
    "around": ["turn around", "turn back around"],
}
_PASS = [
    "walk past the {thing}",
    "go past the {thing} on your {side}",
    "pass the {thing}",
    "walk by the {thing} on your {side}",
    "keep the {thing} on your {side}",
]
_STOP_AT = ["stop next to the {thing}", "wait by the {thing}", "stop in front of the {thing}", "stop near the {thing}"]
_STOP_IN = ["stop in the {room}", "wait in the {room}", "stop once you are in the {room}"]
_STOP_BARE = ["stop there", "stop after about {metres} meters", "wait there"]
_JOIN = [" and ", ", then ", " and then "]


@dataclass(frozen=True)
class _Landmark:
    object_id: int
    phrase: str
    centre: np.ndarray  # (x, z)
    rect: tuple[float, float, float, float]
    area: float


def _landmarks(scene: Scene) -> list[_Landmark]:
    marks = []
    for obj in scene.objects.values():
        if obj.category not in FURNITURE_STYLE:
            continue
        lo, hi = scene.object_bounds(obj.id)
        colour = FURNITURE_STYLE[obj.category].colour_name
        rect = (float(lo[0]), float(lo[2]), float(hi[0]), float(hi[2]))
        centre = np.array([(rect[0] + rect[2]) / 2, (rect[1] + rect[3]) / 2])
        marks.append(
            _Landmark(obj.id, f"{colour} {obj.category}", centre, rect, (rect[2] - rect[0]) * (rect[3] - rect[1]))
        )
    return marks


def _rect_distance(rect: tuple[float, float, float, float], point: np.ndarray) -> float:
    dx = max(rect[0] - point[0], 0.0, point[0] - rect[2])
    dz = max(rect[1] - point[1], 0.0, point[1] - rect[3])
    return math.hypot(dx, dz)


def _segment_distance(rect: tuple[float, float, float, float], a: np.ndarray, b: np.ndarray) -> float:
    return min(_rect_distance(rect, a + t * (b - a)) for t in np.linspace(0.0, 1.0, 9))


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

    def _room(self, point: np.ndarray) -> str | None:
        room = self.scene.room_at(float(point[0]), float(point[1]))
        return room.type if room else None

    def describe(self, nodes: np.ndarray, start_heading: float, rng: np.random.Generator) -> str:
        """One instruction for the path through ``nodes`` ((K, 3) world points) starting at ``start_heading``."""
        xz = np.asarray(nodes, dtype=np.float64)[:, [0, 2]]
        headings = [heading_towards(*(b - a)) for a, b in itertools.pairwise(xz)]
        rooms = [self._room(p) for p in xz]
        pick = lambda options: options[int(rng.integers(len(options)))]  # noqa: E731
        sentences: list[list[str]] = [[]]

        first = _turn_word(float(wrap_angle(headings[0] - start_heading)))
        if first:
            sentences[-1].append(pick(_SET_OFF[first]))
        if rooms[0] and rooms[1] != rooms[0]:
            sentences[-1].append(pick(_EXIT).format(room=rooms[0]))
        elif not first or rng.random() < 0.5:
            sentences[-1].append(pick(_WALK) + (f" through the {rooms[0]}" if rooms[0] and rng.random() < 0.5 else ""))
        mentioned: set[str] = set()
        for i in range(len(headings)):
            if i > 0:
                turn = _turn_word(float(wrap_angle(headings[i] - headings[i - 1])))
                entered = rooms[i] if rooms[i] and rooms[i] != rooms[i - 1] else None
                if turn and entered and rng.random() < 0.5:
                    sentences[-1].append(f"{pick(_TURN[turn])} into the {entered}")
                else:
                    if entered:
                        sentences[-1].append(pick(_ENTER).format(room=entered))
                    if turn:
                        sentences[-1].append(pick(_TURN[turn]))
            mark = self._passed(xz[i], xz[i + 1], mentioned)
            if mark is not None and rng.random() < 0.55:
                mentioned.add(mark.phrase)
                side = self._side(xz[i], xz[i + 1], mark.centre)
                sentences[-1].append(pick(_PASS).format(thing=mark.phrase, side=side))
            if len(sentences[-1]) >= 2 and i < len(headings) - 1:
                sentences.append([])
        sentences.append([self._stop(xz, rooms, pick)])
        return " ".join(self._sentence(s, pick) for s in sentences if s)

    def _passed(self, a: np.ndarray, b: np.ndarray, mentioned: set[str]) -> _Landmark | None:
        near = [
            m
            for m in self.landmarks
            if m.phrase not in mentioned and _segment_distance(m.rect, a, b) <= _LANDMARK_DISTANCE
        ]
        return max(near, key=lambda m: m.area) if near else None

    @staticmethod
    def _side(a: np.ndarray, b: np.ndarray, point: np.ndarray) -> str:
        d = b - a
        left = np.array([d[1], -d[0]])  # the direction's left in (x, z): a +90° yaw
        return "left" if float((point - a) @ left) > 0 else "right"

    def _stop(self, xz: np.ndarray, rooms: list[str | None], pick) -> str:
        goal = xz[-1]
        near = [m for m in self.landmarks if _rect_distance(m.rect, goal) <= _STOP_DISTANCE]
        if near:
            best = min(near, key=lambda m: _rect_distance(m.rect, goal))
            return pick(_STOP_AT).format(thing=best.phrase)
        if rooms[-1]:
            return pick(_STOP_IN).format(room=rooms[-1])
        metres = int(round(float(np.linalg.norm(np.diff(xz, axis=0), axis=1).sum())))
        return pick(_STOP_BARE).format(metres=metres)

    @staticmethod
    def _sentence(clauses: list[str], pick) -> str:
        text = clauses[0]
        for clause in clauses[1:]:
            text += pick(_JOIN) + clause
        return text[0].upper() + text[1:] + "."
