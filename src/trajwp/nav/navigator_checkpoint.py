"""Navigator run folders: the TEN checkpoint plus the predictors it runs on, loaded as one bundle.

A navigator run holds ``model.safetensors`` + ``config.json`` (model "ten", its :class:`TENConfig`) and,
in ``config.json``, ``twp`` (the TWP run whose encoder and candidates it uses), ``cwp`` (the node-centric
predictor of the ``cwp`` navigator, or null), ``view_encoder`` (the view encoder of an agent whose
``view_features`` are "encoder", or null) and ``agent`` (the :class:`NavigatorActingConfig` it was
trained with). Relative predictor paths resolve against the current folder first, then the run folder.

``vocab.json`` beside them is the navigator's own word vocabulary (its train split's): the navigator
tokenises each instruction's text with it, so an episode file's ``instruction_tokens``, which mean
something only in that file's ``instruction_vocab``, are never read.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from trajwp.config_fields import config_from_json, config_in_file
from trajwp.errors import TrajwpError
from trajwp.models.checkpoint import (
    CONFIG_FILE,
    checkpoint_identity,
    load_checkpoint,
    read_checkpoint_config,
    save_checkpoint,
)
from trajwp.models.factory import build_model
from trajwp.models.navigator_config import TENConfig, TextConfig
from trajwp.nav.navigator import Navigator, NavigatorActingConfig, SlotPolicy, TENSlotPolicy
from trajwp.nav.navigator_ensemble import member_identities, with_members
from trajwp.sim.episodes import InstructionVocab

VOCAB_FILE = "vocab.json"
SENTENCE_END = "."  # the token that ends a sentence in the instructions' vocabularies


@dataclass
class NavigatorBundle:
    """The frozen predictors, the navigator and the acting settings of one run."""

    twp: Any
    ten: Any
    agent_config: NavigatorActingConfig
    vocab: InstructionVocab
    cwp: Any = None
    view_encoder: Any = None
    teacher_radius: float = 1.5  # metres: the STOP radius of the teacher the run was trained with

    def policy(self) -> SlotPolicy:
        """The slot policy of the run's TEN, with its acting config's STOP threshold."""
        return TENSlotPolicy(self.ten, self.agent_config.stop_threshold)

    def navigator(
        self,
        policy: SlotPolicy | None = None,
        record: bool = False,
        teacher_radius: float | None = None,
        seed: int = 0,
        teacher_path_weight: float = 0.0,
    ) -> Navigator:
        """A navigator over the bundle's predictors (the slot policy: TEN's unless given; the teacher's
        path weight: :class:`trajwp.nav.teacher.Teacher`'s)."""
        cfg = self.ten.config
        return Navigator(
            self.twp,
            policy or self.policy(),
            self.agent_config,
            self.vocab,
            self.cwp,
            cfg.metric_grid,
            cfg.metric_cell,
            cfg.max_trajectory_points,
            record,
            teacher_radius,
            seed,
            self.view_encoder,
            teacher_path_weight,
        )


def _predictor(path: str | Path, expected: str, owner: str) -> Any:
    folder = Path(path)
    if not (folder / CONFIG_FILE).is_file():
        raise TrajwpError(f"{owner}: the {expected} checkpoint {folder} does not exist (no {CONFIG_FILE})")
    kind, model = load_checkpoint(folder)
    if kind != expected:
        raise TrajwpError(f"{owner}: {folder} is a {kind!r} checkpoint, expected {expected!r}")
    model.requires_grad_(False)
    return model


def build_navigator(
    twp_checkpoint: str | Path,
    ten_config: TENConfig | None,
    words: Sequence[str],
    cwp_checkpoint: str | Path | None = None,
    semantic_width: int = 0,
    concept_blocks: int = 1,
) -> tuple[Any, TENConfig]:
    """A new TEN sized to its TWP (feature widths, horizon), the view features' ``semantic_width`` and
    ``concept_blocks`` (:class:`NavigatorActingConfig`'s) and the dataset's vocabulary ``words``
    (:func:`vocabulary_text_config`)."""
    twp = _predictor(twp_checkpoint, "twp", "--twp")
    if cwp_checkpoint is not None:
        _predictor(cwp_checkpoint, "cwp", "--cwp")
    cfg = sized_ten_config(ten_config or TENConfig(), twp, semantic_width, concept_blocks)
    cfg = replace(cfg, text=vocabulary_text_config(cfg.text, words, cfg.sentence_progress, cfg.masked_words))
    return build_model("ten", cfg), cfg


def vocabulary_text_config(
    text: TextConfig, words: Sequence[str], sentence_progress: bool = False, masked_words: bool = False
) -> TextConfig:
    """``text`` with the fields the vocabulary ``words`` fixes: its size and, with sentence embeddings,
    the navigator's ``sentence_progress`` or its ``masked_words`` (which never hides a sentence end),
    the id of the sentence end ".".

    Raises:
        TrajwpError: one of those with a vocabulary that has no ".".
    """
    text = replace(text, vocab_size=len(words))
    readers = (
        ("model.text.sentence_embedding", text.sentence_embedding),
        ("model.sentence_progress", sentence_progress),
        ("model.masked_words", masked_words),
    )
    setting = next((name for name, reads in readers if reads), None)
    if setting is None:
        return text
    if SENTENCE_END not in words:
        raise TrajwpError(
            f"{setting} needs the sentence end {SENTENCE_END!r} in the vocabulary ({len(words)} words), which has none"
        )
    return replace(text, sentence_end_token=list(words).index(SENTENCE_END))


def sized_ten_config(config: TENConfig, twp: Any, semantic_width: int, concept_blocks: int = 1) -> TENConfig:
    """``config`` with the widths its TWP's features and the view features' ``semantic_width`` and
    ``concept_blocks`` give (the node features, the map's channels, the trajectories' points, the first
    concept column and the blocks the sentence match reads).

    Raises:
        TrajwpError: ``sentence_match`` without view features.
    """
    if config.sentence_match and not semantic_width:
        raise TrajwpError(
            f"model.sentence_match {config.sentence_match} matches sentences against view concepts: it needs "
            "agent.view_features 'encoder' or 'labels'"
        )
    widths = _feature_widths(twp, semantic_width, config.sentence_match, concept_blocks)
    return replace(config, **widths, max_trajectory_points=twp.config.horizon)


def _feature_widths(twp: Any, semantic_width: int, sentence_match: int, concept_blocks: int) -> dict[str, int]:
    """The TENConfig widths that the TWP's features and the view features' ``semantic_width`` and
    ``concept_blocks`` fix."""
    return {
        "node_feature_dim": twp.config.encoder.hidden + semantic_width,
        "map_feature_dim": twp.encoder.map_channels,
        "concept_offset": twp.config.encoder.hidden if sentence_match else 0,
        "concept_blocks": concept_blocks if sentence_match else 1,
    }


def save_navigator(
    folder: str | Path,
    ten: Any,
    twp_checkpoint: str | Path,
    cwp_checkpoint: str | Path | None,
    agent_config: NavigatorActingConfig,
    vocab: InstructionVocab,
    extra: dict[str, Any] | None = None,
    view_encoder_checkpoint: str | Path | None = None,
) -> Path:
    """Write the navigator checkpoint with the predictors (and view encoder) it runs on and its vocabulary."""
    vocab.write(Path(folder) / VOCAB_FILE)
    references = {
        "twp": str(twp_checkpoint),
        "cwp": str(cwp_checkpoint) if cwp_checkpoint else None,
        "view_encoder": str(view_encoder_checkpoint) if view_encoder_checkpoint else None,
        "agent": asdict(agent_config),
    }
    return save_checkpoint(folder, "ten", ten, references | (extra or {}))


def resolve_predictor(reference: str, folder: Path) -> Path:
    """A predictor path of a navigator's config: as given where it is a checkpoint from here (or
    absolute), else relative to the run ``folder``."""
    path = Path(reference)
    if path.is_absolute() or (path / CONFIG_FILE).is_file():
        return path
    return folder / path


def load_bundle(
    folder: str | Path | None = None,
    *,
    twp: str | Path | None = None,
    cwp: str | Path | None = None,
    ten_config: TENConfig | None = None,
    agent_config: NavigatorActingConfig | None = None,
    vocab: InstructionVocab | None = None,
    view_encoder: str | Path | None = None,
) -> NavigatorBundle:
    """A navigator run folder as a bundle, or (without ``folder``) a fresh TEN of ``ten_config`` and
    ``vocab`` over the given predictors (what the decision cache's workers use before loading the
    current weights).

    Raises:
        TrajwpError: a missing file, a checkpoint of another kind, a navigator whose widths do not match
            its TWP, or a vocabulary that is not its word encoder's (named).
    """
    if folder is None:
        if twp is None or ten_config is None or vocab is None:
            raise TrajwpError(
                "a navigator bundle needs a run folder, or a TWP checkpoint, a TEN config and a vocabulary"
            )
        return NavigatorBundle(
            _predictor(twp, "twp", "--twp"),
            build_model("ten", ten_config).eval(),
            agent_config or NavigatorActingConfig(),
            vocab,
            _predictor(cwp, "cwp", "--cwp") if cwp else None,
            _predictor(view_encoder, "view_encoder", "--view-encoder") if view_encoder else None,
        )
    folder = Path(folder)
    if not (folder / CONFIG_FILE).is_file():
        raise TrajwpError(
            f"--ckpt: {folder} is not a navigator run (no {CONFIG_FILE}); train one with 'trajwp train ten'"
        )
    data = read_checkpoint_config(folder)
    if data["model"] != "ten":
        raise TrajwpError(f"--ckpt: {folder} is a {data['model']!r} checkpoint, not a navigator ('ten')")
    config_path = folder / CONFIG_FILE
    twp_path = resolve_predictor(str(twp or data.get("twp") or ""), folder)
    twp_model = _predictor(twp_path, "twp", f"{config_path} field 'twp'")
    ten_cfg = config_from_json(TENConfig, data["config"])
    saved_agent = None
    if data.get("agent"):
        with config_in_file(config_path):
            saved_agent = config_from_json(NavigatorActingConfig, data["agent"], "agent")
    acting = agent_config or saved_agent or NavigatorActingConfig()
    widths = _feature_widths(twp_model, acting.semantic_width, ten_cfg.sentence_match, acting.concept_blocks)
    for name, width in widths.items():
        if getattr(ten_cfg, name) != width:
            raise TrajwpError(
                f"{config_path}: field 'config.{name}' is {getattr(ten_cfg, name)} but its TWP {twp_path} with "
                f"view_features {acting.view_features!r} gives {width} (the navigator was trained on other features)"
            )
    vocab = read_navigator_vocab(folder, ten_cfg)
    _, ten = load_checkpoint(folder)
    ten = with_members(folder, data, ten.requires_grad_(False))
    cwp_reference = cwp or data.get("cwp")
    cwp_model = (
        _predictor(resolve_predictor(str(cwp_reference), folder), "cwp", f"{config_path} field 'cwp'")
        if cwp_reference
        else None
    )
    view_reference = view_encoder or data.get("view_encoder")
    if acting.view_features == "encoder" and not view_reference:
        raise TrajwpError(f"{config_path}: view_features 'encoder' but no field 'view_encoder' (its checkpoint)")
    view_model = (
        _predictor(
            resolve_predictor(str(view_reference), folder), "view_encoder", f"{config_path} field 'view_encoder'"
        )
        if view_reference and acting.view_features == "encoder"
        else None
    )
    train = data.get("train") if isinstance(data.get("train"), dict) else {}
    radius = float(train.get("teacher_radius", NavigatorBundle.teacher_radius))
    return NavigatorBundle(twp_model, ten, acting, vocab, cwp_model, view_model, radius)


def read_navigator_vocab(folder: Path, config: TENConfig) -> InstructionVocab:
    """The vocabulary of the navigator run ``folder`` (its ``vocab.json``).

    Raises:
        TrajwpError: there is none (a run written before navigators carried one), it is damaged, or its
            size is not that of the word encoder's embedding table (``config.text.vocab_size``).
    """
    path = folder / VOCAB_FILE
    if not path.is_file():
        raise TrajwpError(
            f"--ckpt: {folder} has no {VOCAB_FILE}, the navigator's own vocabulary (a run from before navigators "
            f"carried one): write its train split's there, read_split('DATA/train/train.json.gz').vocab.write('{path}')"
        )
    vocab = InstructionVocab.read(path)
    if config.text.kind == "word" and len(vocab.word_list) != config.text.vocab_size:
        raise TrajwpError(
            f"{path}: {len(vocab.word_list)} words, but the navigator's word encoder has "
            f"{config.text.vocab_size} (field 'config.text.vocab_size' of {folder / CONFIG_FILE}): another run's vocabulary"
        )
    return vocab


def navigator_identity(folder: str | Path) -> dict[str, Any]:
    """What an evaluation records of a navigator run: its checkpoint's, its ensemble members' (if any) and
    its predictors' hashes."""
    folder = Path(folder)
    data = read_checkpoint_config(folder)
    predictors = {
        name: checkpoint_identity(resolve_predictor(str(data[name]), folder)) if data.get(name) else None
        for name in ("twp", "cwp", "view_encoder")
    }
    members = member_identities(folder, data)
    return checkpoint_identity(folder) | predictors | ({"members": members} if members else {})
