"""The instruction generator: a path cut into legs, each leg's clauses drawn from the phrase tables, the
least informative dropped to keep R2R's length, and the text assembled into sentences."""

from __future__ import annotations

import itertools
import math

import numpy as np

from trajwp.data.instructions.landmarks import (
    LANDMARK_DISTANCE,
    STOP_DISTANCE,
    Mention,
    _Landmark,
    _landmarks,
    _on_storey,
    _rect_distance,
    segment_distances,
)
from trajwp.data.instructions.phrases import (
    _BETWEEN,
    _DOWN_STAIRS,
    _ENTER,
    _EXIT,
    _FOLLOWING,
    _HEIGHT,
    _JOIN,
    _LOCATION,
    _MOVE,
    _MOVE_FAR,
    _NUMBERS,
    _OPENER,
    _PASS,
    _ROOM_SIZE,
    _ROUND,
    _SET_OFF,
    _SHADE,
    _SHADE_WORDS,
    _SHARP_TURN,
    _SIZE,
    _SLIGHT_TURN,
    _STOP_AT,
    _STOP_BARE,
    _STOP_IN,
    _THROUGH_DOOR,
    _THROUGH_OPENING,
    _THROUGH_ROOM,
    _TURN,
    _UP_STAIRS,
    CATEGORY_WORDS,
    ROOM_WORDS,
)
from trajwp.geometry import heading_towards, wrap_angle
from trajwp.sim.scene import Room, Scene
from trajwp.sim.semantics import ROOM_STYLE

_STRAIGHT = math.radians(30.0)
_AROUND = math.radians(135.0)
_MAX_CLAUSES = 3  # besides the stop: R2R's instructions are two or three short sentences
_STAIR_RISE = 0.5  # metres of height over one path segment that make it a climb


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
        text, mentions, _ = self.describe_aligned(nodes, start_heading, rng)
        return text, mentions

    def describe_aligned(
        self, nodes: np.ndarray, start_heading: float, rng: np.random.Generator
    ) -> tuple[str, list[Mention], tuple[int, ...] | None]:
        """The instruction, its mentions and each sentence's path segment (the same draws as
        :meth:`describe`): sentence k (ended by its ".") describes the walk up to the segment from node
        ``segments[k]`` to the next (its last clause's); the stop's sentence has ``len(nodes) - 1``, the
        goal. None where the text's sentences cannot be told apart from its clauses' (a clause with a
        "." of its own)."""
        xyz = np.asarray(nodes, dtype=np.float64)
        xz, heights = xyz[:, [0, 2]], xyz[:, 1]
        headings = [heading_towards(*(b - a)) for a, b in itertools.pairwise(xz)]
        rooms = [self._room(p) for p in xyz]
        pick = lambda options: options[int(rng.integers(len(options)))]  # noqa: E731
        mentions: list[Mention] = []
        # (priority, clause, path segment): the lowest priorities are dropped first to keep the length
        clauses: list[tuple[float, str, int]] = []

        first = _turn_word(float(wrap_angle(headings[0] - start_heading)))
        if first:
            clauses.append((3.0, pick(_SET_OFF[first]), 0))
        if rooms[0] and rooms[1] is not rooms[0]:
            clauses.append((2.5, pick(_EXIT).format(room=self._room_name(rooms[0], rng)), 0))
        elif not first or rng.random() < 0.4:
            move = pick(_MOVE)
            if rooms[0] and rng.random() < 0.4:
                move += " " + pick(_THROUGH_ROOM).format(room=self._room_name(rooms[0], rng))
            clauses.append((1.0, move, 0))
        mentioned: set[int] = set()
        climbing = 0
        for i in range(len(headings)):
            rise = heights[i + 1] - heights[i]
            direction = 0 if abs(rise) < _STAIR_RISE else (1 if rise > 0 else -1)
            if direction and direction != climbing:
                clauses.append((3.5, pick(_UP_STAIRS if direction > 0 else _DOWN_STAIRS), i))  # always kept
            climbing = direction
            if i > 0:
                turn = _turn_word(float(wrap_angle(headings[i] - headings[i - 1])))
                entered = rooms[i] if rooms[i] and rooms[i] is not rooms[i - 1] else None
                if entered:
                    clauses.append((2.5, self._entering(rooms[i - 1], entered, turn, rng, pick), i))
                elif turn:
                    delta = float(wrap_angle(headings[i] - headings[i - 1]))
                    clauses.append((2.0, self._turn_phrase(turn, delta, pick), i))
                elif rng.random() < 0.4:
                    length = float(np.linalg.norm(xz[i + 1] - xz[i]))
                    if 2 <= round(length) < len(_NUMBERS):
                        clauses.append((1.2 + rng.random(), pick(_MOVE_FAR).format(n=_NUMBERS[round(length)]), i))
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
                clauses.append((2.0 + rng.random(), pick(_BETWEEN).format(a=phrase, b=second), i))
            else:
                clauses.append((2.0 + rng.random(), pick(_PASS).format(thing=phrase, side=side), i))
        while len(clauses) > _MAX_CLAUSES:
            clauses.pop(int(np.argmin([p for p, _, _ in clauses])))
        kept = [c for _, c, _ in clauses]
        mentions = [m for m in mentions if any(m.phrase in c for c in kept)]
        stop, stop_mention = self._stop(xz, rooms, rng, pick, float(heights[-1]))
        if stop_mention:
            mentions.append(stop_mention)
        text, sentence_clauses = self._text(kept, stop, rng, pick)
        segments = [clauses[c][2] if c is not None else len(xz) - 1 for c in sentence_clauses]
        return text, mentions, tuple(segments) if len(segments) == text.count(".") else None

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
    def _text(clauses: list[str], stop: str, rng, pick) -> tuple[str, list[int | None]]:
        """Clauses joined into sentences of one or two, then the stop; and per sentence of the text (each
        "."), the index of its last clause (a join that ends a sentence leaves the pair's first clause
        in one and its second in the next; None: the stop)."""
        sentences = []
        sentence_clauses: list[int | None] = []
        for start in range(0, len(clauses), 2):
            pair = clauses[start : start + 2]
            opener = pick(_OPENER) if start > 0 or rng.random() < 0.3 else ""
            after = sentences[-1].split()[-1] if sentences else ""
            text = _placed(opener, first=start == 0, last=start + 2 >= len(clauses), after=after) + pair[0]
            if len(pair) == 2:
                join = pick(_JOIN)
                text += join + pair[1]
                sentence_clauses.extend([start] * min(1, join.count(".")) + [start + 1] * max(1, join.count(".")))
            else:
                sentence_clauses.append(start)
            sentences.append(text)
        sentences.append(stop)
        sentence_clauses.append(None)
        return " ".join(_capitalise(s) + "." for s in sentences).replace(". .", "."), sentence_clauses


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
