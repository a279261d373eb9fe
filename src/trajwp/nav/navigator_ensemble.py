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

from pathlib import Path
from typing import Any

from torch import nn

from trajwp.errors import TrajwpError
from trajwp.models.checkpoint import CONFIG_FILE, checkpoint_identity, load_checkpoint, read_checkpoint_config
from trajwp.models.ten_ensemble import TENEnsemble
from trajwp.models.weights import WEIGHTS_FILE

ENSEMBLE_FIELD = "ensemble"
SOURCES_FIELD = "ensemble_sources"  # where the writer copied the members from (not shipped)
MEMBERS_FOLDER = "members"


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
    "SOURCES_FIELD",
    "member_folders",
    "member_identities",
    "weights_digests",
    "with_members",
]
