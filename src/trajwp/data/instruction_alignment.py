"""Which sentence of its instruction each decision answers: the generator's sentence-to-path alignment.

The instruction generator writes each sentence from one or two legs of the reference path (a turn at a
node, a landmark passed on a segment, a room entered; the stop sentence is about the goal), so it knows
the last path segment every sentence describes (:meth:`trajwp.data.instructions.generator.InstructionGenerator.describe_aligned`).
``dataset generate`` writes it beside each split, as ``{split}/{split}_alignment.json.gz``:
``{"<episode id>": [segment of sentence 0, segment of sentence 1, ...]}``, the stop sentence's being
the goal node's index (``len(reference_path) - 1``); an instruction whose sentences could not be told
apart is absent. The episode files are not touched, so caches recorded before it stay valid.

A decision's progress target (:func:`progress_target`) is a distribution over the instruction's
sentences: where the agent is along the reference path, read from its geodesic distance to the goal,
and which sentences end on that segment (shared equally), or else the first sentence that ends on a
later one: the first sentence not yet carried out. It is a training label (the navigator's progress head, ``train.progress_loss``); an agent
never reads it.
"""

from __future__ import annotations

import gzip
import json
import os
from pathlib import Path

import numpy as np

from trajwp.atomic import write_bytes_atomic
from trajwp.errors import TrajwpError

ALIGNMENT_SUFFIX = "_alignment.json.gz"


def alignment_path(data: str | os.PathLike[str], split: str) -> Path:
    """The alignment file of a dataset folder's split."""
    return Path(data) / split / f"{split}{ALIGNMENT_SUFFIX}"


def write_alignment(path: str | os.PathLike[str], alignment: dict[int, tuple[int, ...]]) -> Path:
    """Write an alignment file atomically (episode ids in order; the same alignment, the same bytes)."""
    document = {str(k): list(v) for k, v in sorted(alignment.items())}
    return write_bytes_atomic(path, gzip.compress(json.dumps(document, separators=(",", ":")).encode(), mtime=0))


def read_alignment(path: str | os.PathLike[str]) -> dict[int, tuple[int, ...]]:
    """Episode id -> its sentences' path segments.

    Raises:
        TrajwpError: the file is missing, not gzipped JSON, or an entry is not a list of segment
            indices >= 0 (named, with the episode).
    """
    path = Path(path)
    try:
        with gzip.open(path, "rt", encoding="utf-8") as handle:
            document = json.load(handle)
    except (OSError, ValueError, EOFError) as exc:
        raise TrajwpError(f"{path}: not a sentence alignment file ({type(exc).__name__}: {exc})") from exc
    if not isinstance(document, dict):
        raise TrajwpError(f"{path}: an object of episode ids expected, not {type(document).__name__}")
    out = {}
    for key, segments in document.items():
        valid = isinstance(segments, list) and segments and all(isinstance(s, int) and s >= 0 for s in segments)
        if not key.isdigit() or not valid:
            raise TrajwpError(f"{path}: episode {key!r}: segments {segments!r} are not a list of indices >= 0")
        out[int(key)] = tuple(segments)
    return out


def path_segment(reference_path: np.ndarray, geodesic: float, remaining: float) -> int:
    """The segment (0 .. K-2) of a K-node reference path an agent is on, given its geodesic distance to
    the goal ``remaining`` and the start's ``geodesic`` (m): the remaining distance is scaled to the
    path's length (a path is longer than its geodesic) and matched against each node's length to go."""
    points = np.asarray(reference_path, np.float64)
    lengths = np.linalg.norm(np.diff(points, axis=0), axis=1)
    to_go = np.concatenate([np.cumsum(lengths[::-1])[::-1], [0.0]])  # (K,) path length from each node
    scaled = remaining * to_go[0] / max(geodesic, 1e-6)
    passed = np.nonzero(to_go[:-1] >= scaled)[0]  # nodes whose length to go is at least the agent's
    return int(passed[-1]) if len(passed) else 0


def progress_target(segments: tuple[int, ...], segment: int) -> np.ndarray:
    """(S,) float32 summing to 1 over the instruction's S sentences, given each sentence's last segment
    ``segments``: those that end on ``segment`` share it equally; if none does, the first that ends on a
    later one (at the latest the stop sentence) takes it all."""
    values = np.asarray(segments)
    target = np.zeros(len(values), np.float32)
    here = values == segment
    if here.any():
        target[here] = 1.0 / here.sum()
    else:
        later = np.nonzero(values > segment)[0]
        target[later[0] if len(later) else len(values) - 1] = 1.0
    return target
