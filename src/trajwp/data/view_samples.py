"""Labelled views for the navigator's view encoder, rendered from a split's scenes.

Per scene, panoramas are rendered where the split's agents stand (points of its episodes' reference
paths, each at a random heading), and every view is stored with its labels from the semantic render
(:mod:`trajwp.sim.view_labels`): ``OUT/<scene>.npz`` (:func:`view_file_name`) with ``rgb`` (N, s, s, 3)
uint8 and ``depth`` (N, s, s) float16 metres, area-resized from the render's side to the encoder's ``s`` (what the encoder does to a
view itself), ``labels`` (N, len(CONCEPTS)) uint8 and ``rooms`` (N,) int8 (the dominant room type, -1
none). Each scene's file is written atomically, so an interrupted build resumes scene by scene; a file
written with other settings (its ``settings`` entry) is refused, not mixed in.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from trajwp.atomic import write_bytes_atomic
from trajwp.errors import TrajwpError, require, require_finite_fields, require_seed
from trajwp.processes import worker_pool
from trajwp.sim.view_labels import CONCEPTS, MIN_VIEW_SHARE, dominant_rooms, object_concepts, view_labels

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class ViewSampleConfig:
    """How a split's views are rendered for the view encoder.

    Attributes:
        panoramas_per_scene: panoramas per scene (12 views each).
        resolution: the render's side in pixels (the navigator's panoramas).
        image_size: the stored side (the encoder's input).
        seed: the poses' draws.
    """

    panoramas_per_scene: int = 32
    resolution: int = 128
    image_size: int = 64
    seed: int = 0

    def __post_init__(self) -> None:
        require_finite_fields(self)
        owner = type(self).__name__
        require_seed(owner, self.seed)
        require(self.panoramas_per_scene >= 1, owner, "panoramas_per_scene", self.panoramas_per_scene, ">= 1")
        require(self.resolution >= 8, owner, "resolution", self.resolution, ">= 8 pixels")
        require(
            8 <= self.image_size <= self.resolution and self.resolution % self.image_size == 0,
            owner,
            "image_size",
            self.image_size,
            f"in [8, resolution] pixels, dividing the resolution {self.resolution}",
        )


def _area_resize(images: np.ndarray, side: int) -> np.ndarray:
    """(N, S, S) or (N, S, S, 3) -> the same at ``side`` pixels, float32, by the encoders' own
    :func:`trajwp.models.encoders.area_resize` (what the view encoder does to a view itself)."""
    import torch

    from trajwp.models.encoders import area_resize

    x = torch.from_numpy(np.ascontiguousarray(images, np.float32))
    x = x[:, None] if x.ndim == 3 else x.permute(0, 3, 1, 2)
    resized = area_resize(x, side)
    return (resized[:, 0] if images.ndim == 3 else resized.permute(0, 2, 3, 1)).numpy()


def render_scene_views(scene_path: Path, points: np.ndarray, cfg: ViewSampleConfig, seed: int) -> dict[str, np.ndarray]:
    """The labelled views of one scene at ``cfg.panoramas_per_scene`` of ``points`` (P, 3) (drawn with
    ``seed``, each at a random heading); see the module docstring for the arrays."""
    from trajwp.sim.config import CameraConfig
    from trajwp.sim.render import PanoramaRenderer
    from trajwp.sim.scene_io import load_episode_scene

    scene = load_episode_scene(scene_path)
    renderer = PanoramaRenderer(scene, CameraConfig(resolution=cfg.resolution, threads=1))  # one per worker
    concepts = object_concepts(scene)
    rng = np.random.default_rng(seed)
    chosen = rng.choice(len(points), size=cfg.panoramas_per_scene, replace=len(points) < cfg.panoramas_per_scene)
    out: dict[str, list[np.ndarray]] = {"rgb": [], "depth": [], "labels": [], "rooms": []}
    for index in chosen:
        panorama = renderer.render(points[index], float(rng.uniform(-np.pi, np.pi)))
        out["rgb"].append(np.rint(_area_resize(panorama.rgb, cfg.image_size)).astype(np.uint8))
        out["depth"].append(_area_resize(panorama.depth, cfg.image_size).astype(np.float16))
        out["labels"].append(view_labels(panorama.semantic, concepts).astype(np.uint8))
        out["rooms"].append(dominant_rooms(panorama.semantic, concepts).astype(np.int8))
    return {key: np.concatenate(arrays) for key, arrays in out.items()}


def _write_scene(target: Path, arrays: dict[str, np.ndarray], cfg: ViewSampleConfig) -> None:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays, settings=np.array(json.dumps(_settings(cfg))))
    write_bytes_atomic(target, buffer.getvalue())


def _scene_job(scene_path: str, points: np.ndarray, target: str, cfg: ViewSampleConfig, seed: int) -> int:
    arrays = render_scene_views(Path(scene_path), points, cfg, seed)
    _write_scene(Path(target), arrays, cfg)
    return len(arrays["labels"])


def build_view_samples(
    data: str | Path,
    split: str,
    out: Path,
    cfg: ViewSampleConfig,
    workers: int = 1,
    scenes: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[Path]:
    """Render the labelled views of the first ``scenes`` scenes of ``split`` (None: all) into ``out``,
    one ``<scene>.npz`` each (those already there kept); returns the files in scene order.

    Raises:
        TrajwpError: the split has no episodes, or a file in ``out`` was written with other settings.
    """
    from trajwp.sim.episodes import read_split, resolve_scene

    loaded = read_split(Path(data) / split / f"{split}.json.gz")
    by_scene: dict[str, list[np.ndarray]] = {}
    paths: dict[str, str] = {}
    for episode in loaded.episodes:
        by_scene.setdefault(episode.scene_id, []).append(np.asarray(episode.reference_path, np.float64))
        paths.setdefault(episode.scene_id, str(resolve_scene(episode.scene_id, Path(data), episode.episode_id)))
    if not by_scene:
        raise TrajwpError(f"{data}/{split}: no episodes to sample views from")
    names = sorted(by_scene)[:scenes]
    out.mkdir(parents=True, exist_ok=True)
    targets = [out / view_file_name(name) for name in names]
    for target in targets:
        if target.is_file():
            check_view_file(target, cfg)
    todo = [(n, t) for n, t in zip(names, targets, strict=True) if not t.is_file()]
    done = len(names) - len(todo)
    if progress:
        progress(done, len(names))
    seeds = {name: cfg.seed * 100_003 + i for i, name in enumerate(names)}  # a scene's own, resumed or not
    jobs = [(paths[n], np.vstack(by_scene[n]), str(t), cfg, seeds[n]) for n, t in todo]
    if workers <= 1 or len(jobs) < 2:
        for job in jobs:
            _scene_job(*job)
            done += 1
            if progress:
                progress(done, len(names))
    else:
        with worker_pool(workers, start_method="spawn") as pool:
            for future in [pool.submit(_scene_job, *job) for job in jobs]:
                future.result()
                done += 1
                if progress:
                    progress(done, len(names))
    logger.info("%s/%s: labelled views of %d scenes in %s", data, split, len(names), out)
    return targets


def view_file_name(scene_id: str) -> str:
    """The view file of a scene: its ``scene_id``'s parts joined by "__" (a root left out)
    ("scenes/apt_0061/scene.glb" -> "scenes__apt_0061__scene.glb.npz"), unique per scene of a split."""
    path = Path(scene_id)
    return "__".join(path.parts[1:] if path.is_absolute() else path.parts) + ".npz"


def _settings(cfg: ViewSampleConfig) -> dict:
    """What a view file records of how it was made: the settings, the concept list and the seen share."""
    concepts = hashlib.sha256("\n".join(CONCEPTS).encode()).hexdigest()
    return asdict(cfg) | {"concepts_sha256": concepts, "min_view_share": MIN_VIEW_SHARE}


def check_view_file(path: Path, cfg: ViewSampleConfig) -> None:
    """Refuse a scene's view file written with other settings or another concept list (named)."""
    try:
        with np.load(path) as saved:
            settings = json.loads(str(saved["settings"]))
    except (OSError, ValueError, KeyError) as exc:
        raise TrajwpError(f"{path}: not a labelled-view file ({exc}); delete it to render it again") from exc
    wanted = _settings(cfg)
    for key, value in wanted.items():
        if settings.get(key) != value:
            raise TrajwpError(
                f"{path}: written with {key} {settings.get(key)!r}, this run has {value!r} (another run's views: "
                "use a new --out, or delete the folder)"
            )


def load_view_samples(files: list[Path]) -> dict[str, np.ndarray]:
    """The views of ``files`` concatenated: rgb, depth, labels, rooms."""
    parts: dict[str, list[np.ndarray]] = {"rgb": [], "depth": [], "labels": [], "rooms": []}
    for file in files:
        with np.load(file) as saved:
            for key in parts:
                parts[key].append(saved[key])
    return {key: np.concatenate(arrays) for key, arrays in parts.items()}
