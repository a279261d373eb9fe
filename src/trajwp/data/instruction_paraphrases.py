"""More instructions for the train episodes, written by the dataset's own instruction generator.

R2R's followers learn from a speaker's instructions beside the human ones (Fried et al.'s speaker
augmentation, EnvDrop's back-translation). On generated scenes the speaker is exact: the
generator that wrote each episode's instruction writes ``count`` more for the same reference path
from the same start heading, each from its own draws. A navigator trained on them cannot fit an
instruction's wording in place of its words. The teacher's labels do not depend on the text, so
every cached decision of an episode stays labelled under each of its paraphrases.

The paraphrases of a run are written once, atomically, to ``paraphrases.json``:
``{"settings": {...}, "paraphrases": {"<episode id>": [text, ...]}}``. A file written with other
settings (another count, seed or split) is refused, not reused.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from trajwp.atomic import write_bytes_atomic
from trajwp.errors import TrajwpError
from trajwp.geometry.frames import heading_from_quaternion

logger = logging.getLogger(__name__)

PARAPHRASES_FILE = "paraphrases.json"


def write_paraphrases(
    data: str | Path,
    split: str,
    episode_ids: list[int],
    count: int,
    seed: int,
    out: str | Path,
    split_digest: str,
) -> dict[int, list[str]]:
    """``count`` instructions more for each of ``episode_ids``, written to ``out`` (reused when ``out``
    holds them for the same settings).

    Args:
        data: the dataset folder (its ``scenes/``).
        split: the split the episodes are of.
        split_digest: the split file's sha256 (the paraphrases are of its episodes).

    Raises:
        TrajwpError: ``out`` holds paraphrases of other settings or is not readable; an episode's scene
            has no rooms to name (a scan without semantics: paraphrases would only name turns).
    """
    out = Path(out)
    settings = {
        "split": split,
        "split_sha256": split_digest,
        "count": count,
        "seed": seed,
        "episodes": len(episode_ids),
    }
    if out.is_file():
        saved_settings, paraphrases = read_paraphrases(out)
        if saved_settings != settings:
            raise TrajwpError(
                f"{out}: paraphrases written with {saved_settings}, not {settings} (remove the file or use another run)"
            )
        return paraphrases
    described = _describe(data, split, episode_ids, count, seed)
    paraphrases = {k: [text for text, _ in v] for k, v in described.items()}
    document = {"settings": settings, "paraphrases": {str(k): v for k, v in paraphrases.items()}}
    write_bytes_atomic(out, json.dumps(document).encode())
    logger.info("%s: %d instructions more for each of %d episodes", out, count, len(paraphrases))
    return paraphrases


def read_paraphrases(path: str | Path) -> tuple[dict, dict[int, list[str]]]:
    """(settings, episode id -> its paraphrases) of a ``paraphrases.json``.

    Raises:
        TrajwpError: the file is not JSON of that layout (named, with the field).
    """
    path = Path(path)
    try:
        document = json.loads(path.read_text())
        settings, texts = document["settings"], document["paraphrases"]
        paraphrases = {int(k): [str(t) for t in v] for k, v in texts.items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise TrajwpError(f"{path}: not a paraphrases file ({type(exc).__name__}: {exc})") from exc
    if not isinstance(settings, dict):
        raise TrajwpError(f"{path}: field 'settings' is {settings!r}, not an object")
    return settings, paraphrases


def _describe(
    data: str | Path, split: str, episode_ids: list[int], count: int, seed: int
) -> dict[int, list[tuple[str, tuple[int, ...] | None]]]:
    """``count`` instructions for each episode's reference path from its start heading, each with its
    sentences' path segments (:meth:`InstructionGenerator.describe_aligned`), from the episode's own
    draws (``seed`` and its id)."""
    from trajwp.data.instructions.generator import InstructionGenerator
    from trajwp.sim.episodes import read_split, resolve_scene
    from trajwp.sim.scene_io import load_scene

    episodes = {e.episode_id: e for e in read_split(Path(data) / split / f"{split}.json.gz").episodes}
    writer, writer_scene = None, None  # one scene at a time (the split's episodes come scene by scene)
    described: dict[int, list[tuple[str, tuple[int, ...] | None]]] = {}
    for episode_id in episode_ids:
        episode = episodes[episode_id]
        if episode.scene_id != writer_scene:
            scene_path = resolve_scene(episode.scene_id, Path(data), episode_id)
            scene = load_scene(scene_path)
            if not scene.rooms:
                raise TrajwpError(
                    f"{scene_path}: train.paraphrases needs scenes with rooms and objects to name (a generated "
                    "scene's scene.json); this scene has none: set train.paraphrases to 0"
                )
            writer, writer_scene = InstructionGenerator(scene), episode.scene_id
        rng = np.random.default_rng([seed, episode_id])  # the episode's own draws, whatever came before
        heading = heading_from_quaternion(episode.start_rotation)
        path = np.asarray(episode.reference_path, np.float64)
        described[episode_id] = [writer.describe_aligned(path, heading, rng)[::2] for _ in range(count)]
    return described


def paraphrase_alignments(
    data: str | Path, split: str, paraphrases: dict[int, list[str]], seed: int
) -> dict[tuple[int, str], tuple[int, ...]]:
    """(episode id, paraphrase) -> its sentences' path segments, by describing the paths again with the
    draws that wrote ``paraphrases`` (as :func:`write_paraphrases` did with ``seed``).

    Raises:
        TrajwpError: a paraphrase is not what the draws write (another seed, dataset or generator
            version), naming the episode.
    """
    count = max((len(v) for v in paraphrases.values()), default=0)
    described = _describe(data, split, sorted(paraphrases), count, seed)
    out = {}
    for episode_id, texts in paraphrases.items():
        for text, (again, segments) in zip(texts, described[episode_id], strict=False):
            if text != again:
                raise TrajwpError(
                    f"episode {episode_id}: paraphrase {text!r} is not what seed {seed} writes ({again!r}): "
                    "written by another generator version or dataset"
                )
            if segments is not None:
                out[episode_id, text] = segments
    return out
