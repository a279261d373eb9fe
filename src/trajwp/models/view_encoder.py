"""The navigator's view encoder: what each view holds, as the instructions name it.

The TWP's panorama encoder is trained for geometry; the instructions talk about rooms, wall colours,
floors and landmarks by category, colour and material. The view encoder maps one RGB-D view to the
logits of :data:`trajwp.sim.view_labels.CONCEPTS` (multi-label), and the navigator reads their
probabilities as the semantic half of its node features. The embedded default (``kind = "cnn"``) is
trained from scratch on the simulator's own labels (``trajwp train encoder``), standing in for the
paper's CLIP features, which cannot be downloaded here; ``kind = "dinov3"`` or ``"clip"`` puts a frozen
local model of that kind under a trained linear head instead (its RGB alone).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from trajwp.errors import require, require_finite_fields
from trajwp.models.encoders import PRETRAINED_RGB_KINDS, PretrainedRGBEncoder, SmallCNN, area_resize
from trajwp.sim.view_labels import CONCEPTS

VIEW_ENCODER_KINDS = ("cnn", *PRETRAINED_RGB_KINDS)
DEPTH_SCALE = 5.0  # metres: depth enters the CNN as clip(d, 0, 2 * DEPTH_SCALE) / DEPTH_SCALE - 1


@dataclass(frozen=True)
class ViewEncoderConfig:
    """The view encoder.

    Attributes:
        kind: "cnn" (RGB-D, trained from scratch: the embedded default), or a frozen local model ("dinov3",
            "clip", "resnet50", from ``weights``) under a trained head (RGB only).
        weights: the local model folder of a pretrained kind.
        image_size: the CNN's views are area-resized to this side (a pretrained kind's to at least 224).
        width: the CNN's first layer's channels (then 2x, 4x, 4x).
        embedding: the width of the layer before the concept logits.
        concepts: the number of concepts (``len(CONCEPTS)``; a checkpoint of another count is refused).
    """

    kind: str = "cnn"
    weights: str | None = None
    image_size: int = 64
    width: int = 32
    embedding: int = 256
    concepts: int = len(CONCEPTS)

    def __post_init__(self) -> None:
        require_finite_fields(self)
        owner = type(self).__name__
        require(self.kind in VIEW_ENCODER_KINDS, owner, "kind", self.kind, f"one of {VIEW_ENCODER_KINDS}")
        require(self.kind == "cnn" or self.weights is not None, owner, "weights", self.weights, "a local folder")
        require(self.kind != "cnn" or self.weights is None, owner, "weights", self.weights, "None for the cnn")
        require(self.image_size >= 16, owner, "image_size", self.image_size, ">= 16 pixels")
        require(self.width >= 8 and self.width % 8 == 0, owner, "width", self.width, "a multiple of 8")
        require(self.embedding >= 1, owner, "embedding", self.embedding, ">= 1")
        require(self.concepts == len(CONCEPTS), owner, "concepts", self.concepts, f"{len(CONCEPTS)} (CONCEPTS)")


class ViewEncoder(nn.Module):
    """RGB (N, S, S, 3) uint8 and depth (N, S, S) metres -> concept logits (N, len(CONCEPTS))."""

    def __init__(self, config: ViewEncoderConfig | None = None) -> None:
        super().__init__()
        self.config = cfg = config or ViewEncoderConfig()
        self.frozen_prefixes: tuple[str, ...] = ()
        if cfg.kind == "cnn":
            self.backbone: nn.Module = SmallCNN(4, cfg.embedding, cfg.width)
        else:
            side = max(224, cfg.image_size)  # the released models' side, as the predictors' (CLIP: its own)
            self.backbone = PretrainedRGBEncoder(cfg.kind, str(cfg.weights), cfg.embedding, side)
            self.frozen_prefixes = ("backbone.backbone.",)
        self.classifier = nn.Linear(cfg.embedding, cfg.concepts)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        if self.config.kind != "cnn":
            return self.classifier(F.gelu(self.backbone(rgb)))
        colour = rgb.permute(0, 3, 1, 2).float() / 127.5 - 1.0
        metres = depth.float().nan_to_num(0.0).clamp(0.0, 2 * DEPTH_SCALE)[:, None] / DEPTH_SCALE - 1.0
        x = area_resize(torch.cat([colour, metres], dim=1), self.config.image_size)
        return self.classifier(F.gelu(self.backbone(x)))

    def concept_probabilities(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """(N, len(CONCEPTS)) sigmoid probabilities: the navigator's semantic view features."""
        return torch.sigmoid(self.forward(rgb, depth))


def concept_loss(logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Binary cross-entropy of concept logits (N, C) to multi-hot labels (N, C), averaged."""
    return F.binary_cross_entropy_with_logits(logits, labels)
