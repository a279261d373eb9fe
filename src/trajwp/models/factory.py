"""The model factory: a TWP, CWP, TEN or view encoder built by kind from its config (LeRobot's ``policies/factory``);
loading and saving them is :mod:`trajwp.models.checkpoint`'s."""

from __future__ import annotations

from typing import Any

from torch import nn

from trajwp.errors import TrajwpError
from trajwp.models.predictor_config import CWPConfig, TWPConfig

MODEL_KINDS = ("twp", "cwp", "ten", "view_encoder")


def _check_kind(kind: str) -> None:
    if kind not in MODEL_KINDS:
        raise TrajwpError(f"unknown model {kind!r} (choose from: {', '.join(MODEL_KINDS)})")


def build_model(kind: str, config: Any) -> nn.Module:
    """A new model of ``kind`` (one of :data:`MODEL_KINDS`) from its config."""
    from trajwp.models.cwp import CWP
    from trajwp.models.ten import TEN
    from trajwp.models.twp import TWP
    from trajwp.models.view_encoder import ViewEncoder

    _check_kind(kind)
    return {"twp": TWP, "cwp": CWP, "ten": TEN, "view_encoder": ViewEncoder}[kind](config)


def config_class(kind: str) -> type:
    """The config dataclass of a model kind."""
    from trajwp.models.navigator_config import TENConfig
    from trajwp.models.view_encoder import ViewEncoderConfig

    _check_kind(kind)
    return {"twp": TWPConfig, "cwp": CWPConfig, "ten": TENConfig, "view_encoder": ViewEncoderConfig}[kind]
