"""The location prior over 120 directions x 12 step counts, and the seeds picked from it by box NMS."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from trajwp.geometry.polar import NUM_DIRECTION_BINS, NUM_DISTANCE_BINS


class LocationPrior(nn.Module):
    """Logits over 120 directions x 12 step counts from F_env (one softmax over all cells).

    As in CWP, every view predicts the 10 direction bins of its own 30° sector (bins 10i - 5 .. 10i + 4
    for view i) with an MLP shared by all views, so the head turns with the panorama.

    Shapes: f_env (B, V, H) -> (B, 120, 12).
    """

    def __init__(self, hidden: int, views: int = 12, width: int = 256) -> None:
        super().__init__()
        self.bins_per_view = NUM_DIRECTION_BINS // views
        self.mlp = nn.Sequential(
            nn.Linear(hidden, width),
            nn.GELU(),
            nn.Linear(width, self.bins_per_view * NUM_DISTANCE_BINS),
        )

    def forward(self, f_env: torch.Tensor) -> torch.Tensor:
        b, v, _ = f_env.shape
        per_view = self.mlp(f_env).view(b, v * self.bins_per_view, NUM_DISTANCE_BINS)  # row 10i + j
        # Row 10i + j holds direction bin 10i + j - 5 (view i is centred on bin 10i).
        return torch.roll(per_view, shifts=-(self.bins_per_view // 2), dims=1)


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
