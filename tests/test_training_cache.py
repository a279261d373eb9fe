"""The training cache: the shards' samples exactly, refused for another horizon or grid, built atomically
and anew when the shards change, and the same training as on the shards."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from trajwp.data.shard_dataset import TWPShardDataset
from trajwp.data.shards import ShardError
from trajwp.data.training_cache import CACHE_DIR, MANIFEST, TrainingCacheDataset, build_training_cache


@pytest.fixture
def shards(small_shards, tmp_path):
    folder = tmp_path / "shards"
    shutil.copytree(small_shards[0], folder, ignore=shutil.ignore_patterns(CACHE_DIR))  # no cache of other tests
    return folder


def test_the_cache_round_trips_the_shards_exactly(shards):
    cache = TrainingCacheDataset(build_training_cache(shards))
    reference = TWPShardDataset(shards)
    assert len(cache) == len(reference) > 0
    for i in range(len(reference)):
        a, b = cache[i], reference[i]
        assert a.keys() == b.keys()
        for name in a:
            assert a[name].dtype == b[name].dtype and a[name].shape == b[name].shape, name
            assert np.array_equal(a[name].numpy(), b[name].numpy(), equal_nan=a[name].is_floating_point()), name
    assert cache.indices_of_kind(0) == reference.indices_of_kind(0)


def test_a_cache_of_another_horizon_or_grid_is_refused(shards):
    folder = build_training_cache(shards)
    with pytest.raises(ShardError, match="horizon = 12, expected 8"):
        TrainingCacheDataset(folder, horizon=8)
    with pytest.raises(ShardError, match=r"tsdf\.resolution"):
        TrainingCacheDataset(folder, tsdf_resolution=0.1)
    with pytest.raises(ShardError, match="no training cache"):
        TrainingCacheDataset(shards)


def test_the_cache_is_built_atomically_and_anew_when_the_shards_change(shards, monkeypatch):
    from trajwp.data.shards import ShardReader

    real = ShardReader.array
    calls = {"n": 0}

    def failing(self, name):
        calls["n"] += 1
        if calls["n"] > 30:
            raise KeyboardInterrupt  # a kill in the middle of the build
        return real(self, name)

    monkeypatch.setattr(ShardReader, "array", failing)
    with pytest.raises(KeyboardInterrupt):
        build_training_cache(shards)
    assert not (shards / CACHE_DIR).exists()
    assert not list(shards.glob(f".{CACHE_DIR}.*"))  # no half-made folder left
    monkeypatch.undo()
    folder = build_training_cache(shards)
    stamp = (folder / MANIFEST).stat().st_mtime_ns
    assert build_training_cache(shards) == folder and (folder / MANIFEST).stat().st_mtime_ns == stamp  # reused
    full = len(TrainingCacheDataset(folder))
    index = json.loads((shards / "index.json").read_text())
    del index["shards"][sorted(index["shards"])[0]]  # the shards changed: one scene fewer
    (shards / "index.json").write_text(json.dumps(index))
    smaller = TrainingCacheDataset(build_training_cache(shards))
    assert len(smaller) == len(TWPShardDataset(shards)) < full


def test_training_on_the_cache_is_training_on_the_shards(shards, tmp_path):
    from trajwp.models.predictor_config import CWPConfig, EncoderConfig
    from trajwp.train.predictor_training import TrainConfig, train_predictor

    model = CWPConfig(encoder=EncoderConfig(rgb="none", image_size=32, hidden=32, layers=1, heads=2))  # no resize
    rows = {}
    for cached in (True, False):
        config = TrainConfig(epochs=1, batch_size=8, val_samples=0, calibration_samples=8, cache=cached)
        rows[cached] = train_predictor("cwp", shards, tmp_path / f"run_{cached}", model, config)
    assert rows[True]["train_loss"] == pytest.approx(rows[False]["train_loss"], rel=1e-6)


def test_a_cache_at_the_encoders_size_holds_the_views_as_the_encoders_resize_them(shards):
    import torch

    from tiny_configs import TINY
    from trajwp.models.encoders import area_resize
    from trajwp.models.twp import TWP

    small = TrainingCacheDataset(build_training_cache(shards, image_size=16))
    full = TWPShardDataset(shards)
    assert (shards / f"{CACHE_DIR}_16").is_dir()
    a, b = small[0], full[0]
    assert a["rgb"].shape == (12, 16, 16, 3) and a["depth"].shape == (12, 16, 16)
    area = area_resize(b["rgb"].permute(0, 3, 1, 2).float(), 16).permute(0, 2, 3, 1)
    assert (a["rgb"].float() - area).abs().max() <= 0.5 + 1e-4  # the area mean, rounded to uint8
    depth = area_resize(b["depth"].unsqueeze(1), 16).squeeze(1)
    torch.testing.assert_close(a["depth"], depth, atol=5e-3, rtol=1e-3)  # float16
    model = TWP(TINY).eval()  # TINY's cnn encoders read 16²
    with torch.no_grad():
        cached = model.encoder(a["rgb"][None], a["depth"][None])
        encoded = model.encoder(b["rgb"][None], b["depth"][None])
    torch.testing.assert_close(cached, encoded, atol=2e-2, rtol=2e-2)
