"""Navigator ensembles as run folders: several trained navigators of one agent that choose together
(:class:`trajwp.models.ten_ensemble.TENEnsemble`), loaded wherever a navigator run is (``--ckpt``,
``benchmark nav --agent twp=DIR``, ``ship --navigator``).

An ensemble folder is member 0's navigator folder (its ``config.json`` with the predictor paths made
absolute, ``model.safetensors`` and ``vocab.json``) whose ``config.json`` also lists the other members,
``"ensemble": ["members/1", ...]`` relative to it, each a ``config.json`` (model "ten", its
:class:`TENConfig`, training and acting settings) and ``model.safetensors``; ``ensemble_sources``
records the folders they were copied from. Every member was trained on the same TWP, CWP and view
encoder (the weights' sha256), with the same acting settings and vocabulary: they read one state.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from torch import nn

from trajwp.atomic import write_bytes_atomic
from trajwp.errors import TrajwpError
from trajwp.models.checkpoint import CONFIG_FILE, checkpoint_identity, load_checkpoint, read_checkpoint_config
from trajwp.models.ten_ensemble import TENEnsemble, shared_field_mismatch
from trajwp.models.weights import WEIGHTS_FILE
from trajwp.nav.navigator_checkpoint import VOCAB_FILE, read_navigator_vocab, resolve_predictor

ENSEMBLE_FIELD = "ensemble"
MEMBERS_FOLDER = "members"
PREDICTOR_FIELDS = ("twp", "cwp", "view_encoder")


def _trained_navigator(folder: Path, what: str) -> dict[str, Any]:
    """A ``trajwp train ten`` navigator folder's config (an ensemble's is refused: members are single)."""
    if not (folder / CONFIG_FILE).is_file():
        raise TrajwpError(f"{what} {folder}: not a navigator run (no {CONFIG_FILE}); train one with 'trajwp train ten'")
    data = read_checkpoint_config(folder)
    if data["model"] != "ten" or "agent" not in data:
        raise TrajwpError(f"{what} {folder}: a {data['model']!r} checkpoint, not a trained navigator ('ten')")
    if data.get(ENSEMBLE_FIELD):
        raise TrajwpError(f"{what} {folder}: already an ensemble; give its members' run folders instead")
    return data


def _predictor_digests(folder: Path, data: dict[str, Any]) -> dict[str, str | None]:
    from trajwp.run_folder import file_digest

    return {
        key: file_digest(resolve_predictor(str(data[key]), folder) / WEIGHTS_FILE) if data.get(key) else None
        for key in PREDICTOR_FIELDS
    }


def _first_agent_difference(first: dict[str, Any], other: dict[str, Any]) -> str | None:
    for key in sorted(set(first) | set(other)):
        if first.get(key) != other.get(key):
            return f"agent.{key}: {first.get(key)!r} vs {other.get(key)!r}"
    return None


def write_navigator_ensemble(members: list[str | Path], out: str | Path) -> Path:
    """Write the ensemble of the trained navigators ``members`` (run folders or their ``stages/NAME``;
    the first is member 0) into the new folder ``out``; member 0's ``config.json`` is written last, so
    a folder without it is an unfinished write, never a navigator.

    Raises:
        TrajwpError: fewer than two members, ``out`` already holding something, a member that is not a
            trained navigator or is an ensemble, or two that differ in their predictors' weights, acting
            settings, vocabulary or state layout (the member and the field named). Nothing is written then.
    """
    folders = [Path(member) for member in members]
    if len(folders) < 2:
        raise TrajwpError(f"--navigator: an ensemble needs at least two navigators, got {len(folders)}")
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise TrajwpError(f"--out {out}: exists and is not an empty folder (nothing was written)")
    configs = [_trained_navigator(folder, f"--navigator {i}:") for i, folder in enumerate(folders)]
    digests = [_predictor_digests(folder, data) for folder, data in zip(folders, configs, strict=True)]
    models = [load_checkpoint(folder, expect=("ten",))[1] for folder in folders]
    vocabs = [read_navigator_vocab(folder, model.config) for folder, model in zip(folders, models, strict=True)]
    for i in range(1, len(folders)):
        what = f"--navigator {i}: {folders[i]} does not choose on member 0's ({folders[0]}) states"
        for key in PREDICTOR_FIELDS:
            if digests[i][key] != digests[0][key]:
                raise TrajwpError(f"{what}: its {key} weights differ (sha256 {digests[i][key]} vs {digests[0][key]})")
        difference = _first_agent_difference(configs[0]["agent"], configs[i]["agent"])
        if difference:
            raise TrajwpError(f"{what}: {difference}")
        if vocabs[i].word_list != vocabs[0].word_list:
            raise TrajwpError(f"{what}: its {VOCAB_FILE} is another vocabulary")
        mismatch = shared_field_mismatch(models[0].config, models[i].config)
        if mismatch:
            raise TrajwpError(f"{what}: config.{mismatch}")
    out.mkdir(parents=True, exist_ok=True)
    references = []
    for i, (folder, data) in enumerate(zip(folders[1:], configs[1:], strict=True), start=1):
        member = out / MEMBERS_FOLDER / str(i)
        write_bytes_atomic(member / WEIGHTS_FILE, (folder / WEIGHTS_FILE).read_bytes())  # a copy: never a link
        own = {key: value for key, value in data.items() if key not in PREDICTOR_FIELDS}
        write_bytes_atomic(member / CONFIG_FILE, json.dumps(own, indent=1).encode())
        references.append(f"{MEMBERS_FOLDER}/{i}")
    for name in (WEIGHTS_FILE, VOCAB_FILE):
        write_bytes_atomic(out / name, (folders[0] / name).read_bytes())
    head = dict(configs[0])
    for key in PREDICTOR_FIELDS:
        if head.get(key):
            head[key] = str(resolve_predictor(str(head[key]), folders[0]).resolve())
    head[ENSEMBLE_FIELD] = references
    head["ensemble_sources"] = [str(folder.resolve()) for folder in folders]
    write_bytes_atomic(out / CONFIG_FILE, json.dumps(head, indent=1).encode())
    return out


def member_folders(folder: Path, data: dict[str, Any]) -> list[Path]:
    """The folders of an ensemble's members after member 0 (none for a single navigator).

    Raises:
        TrajwpError: the ``ensemble`` field is not a list of folder names inside ``folder``.
    """
    references = data.get(ENSEMBLE_FIELD) or []
    if not isinstance(references, list) or not all(
        isinstance(r, str) and ".." not in Path(r).parts for r in references
    ):
        raise TrajwpError(
            f"{folder / CONFIG_FILE}: field {ENSEMBLE_FIELD!r} is {references!r}, not a list of its member folders"
        )
    return [folder / reference for reference in references]


def with_members(folder: Path, data: dict[str, Any], ten: nn.Module) -> nn.Module:
    """``ten`` (member 0 of the navigator run ``folder``, config ``data``) alone, or with the members its
    ``ensemble`` field lists as a :class:`TENEnsemble`.

    Raises:
        TrajwpError: a member missing or damaged, or one that reads other states (named).
    """
    folders = member_folders(folder, data)
    if not folders:
        return ten
    members = [ten]
    for member in folders:
        if not (member / CONFIG_FILE).is_file():
            raise TrajwpError(f"{folder / CONFIG_FILE}: ensemble member {member} is missing (no {CONFIG_FILE})")
        model = load_checkpoint(member, expect=("ten",))[1]
        if model.config.text.kind == "word" and model.config.text.vocab_size != ten.config.text.vocab_size:
            raise TrajwpError(
                f"{member / CONFIG_FILE}: field 'config.text.vocab_size' is {model.config.text.vocab_size}, the "
                f"ensemble's vocabulary has {ten.config.text.vocab_size} words"
            )
        members.append(model.requires_grad_(False))
    return TENEnsemble(members).eval()


def weights_digests(folder: str | Path) -> list[str]:
    """The sha256 of a navigator folder's weights, then of each ensemble member's (one for a single
    navigator): two folders choose alike only where these lists are equal."""
    from trajwp.run_folder import file_digest

    folder = Path(folder)
    members = member_folders(folder, read_checkpoint_config(folder)) if (folder / CONFIG_FILE).is_file() else []
    return [file_digest(f / WEIGHTS_FILE) for f in [folder, *members]]


def member_identities(folder: Path, data: dict[str, Any]) -> list[dict[str, str]]:
    """What an evaluation records of an ensemble's other members: their files' sha256 (none if single)."""
    return [checkpoint_identity(member) for member in member_folders(folder, data)]


__all__ = [
    "ENSEMBLE_FIELD",
    "member_folders",
    "member_identities",
    "weights_digests",
    "with_members",
    "write_navigator_ensemble",
]
