"""The settings of ``trajwp train ten`` (:class:`NavigatorTrainConfig`) and which of them a resume may
change (:mod:`trajwp.train.navigator_training` trains with them)."""

from __future__ import annotations

from dataclasses import dataclass

from trajwp.errors import require, require_finite_fields, require_seed

MASKED_WORD_KINDS = ("any", "concepts")  # which words masked_word_loss hides


@dataclass(frozen=True)
class NavigatorTrainConfig:
    """Settings of ``trajwp train ten``.

    Attributes:
        episodes: train episodes walked by the teacher for stage 1 (None: all).
        epochs: stage-1 epochs over the expert cache.
        dagger_rounds: DAgger rounds (0: stage 1 only).
        dagger_episodes: episodes rolled out per round.
        dagger_epochs: epochs over the aggregated states after each round.
        teacher_decay: iterations (decisions) per decay of the teacher-forcing probability (ETPNav's 3000).
        teacher_base: the teacher-forcing probability of a DAgger round before its first decay, and the
            factor of each decay (:func:`trajwp.nav.teacher.teacher_forcing_probability`: ETPNav's 0.75;
            the stage-1 decisions do not count as iterations, so the first round runs at this); 0: every
            round on the student's own choices alone.
        teacher_radius: the teacher's STOP radius, metres (1.5).
        batch_size: decisions per (global) step.
        lr, weight_decay: AdamW's.
        paraphrases: instructions more per train episode, written by the dataset's generator; every
            epoch each cached decision reads one of its episode's instructions, drawn at random
            (:mod:`trajwp.train.augmentation`; 0: its own only).
        feature_dropout: the share of visual feature channels zeroed per training decision (EnvDrop's
            environmental dropout, :func:`trajwp.train.augmentation.drop_feature_channels`; 0: none).
        soft_targets: metres; > 0 trains toward :func:`trajwp.models.ten.soft_teacher_targets` at
            this temperature, which shares the teacher's label among the ghosts about as near the goal
            (the caches must hold each decision's ``goal_distance``); 0: the teacher's slot (ETPNav's).
        distance_loss: the weight of the auxiliary goal-distance regression
            (:func:`trajwp.models.ten.goal_distance_error`: every reachable slot's geodesic distance to
            the goal, the agent's own in STOP's slot) added to the cross-entropy; > 0 needs
            ``model.goal_distance_head`` and caches that hold the distances; 0: off.
        instruction_contrast: the weight of the instruction contrast
            (:func:`trajwp.models.ten.instruction_contrast_loss`): every training decision is also read
            under another episode's instruction and the teacher's choice is trained to be likelier under
            its own (twice the forward passes); 0: off.
        progress_loss: the weight of the sentence-progress head's cross-entropy
            (:func:`trajwp.models.ten.progress_loss`): each decision's target is the sentence of its
            instruction it carries out, from the dataset's sentence alignment
            (:func:`trajwp.train.cached_labels.with_progress_targets`); > 0 needs
            ``model.sentence_progress``, caches that hold the goal distances, and a dataset generated with
            its alignment; 0: off (a navigator with ``sentence_progress`` then learns its focus from the
            choices alone).
        masked_word_loss: the weight of the masked words' cross-entropy
            (:func:`trajwp.models.ten.masked_word_loss`): in every training decision each word of the
            instruction is hidden with probability ``masked_word_rate``
            (:func:`trajwp.train.augmentation.mask_words`) and the navigator's words, after reading the
            graph, predict it; > 0 needs ``model.masked_words``. The choice is trained on the same
            instruction, its hidden words read as UNK (a word dropout at that rate); 0: off.
        masked_word_rate: the share of the words hidden with ``masked_word_loss`` (BERT's 0.15).
        masked_word_kind: which words ``masked_word_loss`` hides: "any" (each word alone, BERT's and
            DUET's) or "concepts" (only the words that name what views hold, each with every mention of
            it in the instruction: :func:`trajwp.train.augmentation.concept_words`; a word the
            sentence repeats cannot then be read from the sentence).
        branch_weight: the loss weight of the branch points (:mod:`trajwp.train.branch_points`, Just Train
            Twice): the stage-1 decisions that a navigator reading neither words nor views, trained
            ``branch_epochs`` epochs on them first, gets wrong weigh this much, every other one 1; they
            keep it in the DAgger rounds, whose own decisions weigh 1. 1: off.
        branch_epochs: the geometry-only navigator's epochs, with ``branch_weight`` above 1.
        stop_radius: metres, at least ``teacher_radius``; every cached decision whose own geodesic
            distance to the goal (its ``goal_distance`` in STOP's slot) is at most this is labelled STOP
            when the caches are read (:func:`trajwp.train.cached_labels.relabel_stops`): STOP learned
            over more of the success radius (3 m) than the teacher's own stops cover (the caches must
            hold the distances; None: the teacher's labels).
        val_episodes: val_unseen episodes navigated for SR / SPL (0: none).
        val_every: validate after every this many epochs of a stage, and after each stage's last.
        resolution: the panorama's side in pixels.
        workers: processes building the caches (and validating).
        seed: initialisation, shuffling, the cached episodes' draws.
        cache_seed: the draws of the teacher's cached episodes (the expert stage's cache) where they
            are to differ from ``seed``'s (None: ``seed``). Runs of several seeds on one linked
            teacher cache (a seed sweep for an ensemble: ``trajwp train ensemble``) set it to the
            cache's seed, and differ in their initialisation, shuffling, paraphrases and dropout only.
        threads: torch CPU threads of the training (each cached and validation episode runs on one,
            wherever it runs: :func:`trajwp.nav.episode_runner.episode_threads`).
        device: "cpu" or "cuda".

    A resume (``--resume``) takes the run's settings, from its ``config.json``: a resume whose model,
    train or agent settings differ is refused, naming the first field that differs with its saved and its
    new value; except ``workers``, ``threads`` and ``device`` (where the run works, not what it trains;
    the weights are exact for the same threads and device), ``dagger_episodes``, ``dagger_epochs``,
    ``teacher_decay`` and ``teacher_base`` before the first DAgger round has begun (nothing has read
    them: a stage-1 run goes on into rounds of any settings), ``dagger_rounds`` when it grows (the rounds
    done are the first rounds of the longer run), and ``epochs`` when it grows before DAgger has begun.
    Those are accepted, written to ``config.json`` and recorded there under ``resumed`` (the run's
    progress at the resume and each field's saved and new value).
    """

    episodes: int | None = None
    epochs: int = 10
    dagger_rounds: int = 1
    dagger_episodes: int = 200
    dagger_epochs: int = 3
    teacher_decay: int = 3000
    teacher_base: float = 0.75
    teacher_radius: float = 1.5
    batch_size: int = 32
    lr: float = 5e-4
    weight_decay: float = 1e-2
    paraphrases: int = 0
    feature_dropout: float = 0.0
    soft_targets: float = 0.0
    distance_loss: float = 0.0
    instruction_contrast: float = 0.0
    progress_loss: float = 0.0
    masked_word_loss: float = 0.0
    masked_word_rate: float = 0.15
    masked_word_kind: str = "any"
    branch_weight: float = 1.0
    branch_epochs: int = 2
    stop_radius: float | None = None
    val_episodes: int = 20
    val_every: int = 1
    resolution: int = 128
    workers: int = 2
    seed: int = 0
    cache_seed: int | None = None
    threads: int = 2
    device: str = "cpu"

    def __post_init__(self) -> None:
        require_finite_fields(self)
        owner = type(self).__name__
        require_seed(owner, self.seed)
        if self.cache_seed is not None:
            require_seed(owner, self.cache_seed, "cache_seed")
        require(0 <= self.teacher_base < 1, owner, "teacher_base", self.teacher_base, "in [0, 1)")
        require(self.teacher_radius > 0, owner, "teacher_radius", self.teacher_radius, "> 0 metres")
        require(self.weight_decay >= 0, owner, "weight_decay", self.weight_decay, ">= 0")
        require(self.branch_weight >= 1, owner, "branch_weight", self.branch_weight, ">= 1 (1: off)")
        for name in ("epochs", "batch_size", "threads", "workers", "val_every", "branch_epochs"):
            require(getattr(self, name) > 0, owner, name, getattr(self, name), "> 0")
        require(0 <= self.feature_dropout < 1, owner, "feature_dropout", self.feature_dropout, "in [0, 1)")
        require(self.soft_targets >= 0, owner, "soft_targets", self.soft_targets, ">= 0 metres")
        require(self.distance_loss >= 0, owner, "distance_loss", self.distance_loss, ">= 0")
        require(self.instruction_contrast >= 0, owner, "instruction_contrast", self.instruction_contrast, ">= 0")
        require(self.progress_loss >= 0, owner, "progress_loss", self.progress_loss, ">= 0")
        require(self.masked_word_loss >= 0, owner, "masked_word_loss", self.masked_word_loss, ">= 0")
        require(0 < self.masked_word_rate < 1, owner, "masked_word_rate", self.masked_word_rate, "in (0, 1)")
        kinds = MASKED_WORD_KINDS
        require(self.masked_word_kind in kinds, owner, "masked_word_kind", self.masked_word_kind, f"one of {kinds}")
        require(
            self.stop_radius is None or self.stop_radius >= self.teacher_radius,
            owner,
            "stop_radius",
            self.stop_radius,
            f">= teacher_radius ({self.teacher_radius} m) or None",
        )
        for name in ("dagger_rounds", "dagger_episodes", "dagger_epochs", "val_episodes", "paraphrases"):
            require(getattr(self, name) >= 0, owner, name, getattr(self, name), ">= 0")
        require(self.episodes is None or self.episodes > 0, owner, "episodes", self.episodes, "> 0 or None")
        require(self.lr > 0, owner, "lr", self.lr, "> 0")
        require(self.device in ("cpu", "cuda"), owner, "device", self.device, "'cpu' or 'cuda'")


NEWER_TRAIN_FIELDS = {
    "paraphrases": 0,
    "feature_dropout": 0.0,
    "soft_targets": 0.0,
    "distance_loss": 0.0,
    "instruction_contrast": 0.0,
    "progress_loss": 0.0,
    "stop_radius": None,
    "teacher_base": 0.75,
    "masked_word_loss": 0.0,
    "masked_word_rate": 0.15,
    "masked_word_kind": "any",
    "branch_weight": 1.0,
    "branch_epochs": 2,
    "cache_seed": None,
}
RUNTIME_SETTINGS = ("train.workers", "train.threads", "train.device")  # where the run works, not what it trains
# what only the DAgger rounds read: free to change on a resume before the first round has begun
DAGGER_SETTINGS = ("train.dagger_episodes", "train.dagger_epochs", "train.teacher_decay", "train.teacher_base")
# Fields build_navigator derives from the TWP and the train split (which the run's identity already pins).
