"""The location prior over 120 directions x 12 step counts, and the seeds picked from it by box NMS."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from trajwp.geometry.polar import NUM_DIRECTION_BINS, NUM_DISTANCE_BINS


class LocationPrior(nn.Module):
    """An MLP over the flattened F_env: (B, V, H) -> logits (B, 120, 12), one softmax over all cells."""

    def __init__(self, hidden: int, views: int = 12, width: int = 512) -> None:
        super().__init__()
        self.mlp = nn.Sequential(
            nn.Linear(views * hidden, width),
            nn.GELU(),
            nn.Linear(width, NUM_DIRECTION_BINS * NUM_DISTANCE_BINS),
        )

    def forward(self, f_env: torch.Tensor) -> torch.Tensor:
        return self.mlp(f_env.flatten(1)).view(-1, NUM_DIRECTION_BINS, NUM_DISTANCE_BINS)


@dataclass(frozen=True)
class Seed:
    """A pick of the NMS: direction bin, step count (distance bin + 1) and its score."""

    direction_bin: int
    steps: int
    score: float


def box_nms(scores: torch.Tensor, max_picks: int, window: int, threshold: float = 0.0) -> list[Seed]:
    """Box NMS on one (120, 12) score map (REFERENCE.md): repeatedly take the best cell and suppress
    ±``window`` direction bins (wrapping round 360°) over every distance; stop at ``max_picks`` or when
    the best remaining score is at most ``threshold``."""
    remaining = scores.detach().clone().float()
    directions = remaining.shape[0]
    seeds = []
    for _ in range(max_picks):
        best = int(torch.argmax(remaining))
        a, d = divmod(best, remaining.shape[1])
        score = float(remaining[a, d])
        if score <= threshold or score == float("-inf"):
            break
        seeds.append(Seed(direction_bin=a, steps=d + 1, score=score))
        rows = [(a + k) % directions for k in range(-window, window + 1)]
        remaining[rows, :] = float("-inf")
    return seeds
