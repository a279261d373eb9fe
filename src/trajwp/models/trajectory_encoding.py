"""Visually-grounded trajectory encoding (§4.2, the paper's equations, one module).

For a candidate trajectory τ = {p_1, ..., p_ŝ}:

    h_i = W·I_i + e_pos(p_i) + e_step(i)          (I_i: the metric map's feature at p_i, bilinear)
    E_τ = {h_1, ..., h_ŝ}
    e_τ = Attention(Q = q_traj, K = E_τ, V = E_τ)  (attention pooling with a learnable query)
    v̂_node = v_node + e_τ                          (the ghost node's embedding)

and the trajectory-to-cell enhancement adds to each metric-map cell the mean e_τ of the trajectories
crossing it.
"""

from __future__ import annotations

import torch
from torch import nn


class TrajectoryEncoder(nn.Module):
    """E_τ and e_τ of a batch of trajectories.

    Shapes: features (M, P, C) metric-map features at the points, points (M, P, 2) egocentric metres,
    mask (M, P) True at real points -> e_τ (M, D); trajectories with no point give zeros.
    """

    def __init__(self, map_feature_dim: int, hidden: int, max_points: int, heads: int) -> None:
        super().__init__()
        self.visual = nn.Linear(map_feature_dim, hidden)
        self.position = nn.Sequential(nn.Linear(2, hidden), nn.GELU(), nn.Linear(hidden, hidden))
        self.step = nn.Embedding(max_points, hidden)
        self.query = nn.Parameter(torch.zeros(1, 1, hidden))
        nn.init.normal_(self.query, std=0.02)
        self.pool = nn.MultiheadAttention(hidden, heads, batch_first=True)
        self.norm = nn.LayerNorm(hidden)

    def sequence(self, features: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
        """E_τ (M, P, D): h_i = W·I_i + e_pos(p_i) + e_step(i)."""
        steps = torch.arange(points.shape[1], device=points.device)
        return self.visual(features) + self.position(points) + self.step(steps)[None]

    def forward(self, features: torch.Tensor, points: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        if features.shape[0] == 0:
            return features.new_zeros((0, self.query.shape[-1]))
        sequence = self.sequence(features, points)
        any_point = mask.any(dim=1)
        safe_mask = mask | ~any_point[:, None]  # attention needs one key; emptied again below
        query = self.query.expand(len(sequence), 1, -1)
        pooled, _ = self.pool(query, sequence, sequence, key_padding_mask=~safe_mask)
        return self.norm(pooled[:, 0]) * any_point[:, None]


def trajectory_to_cell(cells: torch.Tensor, crossing: torch.Tensor, edges: torch.Tensor) -> torch.Tensor:
    """Add to each cell the mean trajectory feature of the trajectories crossing it.

    Shapes: cells (B, G², D), crossing (B, G², N) >= 0 (how many points of node n's trajectory fall in
    the cell), edges (B, N, D) e_τ per node (zeros where a node has none) -> (B, G², D).
    """
    crosses = (crossing > 0).to(cells.dtype)
    count = crosses.sum(dim=2, keepdim=True).clamp_min(1.0)
    return cells + torch.bmm(crosses, edges) / count
