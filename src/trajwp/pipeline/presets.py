"""The recipes of ``trajwp reproduce``: every setting of every stage, from the dataset to the report.

- ``tiny``: a few scenes and one-epoch models at 16-32 pixels, for CI (a few minutes on 2 cores): it
  exercises every stage and every artefact, and its numbers mean nothing.
- ``small``: the default benchmark (70 scenes, seed 0), the predictors at the paper's settings (6
  epochs on the default collection), the view encoder, and the navigators on every train episode
  (2,160) for 4 epochs, reading the view encoder's concepts, with paraphrased instructions and
  environmental dropout (issue 24's recipe: docs/experiments.md, "The navigator on the view encoder's
  concepts"); Tables 3-4 on every episode, Figure 5 on 48. No DAgger round: on this benchmark three
  rounds left val_unseen SR where the teacher's episodes put it (26.9, 26.1, 30.8, 28.6 %, every
  figure inside the others' intervals) and cost about 50 minutes. The shipped checkpoints
  (:mod:`trajwp.models.shipped`) came from it.
- ``paper``: the full-size recipe: the large dataset and collection (~124,000 waypoint-trajectory pairs),
  the predictors for 20 epochs, the navigators (``small``'s inputs and augmentations) on every train
  episode for 10 epochs with three DAgger rounds, and the benchmarks on every episode.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

from trajwp.data.dataset import DatasetConfig
from trajwp.data.demonstrations import DemonstrationConfig
from trajwp.data.twp_samples import CollectConfig
from trajwp.errors import require, require_finite_fields, require_seed
from trajwp.models.navigator_config import TENConfig, TextConfig
from trajwp.models.predictor_config import CWPConfig, EncoderConfig, TWPConfig
from trajwp.models.view_encoder import ViewEncoderConfig
from trajwp.nav.navigator import NavigatorActingConfig
from trajwp.train.encoder_training import EncoderTrainConfig
from trajwp.train.navigator_train_config import NavigatorTrainConfig
from trajwp.train.predictor_training import TrainConfig

FIGURE5_SWEEP = (0, 1, 3, 5, 10)


@dataclass(frozen=True)
class ReproducePreset:
    """Every setting of one reproduction.

    Attributes:
        name: the preset's name.
        dataset: the benchmark (``trajwp dataset generate``).
        collect: the TWP training data of the train and val_unseen splits (``trajwp collect``).
        twp, twp_train: the TWP and its training.
        cwp_depth, cwp_rgbd, cwp_train: the node-centric baselines (depth-only, RGB-D) and their training.
        ten, ten_train, agent: the navigator, its training (expert stage + DAgger) and how the agent acts.
        view_encoder, encoder_train: the navigator's view encoder and its training (the ``encoder``
            stage; the navigators read it where ``agent.view_features`` is "encoder").
        predictor_samples: graph-node samples of the predictor benchmark (None: all).
        nav_episodes: episodes per split and agent of the navigation benchmark (None: all).
        sweep_episodes: val_unseen episodes of each of Figure 5's runs (None: ``nav_episodes``).
        nav_resolution: the navigation benchmark's panorama side, pixels.
        sweep: Figure 5's guided-step counts.
        report_episodes: episodes the report shows with their decisions.
        workers: processes of every stage that has them.
        expected: the expected duration, as the README states it.
    """

    name: str
    dataset: DatasetConfig
    collect: CollectConfig
    twp: TWPConfig
    twp_train: TrainConfig
    cwp_depth: CWPConfig
    cwp_rgbd: CWPConfig
    cwp_train: TrainConfig
    ten: TENConfig
    ten_train: NavigatorTrainConfig
    agent: NavigatorActingConfig = field(default_factory=NavigatorActingConfig)
    view_encoder: ViewEncoderConfig = field(default_factory=ViewEncoderConfig)
    encoder_train: EncoderTrainConfig = field(default_factory=EncoderTrainConfig)
    predictor_samples: int | None = None
    nav_episodes: int | None = None
    nav_resolution: int = 128
    sweep: tuple[int, ...] = FIGURE5_SWEEP
    sweep_episodes: int | None = None
    report_episodes: int = 12
    workers: int = 2
    expected: str = ""

    def __post_init__(self) -> None:
        require_finite_fields(self)
        owner = f"ReproducePreset {self.name!r}"
        require(self.workers >= 1, owner, "workers", self.workers, ">= 1")
        require(self.report_episodes >= 1, owner, "report_episodes", self.report_episodes, ">= 1")
        require(self.nav_resolution >= 1, owner, "nav_resolution", self.nav_resolution, ">= 1 pixels")
        for name in ("predictor_samples", "nav_episodes", "sweep_episodes"):
            value = getattr(self, name)
            require(value is None or value >= 1, owner, name, value, "None or >= 1")

    @property
    def seed(self) -> int:
        return self.dataset.seed

    def with_seed(self, seed: int) -> ReproducePreset:
        """The same recipe with every seed (dataset, collection, each training) set to ``seed``."""
        require_seed(f"ReproducePreset {self.name!r}", seed)
        return replace(
            self,
            dataset=replace(self.dataset, seed=seed),
            collect=replace(self.collect, seed=seed),
            twp_train=replace(self.twp_train, seed=seed),
            cwp_train=replace(self.cwp_train, seed=seed),
            ten_train=replace(self.ten_train, seed=seed),
            encoder_train=replace(self.encoder_train, seed=seed),
        )

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def _tiny() -> ReproducePreset:
    encoder = EncoderConfig(image_size=16, hidden=32, layers=1)
    train = TrainConfig(epochs=1, batch_size=8, val_samples=16, calibration_samples=16)
    return ReproducePreset(
        name="tiny",
        dataset=DatasetConfig(
            train_scenes=2, val_unseen_scenes=1, episodes_per_scene=6, val_seen_per_scene=2, two_storey_share=0.0
        ),
        collect=CollectConfig(resolution=32, demonstrations=DemonstrationConfig(sources_per_scene=2)),
        twp=TWPConfig(encoder=encoder, denoiser_width=32, denoiser_layers=1, location_embedding=16),
        twp_train=train,
        cwp_depth=CWPConfig(encoder=replace(encoder, rgb="none")),
        cwp_rgbd=CWPConfig(encoder=encoder),
        cwp_train=train,
        ten=TENConfig(hidden=32, layers=1, metric_grid=5, text=TextConfig(layers=1)),
        ten_train=NavigatorTrainConfig(
            episodes=4,
            epochs=1,
            dagger_rounds=1,
            dagger_episodes=2,
            dagger_epochs=1,
            batch_size=8,
            val_episodes=0,
            resolution=32,
            workers=1,
        ),
        agent=NavigatorActingConfig(max_decisions=3, view_features="encoder"),
        view_encoder=ViewEncoderConfig(image_size=16, width=8, embedding=32),
        encoder_train=EncoderTrainConfig(
            panoramas_per_scene=2, val_panoramas_per_scene=1, epochs=1, resolution=32, workers=1
        ),
        predictor_samples=8,
        nav_episodes=2,
        nav_resolution=32,
        sweep=(0, 3),
        sweep_episodes=1,
        report_episodes=2,
        workers=1,  # two episodes a run: a pool's start-up would cost more than it saves
        expected="about 2 minutes on 2 cores",
    )


def _small() -> ReproducePreset:
    return ReproducePreset(
        name="small",
        dataset=DatasetConfig(),
        collect=CollectConfig(),
        twp=TWPConfig(),
        twp_train=TrainConfig(),
        cwp_depth=CWPConfig(encoder=EncoderConfig(rgb="none")),
        cwp_rgbd=CWPConfig(encoder=EncoderConfig(rgb="cnn")),
        cwp_train=TrainConfig(),
        ten=TENConfig(step_embedding=True),
        ten_train=NavigatorTrainConfig(
            epochs=4, dagger_rounds=0, dagger_epochs=2, paraphrases=8, feature_dropout=0.4, val_episodes=0
        ),
        agent=NavigatorActingConfig(view_features="encoder", instruction_match=True),
        nav_episodes=None,
        sweep_episodes=48,
        expected="about 2 hours 50 minutes on 2 cores (estimated from its stages' measured times)",
    )


def _paper() -> ReproducePreset:
    return ReproducePreset(
        name="paper",
        dataset=DatasetConfig(train_scenes=300),
        collect=CollectConfig(demonstrations=DemonstrationConfig(sources_per_scene=110)),
        twp=TWPConfig(),
        twp_train=TrainConfig(epochs=20),
        cwp_depth=CWPConfig(encoder=EncoderConfig(rgb="none")),
        cwp_rgbd=CWPConfig(encoder=EncoderConfig(rgb="cnn")),
        cwp_train=TrainConfig(epochs=20),
        ten=TENConfig(step_embedding=True),
        ten_train=NavigatorTrainConfig(
            epochs=10, dagger_rounds=3, dagger_episodes=1000, dagger_epochs=3, paraphrases=8, feature_dropout=0.4
        ),
        agent=NavigatorActingConfig(view_features="encoder", instruction_match=True),
        expected="about 2 days on 2 cores (estimated); about half a day with 16 cores and one GPU (--device cuda)",
    )


PRESETS: dict[str, ReproducePreset] = {preset.name: preset for preset in (_tiny(), _small(), _paper())}


__all__ = ["FIGURE5_SWEEP", "PRESETS", "ReproducePreset"]
