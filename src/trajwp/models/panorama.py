"""The panorama encoder: per-view RGB and depth features, the Feature Fusion Module, and a transformer
over the 12 views giving F_env (12 x H).

Feature fusion (SmartWay-style): each view's RGB feature is the query of a multi-head attention over
the depth features of that view and its two neighbours (the panorama wraps round), added back to the
RGB feature. Without an RGB encoder (the depth-only ETPNav predictor), the depth features go straight
to the transformer.
"""

from __future__ import annotations

import torch
from torch import nn

from trajwp.errors import ObservationError
from trajwp.models.encoders import build_depth_encoder, build_rgb_encoder
from trajwp.models.predictor_config import EncoderConfig


class FeatureFusion(nn.Module):
    """RGB view features attend to the depth features of views i-1, i, i+1.

    Shapes: rgb, depth (B, V, H) -> (B, V, H).
    """

    def __init__(self, hidden: int, heads: int) -> None:
        super().__init__()
        self.attention = nn.MultiheadAttention(hidden, heads, batch_first=True)
        self.norm = nn.LayerNorm(hidden)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        b, v, h = rgb.shape
        neighbours = torch.stack([depth.roll(1, dims=1), depth, depth.roll(-1, dims=1)], dim=2)  # (B, V, 3, H)
        query = rgb.reshape(b * v, 1, h)
        fused, _ = self.attention(query, neighbours.reshape(b * v, 3, h), neighbours.reshape(b * v, 3, h))
        return self.norm(rgb + fused.reshape(b, v, h))


def check_depth(depth: torch.Tensor) -> None:
    """Raise :class:`ObservationError` naming the first observation, view and pixel whose depth is NaN,
    infinite or negative (depth (B, V, S, S) metres)."""
    bad = ~torch.isfinite(depth) | (depth < 0)
    if bool(bad.any()):
        b, v, r, c = (int(i) for i in torch.nonzero(bad)[0])
        raise ObservationError(
            f"depth: {int(bad.sum())} values are NaN, infinite or negative; first in observation {b}, view {v}, "
            f"pixel (row {r}, col {c}) = {float(depth[b, v, r, c])}"
        )


class PanoramaEncoder(nn.Module):
    """RGB (B, V, S, S, 3) uint8 and depth (B, V, S, S) metres -> F_env (B, V, H)."""

    def __init__(self, config: EncoderConfig, views: int = 12) -> None:
        super().__init__()
        h = config.hidden
        self.rgb = build_rgb_encoder(config.rgb, h, config.image_size, config.rgb_weights)
        self.depth = build_depth_encoder(config.depth, h, config.image_size, config.depth_weights)
        self.fusion = FeatureFusion(h, config.heads) if self.rgb is not None else None
        self.view_embedding = nn.Parameter(torch.zeros(1, views, h))
        nn.init.normal_(self.view_embedding, std=0.02)
        layer = nn.TransformerEncoderLayer(h, config.heads, 2 * h, dropout=0.0, batch_first=True, norm_first=True)
        self.transformer = nn.TransformerEncoder(layer, config.layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(h)

    @property
    def map_channels(self) -> int:
        """Channels of the spatial feature map (the RGB encoder's, or the depth encoder's without one)."""
        return (self.rgb or self.depth).map_channels

    def forward(self, rgb: torch.Tensor | None, depth: torch.Tensor) -> torch.Tensor:
        return self.forward_spatial(rgb, depth)[0]

    def forward_spatial(self, rgb: torch.Tensor | None, depth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """F_env (B, V, H) and the per-view spatial feature maps (B, V, C, h, w) of the RGB encoder (of
        the depth encoder without one)."""
        check_depth(depth)
        b, v = depth.shape[:2]
        features, spatial = self.depth.forward_spatial(depth.flatten(0, 1))
        features = features.view(b, v, -1)
        if self.rgb is not None and self.fusion is not None:
            assert rgb is not None
            rgb_features, spatial = self.rgb.forward_spatial(rgb.flatten(0, 1))
            features = self.fusion(rgb_features.view(b, v, -1), features)
        f_env = self.norm(self.transformer(features + self.view_embedding))
        return f_env, spatial.view(b, v, *spatial.shape[1:])
