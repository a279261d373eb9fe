"""The embedded benchmark: scenes and R2R-CE episode files for train / val_seen / val_unseen.

Layout of ``DIR``::

    dataset.json                          manifest: scene ids per split, seed, generator version, counts
    scenes/apt_NNNN/scene.glb|json        the scenes (``scene_id`` in the episodes is relative to DIR)
    scenes/apt_NNNN/connectivity.json     their connectivity graphs
    {split}/{split}.json.gz               episodes in the R2R-CE schema
    {split}/{split}_gt.json.gz            the oracle's dense ground truth
    {split}/{split}_alignment.json.gz     each instruction's sentences' path segments
                                          (:mod:`trajwp.data.instruction_alignment`)

``val_seen`` has new episodes in the train scenes; ``val_unseen`` scenes are never in train. The
vocabulary comes from the train instructions and encodes every split (unseen words become UNK).
"""

from __future__ import annotations

import json
import logging
import os
import pickle
import shutil
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from trajwp.atomic import write_bytes_atomic
from trajwp.data.connectivity import GraphConfig, build_connectivity_graph
from trajwp.data.episode_generation import GeneratedPath, generate_paths
from trajwp.data.instruction_alignment import alignment_path, write_alignment
from trajwp.data.instructions.phrases import INSTRUCTIONS_VERSION
from trajwp.errors import SceneError, require, require_finite_fields, require_seed
from trajwp.processes import worker_pool
from trajwp.sim.config import AgentConfig
from trajwp.sim.episodes import Episode, GroundTruth, InstructionVocab, write_ground_truth, write_split
from trajwp.sim.navigable_space import build_pathfinder
from trajwp.sim.scene import Scene
from trajwp.sim.scene_io import save_scene
from trajwp.world.procedural import CLUTTERED_VERSION, GENERATOR_VERSION, ApartmentConfig, generate_apartment
from trajwp.world.two_storey import generate_two_storey

logger = logging.getLogger(__name__)

SPLITS = ("train", "val_seen", "val_unseen")
DATASET_VERSION = "trajwp-r2r-1"


# Named sizes (``trajwp dataset generate --preset``): "large" is the train split of the paper's data scale,
# 300 scenes (10,800 train episodes, R2R-CE has 10,819); with ``collect --preset large`` its shards hold
# about 120,000 waypoint-trajectory pairs.
DATASET_PRESETS: dict[str, dict[str, int]] = {"default": {}, "large": {"train_scenes": 300}}
STYLE_TWO_STOREY_SHARE = {"cluttered": 0.6, "clean": 0.0}


MAX_SCENES = 10_000  # per split: the large preset has 300 train scenes, MP3D 90 scans in all
MAX_EPISODES_PER_SCENE = 1_000  # per scene and split (the default benchmark has 36)


@dataclass(frozen=True)
class DatasetConfig:
    """Size of the embedded benchmark.

    Attributes:
        train_scenes: scenes of the train (and val_seen) split.
        val_unseen_scenes: held-out scenes.
        episodes_per_scene: train episodes per train scene and val_unseen episodes per held-out scene.
        val_seen_per_scene: val_seen episodes per train scene.
        seed: the seed every scene and episode derives from.
        two_storey_share: the share of scenes that are two-storey homes (:mod:`trajwp.world.two_storey`),
            drawn per scene from the seed (the other scenes are the same as without them); None takes
            the style's: 0.6 for ``cluttered`` (MP3D: 63 of its 90 scans span floors; 10 % of the
            episodes then change floor, R2R-CE's train 8.5 % and val_unseen 14.2 %), 0 for ``clean``
            (the first benchmark, byte-identical).
        style: the apartments' style, ``cluttered`` (the default benchmark, with the ``sight`` graph) or
            ``clean`` (the first benchmark's scenes and ``walk`` graph).
        clutter_density: 0-1, floor clutter of cluttered scenes.
    """

    train_scenes: int = 60
    val_unseen_scenes: int = 10
    episodes_per_scene: int = 36
    val_seen_per_scene: int = 6
    seed: int = 0
    style: str = "cluttered"
    clutter_density: float = 0.5
    two_storey_share: float | None = None

    def __post_init__(self) -> None:
        require_finite_fields(self)
        owner = type(self).__name__
        require_seed(owner, self.seed)
        share = self.two_storey_share
        require(share is None or 0.0 <= share <= 1.0, owner, "two_storey_share", share, "None or in [0, 1]")
        for name in ("val_unseen_scenes", "episodes_per_scene", "val_seen_per_scene"):
            require(getattr(self, name) >= 0, owner, name, getattr(self, name), ">= 0")
        require(
            self.train_scenes > 0, owner, "train_scenes", self.train_scenes, "> 0 (the vocabulary comes from train)"
        )
        for name in ("train_scenes", "val_unseen_scenes"):  # a typo's 10^11 scenes would fill the memory first
            require(getattr(self, name) <= MAX_SCENES, owner, name, getattr(self, name), f"<= {MAX_SCENES}")
        for name in ("episodes_per_scene", "val_seen_per_scene"):  # the path search tries 20 per episode
            value = getattr(self, name)
            require(value <= MAX_EPISODES_PER_SCENE, owner, name, value, f"<= {MAX_EPISODES_PER_SCENE}")
        self.apartment()  # validates style and clutter density

    @property
    def storey_share(self) -> float:
        """The share of two-storey homes (``two_storey_share``, or the style's)."""
        if self.two_storey_share is not None:
            return self.two_storey_share
        return STYLE_TWO_STOREY_SHARE.get(self.style, 0.0)

    def apartment(self) -> ApartmentConfig:
        """The generator settings of the scenes."""
        return ApartmentConfig.preset(self.style, self.clutter_density)


def scene_seed(dataset_seed: int, index: int) -> int:
    """The apartment seed of scene ``index`` of a dataset."""
    return dataset_seed * 100_003 + index


def is_two_storey(cfg: DatasetConfig, index: int) -> bool:
    """Whether scene ``index`` is a two-storey home (a draw of its own, so other scenes do not move)."""
    share = cfg.storey_share
    return share > 0 and bool(np.random.default_rng([cfg.seed, index, 2]).random() < share)


def _generate_scene(cfg: DatasetConfig, index: int) -> Scene:
    """Scene ``index``: an apartment, or a two-storey home (a plan without a wall long enough for
    stairs takes the next seeds)."""
    seed = scene_seed(cfg.seed, index)
    if not is_two_storey(cfg, index):
        return generate_apartment(seed, cfg.apartment())
    for attempt in range(16):
        try:
            return generate_two_storey(seed + attempt * 1_000_000_007, cfg.apartment())
        except SceneError:
            continue
    raise SceneError(f"scene {index}: no two-storey plan with room for a staircase in 16 seeds")


@dataclass
class _SceneResult:
    index: int
    scene_id: str
    paths: dict[str, list[GeneratedPath]]


SCENES_DONE = ".scenes_done"  # per finished scene its episodes, so that a killed generation resumes


def _build_scene(out: str, index: int, held_out: bool, cfg: DatasetConfig) -> _SceneResult:
    """One scene: generate and save it, its graph and its episodes (runs in a worker process); a scene a
    killed run of the same config finished is read back instead."""
    done = Path(out) / SCENES_DONE / f"{index}.pkl"
    key = (
        dataset_config_json(cfg),
        GENERATOR_VERSION if cfg.style == "clean" else CLUTTERED_VERSION,
        INSTRUCTIONS_VERSION,
        held_out,
    )
    if done.is_file():
        try:
            saved_key, saved = pickle.loads(done.read_bytes())
        except (OSError, pickle.UnpicklingError, EOFError, ValueError):
            saved_key = None
        if saved_key == key:
            return saved
    result = _generate_scene_result(out, index, held_out, cfg)
    done.parent.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(done, pickle.dumps((key, result)))
    return result


def _generate_scene_result(out: str, index: int, held_out: bool, cfg: DatasetConfig) -> _SceneResult:
    rng = np.random.default_rng([cfg.seed, index])
    scene = _generate_scene(cfg, index)
    folder = Path(out) / "scenes" / f"apt_{index:04d}"
    save_scene(scene, folder)
    pathfinder = build_pathfinder(scene, AgentConfig())
    graph = build_connectivity_graph(scene, pathfinder, rng, GraphConfig.for_style(cfg.style))
    graph.save(folder / "connectivity.json")
    scene_id = f"scenes/apt_{index:04d}/scene.glb"
    used: set[tuple[int, int]] = set()
    if held_out:
        paths = {
            "val_unseen": generate_paths(scene, pathfinder, graph, scene_id, cfg.episodes_per_scene, rng, exclude=used)
        }
    else:
        paths = {
            "train": generate_paths(scene, pathfinder, graph, scene_id, cfg.episodes_per_scene, rng, exclude=used),
            "val_seen": generate_paths(scene, pathfinder, graph, scene_id, cfg.val_seen_per_scene, rng, exclude=used),
        }
    return _SceneResult(index, scene_id, paths)


def generate_dataset(
    out: str | os.PathLike[str],
    config: DatasetConfig | None = None,
    workers: int = 1,
    progress=None,
    held_out_only: bool = False,
    vocab: InstructionVocab | None = None,
) -> dict[str, Any]:
    """Generate the benchmark into ``out``; returns the manifest (``dataset.json``) and the ``seconds`` it took.

    Args:
        workers: processes building scenes in parallel.
        progress: a callable taking the number of scenes done so far (for a progress bar).
        held_out_only: build only the val_unseen scenes and split (the same scenes and episodes as the
            whole benchmark's): what an evaluation of a trained agent needs (a navigator tokenises the
            instructions' text with its own vocabulary, whatever the file's).
        vocab: the vocabulary the episodes are tokenised with (default: built from the train split's
            instructions, or with ``held_out_only`` from val_unseen's).
    """
    cfg = config or DatasetConfig()
    require(workers >= 1, "generate_dataset", "workers", workers, ">= 1 processes")
    out = Path(out)
    started = time.perf_counter()
    jobs = [] if held_out_only else [(i, False) for i in range(cfg.train_scenes)]
    jobs += [(cfg.train_scenes + i, True) for i in range(cfg.val_unseen_scenes)]
    results: list[_SceneResult] = []
    if workers <= 1:
        for index, held_out in jobs:
            results.append(_build_scene(str(out), index, held_out, cfg))
            if progress:
                progress(len(results))
    else:
        with worker_pool(workers, start_method="fork") as pool:
            futures = [pool.submit(_build_scene, str(out), index, held_out, cfg) for index, held_out in jobs]
            for future in futures:
                results.append(future.result())
                if progress:
                    progress(len(results))
    results.sort(key=lambda r: r.index)
    splits: dict[str, tuple[list[Episode], dict[int, GroundTruth], dict[int, tuple[int, ...]]]] = {}
    for split in ("val_unseen",) if held_out_only else SPLITS:
        episodes: list[Episode] = []
        truth: dict[int, GroundTruth] = {}
        alignment: dict[int, tuple[int, ...]] = {}
        trajectories = 0
        for result in results:
            for path in result.paths.get(split, []):
                for k, episode in enumerate(path.episodes):
                    eid = len(episodes) + 1
                    episodes.append(_renumber(episode, eid, trajectories + 1))
                    truth[eid] = path.ground_truth
                    if k < len(path.alignments) and path.alignments[k] is not None:
                        alignment[eid] = path.alignments[k]
                trajectories += 1
        splits[split] = (episodes, truth, alignment)
    vocab = vocab or InstructionVocab.build(
        [e.instruction_text for e in splits["val_unseen" if held_out_only else "train"][0]]
    )
    counts = {}
    for split, (episodes, truth, alignment) in splits.items():
        encoded = [_with_tokens(e, vocab) for e in episodes]
        write_split(out / split / f"{split}.json.gz", encoded, vocab)
        write_ground_truth(out / split / f"{split}_gt.json.gz", truth)
        write_alignment(alignment_path(out, split), alignment)
        counts[split] = len(encoded)
    manifest = {
        "format": DATASET_VERSION,
        "generator": GENERATOR_VERSION if cfg.style == "clean" else CLUTTERED_VERSION,
        "instructions": INSTRUCTIONS_VERSION,
        "config": dataset_config_json(cfg),
        "scenes": {
            "train": [r.scene_id for r in results if "train" in r.paths],
            "val_seen": [r.scene_id for r in results if "val_seen" in r.paths],
            "val_unseen": [r.scene_id for r in results if "val_unseen" in r.paths],
        },
        "episodes": counts,
        "vocab_size": len(vocab.word_list),
    } | ({"held_out_only": True} if held_out_only else {})
    write_bytes_atomic(out / "dataset.json", json.dumps(manifest, indent=1).encode())
    shutil.rmtree(out / SCENES_DONE, ignore_errors=True)
    return manifest | {"seconds": round(time.perf_counter() - started, 2)}  # not in the file: same seed, same bytes


def generated_with(folder: str | os.PathLike[str], cfg: DatasetConfig, held_out_only: bool = False) -> bool:
    """Whether ``folder`` holds a finished benchmark of ``cfg``: its manifest's config, the instruction
    generator's version and its split files."""
    folder = Path(folder)
    try:
        manifest = json.loads((folder / "dataset.json").read_text())
    except (OSError, ValueError):
        return False
    splits = ("val_unseen",) if held_out_only else SPLITS
    return (
        isinstance(manifest, dict)
        and manifest.get("config") == dataset_config_json(cfg)
        and "merged_from" not in manifest  # a merge keeps its first dataset's config and holds more
        and manifest.get("instructions") == INSTRUCTIONS_VERSION
        and all((folder / split / f"{split}.json.gz").is_file() for split in splits)
    )


def dataset_config_json(cfg: DatasetConfig) -> dict[str, Any]:
    """The manifest's config, with the share of two-storey homes it used; a single-storey dataset's
    without it (as before there were any)."""
    fields = asdict(cfg)
    del fields["two_storey_share"]
    if cfg.storey_share:
        fields["two_storey_share"] = cfg.storey_share
    return fields


def _renumber(episode: Episode, episode_id: int, trajectory_id: int) -> Episode:
    return replace(episode, episode_id=episode_id, trajectory_id=trajectory_id)


def _with_tokens(episode: Episode, vocab: InstructionVocab) -> Episode:
    return replace(episode, instruction_tokens=tuple(vocab.encode(episode.instruction_text)))
