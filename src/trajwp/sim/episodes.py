"""Episodes in the R2R-CE format: ``{split}.json.gz`` and ``{split}_gt.json.gz``, read and written.

Schema (REFERENCE.md): the top level holds ``episodes`` and ``instruction_vocab``; an episode has
``episode_id``, ``trajectory_id``, ``scene_id``, ``start_position`` [x, y, z], ``start_rotation``
[x, y, z, w], ``info.geodesic_distance``, ``goals`` [{``position``, ``radius``}], ``reference_path`` and
``instruction`` {``instruction_text``, ``instruction_tokens``}; the test split has no goals, info or
reference path. The ``_gt`` file maps str(episode_id) to ``locations``, ``actions`` and
``forward_steps``. The reader validates every field and names the file, the episode and the field.
"""

from __future__ import annotations

import gzip
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from trajwp.atomic import write_bytes_atomic
from trajwp.errors import TrajwpError
from trajwp.geometry import heading_from_quaternion

PAD_INDEX = 0
UNK_INDEX = 1
PAD_TOKEN, UNK_TOKEN = "<PAD>", "<UNK>"
MAX_INSTRUCTION_TOKENS = 200
# VLN-CE's tokenizer (habitat's VocabDict): split on anything but word characters and hyphens,
# lower case, keep "'s" as a token of its own, drop commas and question marks.
_SPLIT = re.compile(r"([^\w-]+)")


class EpisodeError(TrajwpError):
    """An episode file with a missing or mistyped field, or an episode that cannot be run."""


def tokenize(text: str) -> list[str]:
    """Words of an instruction exactly as VLN-CE's ``VocabDict.tokenize`` splits them (so "'s" ends up
    as "'" and "s")."""
    text = text.lower().replace("'s", " 's")
    for removed in (",", "?"):
        text = text.replace(removed, "")
    return [t.strip() for t in _SPLIT.split(text) if t.strip()]


@dataclass(frozen=True)
class InstructionVocab:
    """A word-level vocabulary: ``word_list[0]`` is PAD, ``word_list[1]`` UNK."""

    word_list: tuple[str, ...]

    @classmethod
    def build(cls, texts: list[str], min_count: int = 1) -> InstructionVocab:
        """From instruction texts: PAD, UNK, then words by falling frequency (ties alphabetical)."""
        counts: dict[str, int] = {}
        for text in texts:
            for token in tokenize(text):
                counts[token] = counts.get(token, 0) + 1
        words = sorted((w for w, c in counts.items() if c >= min_count), key=lambda w: (-counts[w], w))
        return cls((PAD_TOKEN, UNK_TOKEN, *words))

    def extended(self, texts: list[str]) -> InstructionVocab:
        """This vocabulary with the words of ``texts`` it lacks appended, by falling frequency (ties
        alphabetical): every word keeps its id, so token ids encoded with this one stay valid."""
        known = set(self.word_list)
        added = InstructionVocab.build(texts).word_list[2:]
        return InstructionVocab((*self.word_list, *(w for w in added if w not in known)))

    @property
    def stoi(self) -> dict[str, int]:
        return {w: i for i, w in enumerate(self.word_list)}

    def encode(self, text: str, length: int = MAX_INSTRUCTION_TOKENS) -> list[int]:
        """Token ids of ``text``, unknown words as UNK, truncated and padded with PAD to ``length``."""
        stoi = self.stoi
        ids = [stoi.get(t, UNK_INDEX) for t in tokenize(text)][:length]
        return ids + [PAD_INDEX] * (length - len(ids))

    def unknown_share(self, texts: list[str]) -> float:
        """The share of the words of ``texts`` (as :func:`tokenize` splits them) that this vocabulary
        does not hold, in [0, 1]; 0 for no words."""
        stoi = self.stoi
        words = [t for text in texts for t in tokenize(text)]
        return sum(t not in stoi for t in words) / len(words) if words else 0.0

    @classmethod
    def read(cls, path: str | os.PathLike[str]) -> InstructionVocab:
        """A vocabulary file: JSON with ``word_list`` (a navigator's ``vocab.json``, or R2R-CE's
        ``instruction_vocab``), PAD and UNK first.

        Raises:
            EpisodeError: the file is missing or unreadable, or its ``word_list`` is not a list of distinct
                strings that starts with PAD and UNK (named).
        """
        path = Path(path)
        try:
            data = json.loads(path.read_bytes())
        except FileNotFoundError as exc:
            raise EpisodeError(f"{path}: no vocabulary file") from exc
        except (OSError, ValueError) as exc:
            raise EpisodeError(f"{path}: not a readable vocabulary file ({type(exc).__name__}: {exc})") from exc
        words = data.get("word_list") if isinstance(data, dict) else None
        if not isinstance(words, list) or not all(isinstance(w, str) for w in words):
            raise EpisodeError(f"{path}: field 'word_list' must be a list of words")
        if words[:2] != [PAD_TOKEN, UNK_TOKEN] or len(set(words)) != len(words):
            raise EpisodeError(
                f"{path}: field 'word_list' must start with {PAD_TOKEN!r}, {UNK_TOKEN!r} and hold each word once "
                f"(starts {words[:2]}, {len(words) - len(set(words))} repeated)"
            )
        return cls(tuple(words))

    def write(self, path: str | os.PathLike[str]) -> Path:
        """Write ``{"word_list": [...]}`` atomically (what :meth:`read` reads)."""
        return write_bytes_atomic(Path(path), json.dumps({"word_list": list(self.word_list)}).encode())

    def to_json(self) -> dict[str, Any]:
        stoi = self.stoi
        return {
            "word_list": list(self.word_list),
            "word2idx_dict": stoi,
            "stoi": stoi,
            "itos": list(self.word_list),
            "num_vocab": len(self.word_list),
            "UNK_INDEX": UNK_INDEX,
            "PAD_INDEX": PAD_INDEX,
        }


@dataclass(frozen=True)
class Goal:
    position: tuple[float, float, float]
    radius: float = 3.0


@dataclass(frozen=True)
class Episode:
    """One R2R-CE episode (one instruction of one trajectory)."""

    episode_id: int
    trajectory_id: int
    scene_id: str
    start_position: tuple[float, float, float]
    start_rotation: tuple[float, float, float, float]  # [x, y, z, w]
    instruction_text: str
    instruction_tokens: tuple[int, ...] = ()
    goals: tuple[Goal, ...] = ()
    reference_path: tuple[tuple[float, float, float], ...] = ()
    geodesic_distance: float | None = None

    @property
    def start_heading(self) -> float:
        """The start rotation as a Habitat yaw, radians."""
        return heading_from_quaternion(self.start_rotation)

    @property
    def goal_position(self) -> np.ndarray:
        if not self.goals:
            raise EpisodeError(f"episode {self.episode_id} has no goal (a test-split episode)")
        return np.asarray(self.goals[0].position, dtype=np.float64)

    def to_json(self) -> dict[str, Any]:
        data: dict[str, Any] = {
            "episode_id": self.episode_id,
            "trajectory_id": self.trajectory_id,
            "scene_id": self.scene_id,
            "start_position": list(self.start_position),
            "start_rotation": list(self.start_rotation),
            "instruction": {
                "instruction_text": self.instruction_text,
                "instruction_tokens": list(self.instruction_tokens),
            },
        }
        if self.goals:
            data["goals"] = [{"position": list(g.position), "radius": g.radius} for g in self.goals]
            data["reference_path"] = [list(p) for p in self.reference_path]
            data["info"] = {"geodesic_distance": self.geodesic_distance}
        return data


@dataclass(frozen=True)
class GroundTruth:
    """The oracle's dense path of an episode: ``locations`` (start + after each forward step), ``actions``
    (0 STOP, 1 FORWARD, 2 LEFT, 3 RIGHT, ending in 0) and ``forward_steps``."""

    locations: tuple[tuple[float, float, float], ...]
    actions: tuple[int, ...]
    forward_steps: int

    def to_json(self) -> dict[str, Any]:
        return {
            "locations": [list(p) for p in self.locations],
            "actions": list(self.actions),
            "forward_steps": self.forward_steps,
        }


@dataclass
class EpisodeSplit:
    """A split: its episodes, vocabulary and (when the ``_gt`` file exists) ground truth by episode id."""

    episodes: list[Episode]
    vocab: InstructionVocab
    ground_truth: dict[int, GroundTruth] = field(default_factory=dict)


class _Checker:
    """Field validation that names the file, the episode and the field."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, where: str, message: str) -> EpisodeError:
        return EpisodeError(f"{self.path}: {where}: {message}")

    def get(self, obj: Any, key: str, where: str, kinds: type | tuple[type, ...]) -> Any:
        if not isinstance(obj, dict) or key not in obj:
            raise self.fail(where, f"missing field '{key}'")
        value = obj[key]
        if isinstance(value, bool) or not isinstance(value, kinds):
            names = kinds.__name__ if isinstance(kinds, type) else " or ".join(k.__name__ for k in kinds)
            raise self.fail(where, f"field '{key}' must be {names}, got {type(value).__name__} {value!r:.60}")
        return value

    def distance(self, obj: Any, key: str, where: str, positive: bool = False) -> float:
        """A finite length in metres, >= 0 (> 0 with ``positive``)."""
        value = self.get(obj, key, where, (int, float))
        if not math.isfinite(value) or value < 0 or (positive and value == 0):
            rule = "a finite number " + ("> 0" if positive else ">= 0")
            raise self.fail(where, f"field '{key}' must be {rule} metres, got {value!r}")
        return float(value)

    def vector(self, obj: Any, key: str, where: str, size: int) -> tuple[float, ...]:
        value = self.get(obj, key, where, list)
        if len(value) != size or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            raise self.fail(where, f"field '{key}' must be {size} numbers, got {value!r:.80}")
        if not all(math.isfinite(v) for v in value):
            raise self.fail(where, f"field '{key}' has a NaN or infinite value: {value}")
        return tuple(float(v) for v in value)


def _read_json_gz(path: Path) -> Any:
    if not path.is_file():
        raise EpisodeError(f"episode file not found: {path}")
    try:
        with gzip.open(path, "rt", encoding="utf-8") as handle:
            return json.load(handle)
    except (OSError, EOFError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise EpisodeError(f"{path}: not a readable .json.gz ({exc})") from exc


def _parse_episode(check: _Checker, raw: Any, index: int) -> Episode:
    where = f"episodes[{index}]"
    episode_id = check.get(raw, "episode_id", where, (int, str))
    try:
        episode_id = int(episode_id)
    except ValueError:
        raise check.fail(where, f"field 'episode_id' must be an integer, got {episode_id!r}") from None
    where = f"episode {episode_id}"
    trajectory_id = check.get(raw, "trajectory_id", where, int) if "trajectory_id" in raw else episode_id
    scene_id = check.get(raw, "scene_id", where, str)
    start = check.vector(raw, "start_position", where, 3)
    rotation = check.vector(raw, "start_rotation", where, 4)
    if abs(np.linalg.norm(rotation) - 1.0) > 1e-2:
        raise check.fail(where, f"field 'start_rotation' is not a unit quaternion [x, y, z, w]: {list(rotation)}")
    instruction = check.get(raw, "instruction", where, dict)
    text = check.get(instruction, "instruction_text", f"{where}: instruction", str)
    tokens = tuple(instruction.get("instruction_tokens", ()))
    if not all(isinstance(t, int) and not isinstance(t, bool) for t in tokens):
        raise check.fail(where, "field 'instruction.instruction_tokens' must be a list of integers")
    goals: tuple[Goal, ...] = ()
    reference: tuple[tuple[float, float, float], ...] = ()
    geodesic = None
    if "goals" in raw:
        raw_goals = check.get(raw, "goals", where, list)
        if not raw_goals:
            raise check.fail(where, "field 'goals' is empty")
        parsed = []
        for k, goal in enumerate(raw_goals):
            position = check.vector(goal, "position", f"{where}: goals[{k}]", 3)
            radius = (
                check.distance(goal, "radius", f"{where}: goals[{k}]", positive=True)
                if isinstance(goal, dict) and "radius" in goal
                else 3.0
            )
            parsed.append(Goal(position, radius))  # type: ignore[arg-type]
        goals = tuple(parsed)
        raw_reference = check.get(raw, "reference_path", where, list)
        reference = tuple(
            check.vector({"p": p}, "p", f"{where}: reference_path[{k}]", 3) for k, p in enumerate(raw_reference)
        )  # type: ignore[misc]
        info = check.get(raw, "info", where, dict)
        geodesic = check.distance(info, "geodesic_distance", f"{where}: info")
    return Episode(episode_id, int(trajectory_id), scene_id, start, rotation, text, tokens, goals, reference, geodesic)  # type: ignore[arg-type]


def read_split(path: str | os.PathLike[str], gt_path: str | os.PathLike[str] | None = None) -> EpisodeSplit:
    """Read (and validate) an R2R-CE ``{split}.json.gz``; its ``{split}_gt.json.gz`` beside it is read too
    when present (or from ``gt_path``).

    Raises:
        EpisodeError: a missing file, a missing or mistyped field, a goal radius or geodesic distance that
            is not a finite length (named with its episode), or a ``_gt`` file without an episode's entry.
    """
    path = Path(path)
    check = _Checker(path)
    data = _read_json_gz(path)
    raw_episodes = check.get(data, "episodes", "top level", list)
    vocab_raw = data.get("instruction_vocab", {"word_list": [PAD_TOKEN, UNK_TOKEN]}) if isinstance(data, dict) else {}
    words = check.get(vocab_raw, "word_list", "instruction_vocab", list)
    episodes = [_parse_episode(check, raw, i) for i, raw in enumerate(raw_episodes)]
    seen: set[int] = set()
    for episode in episodes:
        if episode.episode_id in seen:
            raise check.fail(f"episode {episode.episode_id}", "duplicate episode_id")
        seen.add(episode.episode_id)
    split = EpisodeSplit(episodes, InstructionVocab(tuple(str(w) for w in words)))
    gt_file = Path(gt_path) if gt_path else path.with_name(path.name.replace(".json.gz", "_gt.json.gz"))
    if gt_file.is_file():
        split.ground_truth = read_ground_truth(gt_file)
        for episode in episodes:  # an episode without its dense path would drop out of nDTW's mean
            if episode.goals and episode.episode_id not in split.ground_truth:
                raise EpisodeError(
                    f"{gt_file}: no entry for episode {episode.episode_id} of {path.name} (every episode with a "
                    "goal needs its ground-truth path, or its nDTW would be left out of the mean)"
                )
    return split


def read_ground_truth(path: str | os.PathLike[str]) -> dict[int, GroundTruth]:
    """Read a ``{split}_gt.json.gz``: episode id -> :class:`GroundTruth`."""
    path = Path(path)
    check = _Checker(path)
    data = _read_json_gz(path)
    if not isinstance(data, dict):
        raise check.fail("top level", "must map episode ids to ground truth")
    result = {}
    for key, raw in data.items():
        where = f"episode {key}"
        locations = check.get(raw, "locations", where, list)
        points = tuple(check.vector({"p": p}, "p", f"{where}: locations[{k}]", 3) for k, p in enumerate(locations))
        actions = check.get(raw, "actions", where, list)
        if not all(a in (0, 1, 2, 3) for a in actions):
            raise check.fail(where, f"field 'actions' must hold action ids 0-3, got {actions[:10]!r}")
        forward = check.get(raw, "forward_steps", where, int)
        result[int(key)] = GroundTruth(points, tuple(actions), forward)  # type: ignore[arg-type]
    return result


def _gzip_json(data: Any) -> bytes:
    return gzip.compress(json.dumps(data, separators=(",", ":")).encode("utf-8"), mtime=0)


def write_split(path: str | os.PathLike[str], episodes: list[Episode], vocab: InstructionVocab) -> Path:
    """Write ``{split}.json.gz`` atomically."""
    return write_bytes_atomic(
        path, _gzip_json({"episodes": [e.to_json() for e in episodes], "instruction_vocab": vocab.to_json()})
    )


def write_ground_truth(path: str | os.PathLike[str], ground_truth: dict[int, GroundTruth]) -> Path:
    """Write ``{split}_gt.json.gz`` atomically."""
    return write_bytes_atomic(path, _gzip_json({str(k): v.to_json() for k, v in sorted(ground_truth.items())}))


MATTERPORT_HINT = (
    "R2R-CE's scenes are Matterport3D's habitat meshes: get them with Matterport's download_mp.py "
    "(--task habitat, after signing the terms of use at https://niessner.github.io/Matterport/), unpack "
    "them as DIR/mp3d/<scan>/<scan>.glb and pass --scenes DIR"
)


def _unresolved(scene_id: str, path: Path, episode_id: int) -> str:
    hint = f"; {MATTERPORT_HINT}" if scene_id.startswith(("mp3d/", "data/scene_datasets/mp3d/")) else ""
    return f"episode {episode_id}: scene_id {scene_id!r} does not resolve (no file {path}){hint}"


def resolve_scene(scene_id: str, scenes_dir: Path, episode_id: int) -> Path:
    """The scene file an episode's ``scene_id`` names, relative to ``scenes_dir``."""
    path = scenes_dir / scene_id
    if not path.is_file():
        raise EpisodeError(_unresolved(scene_id, path, episode_id))
    return path


def resolve_scenes(episodes: list[Episode], scenes_dir: Path) -> dict[int, Path]:
    """Episode id -> scene file of every episode; all missing scenes are counted in one error.

    Raises:
        EpisodeError: some scenes do not resolve (the first named, with how to get MP3D's).
    """
    paths: dict[int, Path] = {}
    missing: dict[str, int] = {}
    for episode in episodes:
        path = scenes_dir / episode.scene_id
        if path.is_file():
            paths[episode.episode_id] = path
        else:
            missing.setdefault(episode.scene_id, episode.episode_id)
    if missing:
        scene_id, episode_id = next(iter(missing.items()))
        scenes = len({e.scene_id for e in episodes})
        raise EpisodeError(
            f"{len(missing)} of {scenes} scenes are missing: {_unresolved(scene_id, scenes_dir / scene_id, episode_id)}"
        )
    return paths
