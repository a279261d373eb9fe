"""The node-centric waypoint predictor (CWP, Hong et al. 2022), the baseline TWP replaces.

The panorama encoder (depth only for ETPNav's predictor, RGB-D for RecBERT / SmartWay's) feeds a head
regressing the 120 x 12 target heatmap with MSE; box NMS picks up to K bins, each read as the waypoint
at its bin centre, which the agent reaches by a straight line (turn, then forward steps).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from trajwp.geometry.polar import polar_bin_centre
from trajwp.models.location_prior import LocationPrior, Seed, box_nms
from trajwp.models.panorama import PanoramaEncoder
from trajwp.models.predictor_config import CWPConfig


class CWP(nn.Module):
    """Inputs: rgb (B, 12, S, S, 3) uint8 (ignored depth-only), depth (B, 12, S, S) metres."""

    def __init__(self, config: CWPConfig | None = None) -> None:
        super().__init__()
        self.config = config or CWPConfig()
        self.encoder = PanoramaEncoder(self.config.encoder)
        self.head = LocationPrior(self.config.encoder.hidden)

    def heatmap(self, rgb: torch.Tensor | None, depth: torch.Tensor) -> torch.Tensor:
        """(B, 120, 12) predicted heatmap (the target's scale: peaks near 10)."""
        return self.head(self.encoder(rgb if self.config.encoder.rgb != "none" else None, depth))

    def losses(
        self, batch: dict[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> dict[str, torch.Tensor]:
        loss = F.mse_loss(self.heatmap(batch["rgb"], batch["depth"]), batch["heatmap"])
        return {"heatmap": loss, "loss": loss}

    @torch.no_grad()
    def predict_seeds(self, rgb: torch.Tensor | None, depth: torch.Tensor) -> list[list[Seed]]:
        cfg = self.config
        return [box_nms(h, cfg.max_candidates, cfg.nms_window, cfg.nms_threshold) for h in self.heatmap(rgb, depth)]

    def predict_waypoints(self, rgb: torch.Tensor | None, depth: torch.Tensor) -> list[np.ndarray]:
        """Per observation, (n, 2) egocentric waypoints at the picked bins' centres."""
        out = []
        for seeds in self.predict_seeds(rgb, depth):
            bins = np.array([s.direction_bin for s in seeds], dtype=np.int64)
            steps = np.array([s.steps for s in seeds], dtype=np.int64)
            out.append(polar_bin_centre(bins, steps - 1).reshape(-1, 2))
        return out
