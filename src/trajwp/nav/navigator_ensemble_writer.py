"""Writing navigator ensembles (``trajwp train ensemble``): trained navigators of one agent copied into
one run folder of the layout :mod:`trajwp.nav.navigator_ensemble` reads."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

from trajwp.atomic import write_bytes_atomic
from trajwp.config_fields import config_from_json
from trajwp.errors import TrajwpError
from trajwp.models.checkpoint import CONFIG_FILE, load_checkpoint, read_checkpoint_config
from trajwp.models.ten_ensemble import shared_field_mismatch
from trajwp.models.weights import WEIGHTS_FILE
from trajwp.nav.navigator import NavigatorActingConfig
from trajwp.nav.navigator_checkpoint import VOCAB_FILE, navigator_identity, read_navigator_vocab, resolve_predictor
from trajwp.nav.navigator_ensemble import ENSEMBLE_FIELD, MEMBERS_FOLDER, SOURCES_FIELD
from trajwp.run_folder import differences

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


def _acting_difference(first: dict[str, Any], other: dict[str, Any]) -> str | None:
    """The first acting setting two members' ``agent`` records differ in, read as
    :class:`NavigatorActingConfig` (so a field one record lacks takes its default): "agent.NAME: a vs b"."""
    parsed = [asdict(config_from_json(NavigatorActingConfig, agent, "agent")) for agent in (first, other)]
    difference = next(differences(*parsed, "agent."), None)
    return None if difference is None else f"{difference[0]}: {difference[1]!r} vs {difference[2]!r}"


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
    identities = [navigator_identity(folder) for folder in folders]
    models = [load_checkpoint(folder, expect=("ten",))[1] for folder in folders]
    vocabs = [read_navigator_vocab(folder, model.config) for folder, model in zip(folders, models, strict=True)]
    for i in range(1, len(folders)):
        what = f"--navigator {i}: {folders[i]} does not choose on member 0's ({folders[0]}) states"
        for key in PREDICTOR_FIELDS:
            theirs, ours = (
                identity[key] and identity[key]["weights_sha256"] for identity in (identities[i], identities[0])
            )
            if theirs != ours:
                raise TrajwpError(f"{what}: its {key} weights differ (sha256 {theirs} vs {ours})")
        difference = _acting_difference(configs[0]["agent"], configs[i]["agent"])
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
    head[SOURCES_FIELD] = [str(folder.resolve()) for folder in folders]
    write_bytes_atomic(out / CONFIG_FILE, json.dumps(head, indent=1).encode())
    return out


__all__ = ["write_navigator_ensemble"]
