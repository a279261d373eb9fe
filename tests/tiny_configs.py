"""Tiny model, training and run configs shared by the test modules (a helper, not a test module: test
modules import these from here, never from one another)."""

from __future__ import annotations

from trajwp.models.predictor_config import CWPConfig, EncoderConfig, GuidanceConfig, TWPConfig
from trajwp.train.predictor_training import TrainConfig

# The predictor tests' TWP: a 2-head 16² encoder, a 1-layer denoiser.
TINY = TWPConfig(
    encoder=EncoderConfig(image_size=16, hidden=32, layers=1, heads=2), denoiser_width=32, denoiser_layers=1
)

# The navigator tests' TWP (the predictor a tiny TEN is trained on): a 16-d location embedding, and its
# guidance in one gradient step (the navigator tests are not about guidance; ten steps cost every decision).
TINY_TWP = TWPConfig(
    encoder=EncoderConfig(image_size=16, hidden=32, layers=1),
    denoiser_width=32,
    denoiser_layers=1,
    location_embedding=16,
    guidance=GuidanceConfig(step=1.0, substeps=1),
)

# The predictor-training tests' CWP (depth only) and a 2-epoch training config.
CWP_TINY = CWPConfig(encoder=EncoderConfig(rgb="none", image_size=16, hidden=32, layers=1, heads=2))
QUICK = TrainConfig(epochs=2, batch_size=8, val_samples=8, calibration_samples=16, warmup_steps=2)

# A tiny `train ten` config (the YAML a navigator test run is given).
TINY_RUN = {
    "model": {"hidden": 32, "layers": 1, "metric_grid": 5, "text": {"layers": 1}},
    "train": {"resolution": 32, "batch_size": 8, "workers": 1, "dagger_epochs": 1},
    "agent": {"max_decisions": 3},
}
