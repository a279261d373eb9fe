"""TSDF guidance of the reverse diffusion process (§4.1; NaviDiffusor's cost guidance).

J_safe(τ) = Σ_i max(0, ε − TSDF(p_i)) over the trajectory's points p_i (cumulative sums of the
un-normalised displacements); after a guided scheduler step the normalised sample moves against the
cost's gradient, τ ← τ − step · ∇_τ (weight · J_safe), in one step or in several smaller ones with a cap
on how far they move it. With ``cost_in_cells`` the cost is measured in
TSDF cells (metres / resolution), the pixel units NaviDiffusor's constants (0.003, 1.0) were set for.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from trajwp.geometry.tsdf import sample_tsdf
from trajwp.models.predictor_config import GuidanceConfig


def guidance_steps(config: GuidanceConfig, total: int) -> set[int]:
    """Indices (0 = the first, noisiest reverse step) of the guided steps."""
    n = min(config.steps, total)
    return set(range(n)) if config.end == "first" else set(range(total - n, total))


def safety_cost(points: torch.Tensor, tsdf: torch.Tensor, size: float, epsilon: float) -> torch.Tensor:
    """J_safe per trajectory: Σ_i max(0, ε − TSDF(p_i)) in metres.

    Shapes: points (M, T, 2) egocentric metres, tsdf (M, H, W) metres -> (M,).
    """
    return torch.relu(epsilon - sample_tsdf(tsdf, points, size)).sum(dim=1)


def cost_gradient(
    x: torch.Tensor,
    unnormalise: Callable[[torch.Tensor], torch.Tensor],
    tsdf: torch.Tensor,
    size: float,
    config: GuidanceConfig,
) -> torch.Tensor:
    """∇_x (weight · J_safe) of normalised samples x (M, T, 2) against their TSDFs (M, H, W): (M, T, 2)."""
    x = x.detach().requires_grad_(True)
    with torch.enable_grad():
        points = torch.cumsum(unnormalise(x), dim=1)
        cost = safety_cost(points, tsdf, size, config.epsilon)
        if config.cost_in_cells:
            cost = cost / (size / tsdf.shape[-1])
        (gradient,) = torch.autograd.grad(config.weight * cost.sum(), x)
    return gradient


def tsdf_guidance(
    x: torch.Tensor,
    unnormalise: Callable[[torch.Tensor], torch.Tensor],
    tsdf: torch.Tensor,
    size: float,
    config: GuidanceConfig,
) -> torch.Tensor:
    """The guidance of one denoising step on normalised samples x (M, T, 2) against their TSDFs (M, H, W):
    ``config.substeps`` gradient steps of ``step / substeps``, the sample's total move capped at
    ``config.max_shift`` per coordinate."""
    start = x.detach()
    x = start
    for _ in range(config.substeps):
        x = x - (config.step / config.substeps) * cost_gradient(x, unnormalise, tsdf, size, config)
        if config.max_shift is not None:
            x = start + (x - start).clamp(-config.max_shift, config.max_shift)
    return x.detach()
