"""The noise-prediction network ε_φ(τ_i, i, S_k): a 1-D temporal U-Net with FiLM conditioning, after
Diffusion Policy's ``ConditionalUnet1D`` (small components composed; written for this project)."""

from __future__ import annotations

import itertools
import math

import torch
from torch import nn


class SinusoidalEmbedding(nn.Module):
    """(B,) diffusion step indices -> (B, dim) sinusoidal features."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.dim = dim

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device) / max(1, half - 1))
        angles = t.float()[:, None] * freqs[None, :]
        return torch.cat([angles.sin(), angles.cos()], dim=-1)


class ConvBlock(nn.Module):
    """Conv1d -> GroupNorm -> Mish on (B, C, T)."""

    def __init__(self, cin: int, cout: int, kernel: int) -> None:
        super().__init__()
        self.block = nn.Sequential(nn.Conv1d(cin, cout, kernel, padding=kernel // 2), nn.GroupNorm(8, cout), nn.Mish())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.block(x)


class FiLMResidualBlock(nn.Module):
    """Two conv blocks; the condition scales and shifts the first one's output per channel (FiLM)."""

    def __init__(self, cin: int, cout: int, cond_dim: int, kernel: int) -> None:
        super().__init__()
        self.first, self.second = ConvBlock(cin, cout, kernel), ConvBlock(cout, cout, kernel)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * cout))
        self.residual = nn.Conv1d(cin, cout, 1) if cin != cout else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        scale, shift = self.film(cond).unsqueeze(-1).chunk(2, dim=1)
        return self.second(self.first(x) * scale + shift) + self.residual(x)


class ConditionalUnet1D(nn.Module):
    """ε-prediction network over T two-dimensional displacements.

    Args:
        cond_dim: size of the condition S_k.
        channels: channels per level; the horizon must divide by 2^(len(channels) - 1).
        step_dim: size of the diffusion-step embedding.
        kernel: temporal kernel size.

    Shapes: sample (B, T, 2), step (B,) or scalar, cond (B, cond_dim) -> (B, T, 2).
    """

    def __init__(
        self, cond_dim: int, channels: tuple[int, ...] = (64, 128, 256), step_dim: int = 64, kernel: int = 3
    ) -> None:
        super().__init__()
        self.step_embedding = nn.Sequential(
            SinusoidalEmbedding(step_dim),
            nn.Linear(step_dim, 4 * step_dim),
            nn.Mish(),
            nn.Linear(4 * step_dim, step_dim),
        )
        full = cond_dim + step_dim
        widths = [2, *channels]
        self.down = nn.ModuleList()
        for i, (cin, cout) in enumerate(itertools.pairwise(widths)):
            last = i == len(channels) - 1
            self.down.append(
                nn.ModuleList(
                    [
                        FiLMResidualBlock(cin, cout, full, kernel),
                        FiLMResidualBlock(cout, cout, full, kernel),
                        nn.Identity() if last else nn.Conv1d(cout, cout, 3, stride=2, padding=1),
                    ]
                )
            )
        self.mid = nn.ModuleList([FiLMResidualBlock(channels[-1], channels[-1], full, kernel) for _ in range(2)])
        self.up = nn.ModuleList()
        # Every up level doubles the length back (the finest level's skip is not used, as in Diffusion Policy).
        for cout, cin in zip(reversed(channels[:-1]), reversed(channels[1:]), strict=True):
            self.up.append(
                nn.ModuleList(
                    [
                        FiLMResidualBlock(2 * cin, cout, full, kernel),
                        FiLMResidualBlock(cout, cout, full, kernel),
                        nn.ConvTranspose1d(cout, cout, 4, stride=2, padding=1),
                    ]
                )
            )
        self.final = nn.Sequential(ConvBlock(channels[0], channels[0], kernel), nn.Conv1d(channels[0], 2, 1))

    def forward(self, sample: torch.Tensor, step: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        step = step.expand(sample.shape[0]) if step.dim() == 0 else step
        c = torch.cat([cond, self.step_embedding(step)], dim=-1)
        x = sample.transpose(1, 2)
        skips = []
        for first, second, downsample in self.down:
            x = second(first(x, c), c)
            skips.append(x)
            x = downsample(x)
        for block in self.mid:
            x = block(x, c)
        for first, second, upsample in self.up:
            x = torch.cat([x, skips.pop()], dim=1)
            x = upsample(second(first(x, c), c))
        return self.final(x).transpose(1, 2)


class TransformerDenoiser(nn.Module):
    """ε-prediction network as a small transformer: one condition token (S_k and the step embedding)
    followed by the T displacement tokens with learned positions; pre-norm encoder layers.

    Shapes: sample (B, T, 2), step (B,) or scalar, cond (B, cond_dim) -> (B, T, 2).

    Raises:
        ValueError: a sample whose horizon is not the one the network was built for.
    """

    def __init__(
        self, cond_dim: int, horizon: int, width: int = 128, layers: int = 3, heads: int = 4, step_dim: int = 64
    ) -> None:
        super().__init__()
        self.horizon = horizon
        self.step_embedding = nn.Sequential(SinusoidalEmbedding(step_dim), nn.Linear(step_dim, step_dim), nn.Mish())
        self.condition = nn.Linear(cond_dim + step_dim, width)
        self.input = nn.Linear(2, width)
        self.position = nn.Parameter(torch.zeros(1, horizon + 1, width))
        nn.init.normal_(self.position, std=0.02)
        layer = nn.TransformerEncoderLayer(width, heads, 2 * width, dropout=0.0, batch_first=True, norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(width)
        self.output = nn.Linear(width, 2)

    def forward(self, sample: torch.Tensor, step: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        if sample.shape[1] != self.horizon:
            raise ValueError(f"sample horizon {sample.shape[1]} != the denoiser's {self.horizon}")
        step = step.expand(sample.shape[0]) if step.dim() == 0 else step
        token = self.condition(torch.cat([cond, self.step_embedding(step)], dim=-1)).unsqueeze(1)
        h = torch.cat([token, self.input(sample)], dim=1) + self.position
        return self.output(self.norm(self.encoder(h))[:, 1:])
