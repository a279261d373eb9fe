"""More training data for a benchmark: the train and val_seen splits of other generated datasets (other
seeds, so other homes) added to a dataset whose val_unseen stays the benchmark.

The merged folder ``OUT`` is a dataset like any other (``trajwp.data.dataset``'s layout)::

    scenes/apt_NNNN/...        the first dataset's scenes, their ids unchanged
    scenes/dK/apt_NNNN/...     the K-th other dataset's train scenes (K = 1, 2, ...)
    train/, val_seen/          the first dataset's episodes with their ids, then the others', numbered on
    val_unseen/                the first dataset's alone: the held-out scenes of the benchmark

The vocabulary is the first dataset's with the others' new words appended, so the first dataset's
episodes keep their token ids (and a navigator's decision cache of them stays valid: ``train ten
--cache-from``). Datasets of one seed hold the same homes under the same indices, and one's held-out
scenes would be another's train scenes: they are refused.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

from trajwp.atomic import write_bytes_atomic
from trajwp.data.dataset import DATASET_VERSION, SPLITS
from trajwp.data.instruction_alignment import alignment_path, read_alignment, write_alignment
from trajwp.errors import TrajwpError
from trajwp.sim.episodes import Episode, GroundTruth, read_split, write_ground_truth, write_split

logger = logging.getLogger(__name__)

MERGED_SPLITS = ("train", "val_seen")  # what the other datasets give; val_unseen is the first's alone
SCENES_PREFIX = "scenes/"


def _manifest(folder: Path) -> dict[str, Any]:
    path = folder / "dataset.json"
    try:
        manifest = json.loads(path.read_text())
    except OSError as exc:
        raise TrajwpError(
            f"{path}: no dataset manifest ({exc.strerror}); merge takes folders of 'trajwp dataset generate'"
        ) from exc
    except ValueError as exc:
        raise TrajwpError(f"{path}: not a dataset manifest (not JSON: {exc})") from exc
    if not isinstance(manifest, dict) or manifest.get("format") != DATASET_VERSION:
        found = manifest.get("format") if isinstance(manifest, dict) else manifest
        raise TrajwpError(f"{path}: field 'format' must be {DATASET_VERSION!r}, got {found!r:.80}")
    if "merged_from" in manifest:
        raise TrajwpError(f"{path}: already a merged dataset; merge the datasets it was made of instead")
    seed = manifest.get("config", {}).get("seed") if isinstance(manifest.get("config"), dict) else None
    if not isinstance(seed, int):
        raise TrajwpError(f"{path}: field 'config.seed' must be the dataset's integer seed, got {seed!r:.80}")
    return manifest


def _moved_scene_id(scene_id: str, prefix: str, source: Path, episode_id: int) -> str:
    if not scene_id.startswith(SCENES_PREFIX):
        raise TrajwpError(
            f"{source}: episode {episode_id}: field 'scene_id' must lie under {SCENES_PREFIX!r} as a generated "
            f"dataset's do, got {scene_id!r}"
        )
    return SCENES_PREFIX + prefix + scene_id.removeprefix(SCENES_PREFIX)


def _copy_scene(source: Path, scene_id: str, out: Path, moved_id: str) -> None:
    """The scene's folder (its mesh, semantics and connectivity graph) into ``out``, once: copied beside
    its place and renamed into it, so a merge killed mid-copy leaves no half scene to be taken as whole."""
    target = out / Path(moved_id).parent
    if target.is_dir():
        return
    partial = target.with_name(f".{target.name}.partial")
    shutil.rmtree(partial, ignore_errors=True)
    shutil.copytree(source / Path(scene_id).parent, partial)
    os.replace(partial, target)


def merge_datasets(out: str | os.PathLike[str], sources: list[str | os.PathLike[str]]) -> dict[str, Any]:
    """Write the merged dataset of ``sources`` (the first gives val_unseen) into ``out``; returns its
    manifest. The manifest is written last: a merge that stopped part way leaves no ``dataset.json``.

    Raises:
        TrajwpError: fewer than two sources, ``out`` one of them, a source that is not a generated
            dataset (or already a merge), two sources of one seed, or mismatched instruction generators.
    """
    out = Path(out)
    folders = [Path(s) for s in sources]
    if len(folders) < 2:
        raise TrajwpError(f"merge: needs the benchmark and at least one dataset more, got {len(folders)}")
    if any(out.resolve() == f.resolve() for f in folders):
        raise TrajwpError(f"--out {out}: is one of the datasets merged; give another folder")
    manifests = [_manifest(f) for f in folders]
    seeds: dict[int, Path] = {}
    for folder, manifest in zip(folders, manifests, strict=True):
        seed = manifest["config"]["seed"]
        if seed in seeds:
            raise TrajwpError(
                f"{folder / 'dataset.json'}: field 'config.seed' is {seed}, as {seeds[seed] / 'dataset.json'}'s: "
                "datasets of one seed hold the same homes (and one's val_unseen scenes are the other's train "
                "scenes); generate the extra data with another --seed"
            )
        seeds[seed] = folder
        if manifest.get("instructions") != manifests[0].get("instructions"):
            raise TrajwpError(
                f"{folder / 'dataset.json'}: field 'instructions' is {manifest.get('instructions')!r}, "
                f"{folders[0]}'s {manifests[0].get('instructions')!r}: regenerate it with this version"
            )
    splits = {
        (k, split): read_split(folder / split / f"{split}.json.gz")
        for k, folder in enumerate(folders)
        for split in (SPLITS if k == 0 else MERGED_SPLITS)
    }
    vocab = splits[0, "train"].vocab.extended(
        [e.instruction_text for k in range(1, len(folders)) for e in splits[k, "train"].episodes]
    )
    counts: dict[str, int] = {}
    scenes: dict[str, list[str]] = {}
    for split in SPLITS:
        episodes: list[Episode] = []
        truth: dict[int, GroundTruth] = {}
        alignment: dict[int, tuple[int, ...]] = {}
        for k, folder in enumerate(folders):
            if (k, split) not in splits:
                continue
            loaded, prefix = splits[k, split], f"d{k}/" if k else ""
            source = alignment_path(folder, split)
            aligned = read_alignment(source) if source.is_file() else {}
            next_id = max((e.episode_id for e in episodes), default=0) + 1
            next_path = max((e.trajectory_id for e in episodes), default=0) + 1
            paths: dict[int, int] = {}  # this source's trajectory ids -> the merged ones
            for index, episode in enumerate(loaded.episodes):
                moved = _moved_scene_id(episode.scene_id, prefix, folder, episode.episode_id)
                _copy_scene(folder, episode.scene_id, out, moved)
                if k == 0:
                    episode_id, trajectory_id = episode.episode_id, episode.trajectory_id
                else:
                    episode_id = next_id + index
                    trajectory_id = paths.setdefault(episode.trajectory_id, next_path + len(paths))
                episodes.append(
                    replace(
                        episode,
                        episode_id=episode_id,
                        trajectory_id=trajectory_id,
                        scene_id=moved,
                        instruction_tokens=tuple(vocab.encode(episode.instruction_text)),
                    )
                )
                if episode.episode_id in loaded.ground_truth:
                    truth[episode_id] = loaded.ground_truth[episode.episode_id]
                if episode.episode_id in aligned:
                    alignment[episode_id] = aligned[episode.episode_id]
        (out / split).mkdir(parents=True, exist_ok=True)
        write_split(out / split / f"{split}.json.gz", episodes, vocab)
        write_ground_truth(out / split / f"{split}_gt.json.gz", truth)
        write_alignment(alignment_path(out, split), alignment)
        counts[split] = len(episodes)
        scenes[split] = list(dict.fromkeys(e.scene_id for e in episodes))
    first = manifests[0]
    manifest = {
        "format": DATASET_VERSION,
        "generator": first.get("generator"),
        "instructions": first.get("instructions"),
        "config": first["config"],
        "merged_from": [
            {"path": str(f.resolve()), "config": m["config"], "episodes": m.get("episodes")}
            for f, m in zip(folders, manifests, strict=True)
        ],
        "scenes": scenes,
        "episodes": counts,
        "vocab_size": len(vocab.word_list),
    }
    write_bytes_atomic(out / "dataset.json", json.dumps(manifest, indent=1).encode())
    logger.info("merged %d datasets into %s: %s", len(folders), out, counts)
    return manifest
