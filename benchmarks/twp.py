"""Speed of the TWP (medians of repeated runs, on this machine's cores; torch threads = --threads).

    python benchmarks/twp.py [--repeats 21] [--threads 2] [--head-only] [--json]

Figures: the TWP head per navigation step (prior + NMS + K = 5 seeds x 10 denoising steps with 3 guided
steps + truncation), with and without guidance and with the guidance in one step instead of ten, for the transformer denoiser (the default) and the 1-D
U-Net; the whole prediction including the panorama encoder at 128²; the CWP baseline's prediction; and
training throughput (source poses per second, batch 16, forward + backward + AdamW): on synthetic
batches (the model alone; and stage 2 of two-stage training, the denoiser on cached F_env), and end to end from real shards through the training cache and through the
zipped shards (one epoch each of `train_predictor`; shards of a small generated dataset unless
--shards is given), with the ratio of the synthetic figure to each.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from collections.abc import Callable
from pathlib import Path

import torch

from timing import median_seconds
from trajwp.data.collect import collect
from trajwp.data.dataset import DatasetConfig, generate_dataset
from trajwp.data.shard_dataset import synthetic_batch
from trajwp.models.cwp import CWP
from trajwp.models.predictor_config import GuidanceConfig, TWPConfig
from trajwp.models.twp import TWP
from trajwp.train.predictor_training import TrainConfig, train_predictor

ONE_STEP = GuidanceConfig(step=1.0, substeps=1)  # the guidance before issue 26: one step of 1.0


def median_ms(fn: Callable[[], object], repeats: int, warmup: int = 3) -> float:
    return 1000 * median_seconds(fn, repeats, warmup)


def small_shards(root: Path) -> Path:
    """Shards of a 3-scene generated dataset at 128² (about 150 source poses)."""
    config = DatasetConfig(train_scenes=3, val_unseen_scenes=1, episodes_per_scene=4, seed=0, two_storey_share=0.0)
    generate_dataset(root / "data", config, workers=2)
    collect(root / "data", "train", root / "shards", workers=2)
    return root / "shards"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=21)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--shards", default=None, help="real shards for the end-to-end figures (default: generated)")
    parser.add_argument("--head-only", action="store_true", help="the prediction figures alone, not training's")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    results: dict[str, float] = {}
    one = synthetic_batch(1, waypoints=4, resolution=128)
    for denoiser in ("transformer", "unet"):
        model = TWP(TWPConfig(denoiser=denoiser, nms_threshold=-1.0)).eval()
        with torch.no_grad():
            f_env = model.encoder(one["rgb"], one["depth"])
        results[f"head_{denoiser}_guided_ms"] = median_ms(
            lambda m=model, f=f_env: m.candidates(f, one["tsdf"]), args.repeats
        )
        results[f"head_{denoiser}_unguided_ms"] = median_ms(
            lambda m=model, f=f_env: m.candidates(f, one["tsdf"], guidance=False), args.repeats
        )
        results[f"head_{denoiser}_guided_one_step_ms"] = median_ms(  # NaviDiffusor's single step
            lambda m=model, f=f_env: m.candidates(f, one["tsdf"], guidance_config=ONE_STEP), args.repeats
        )
        results[f"head_{denoiser}_substeps_vs_one_step"] = (
            results[f"head_{denoiser}_guided_ms"] / results[f"head_{denoiser}_guided_one_step_ms"]
        )
        results[f"denoiser_{denoiser}_parameters_m"] = sum(p.numel() for p in model.denoiser.parameters()) / 1e6
        if denoiser == "transformer":
            results["twp_full_128_ms"] = median_ms(
                lambda m=model: m.predict(one["rgb"], one["depth"], one["tsdf"]), args.repeats
            )
            seeds = len(model.candidates(f_env, one["tsdf"])[0])
            results["seeds_per_step"] = seeds
    cwp = CWP().eval()
    results["cwp_full_128_ms"] = median_ms(lambda: cwp.predict_waypoints(None, one["depth"]), args.repeats)
    if not args.head_only:
        training_figures(args, results)
    if args.json:
        print(json.dumps(results, indent=1))
        return
    for name, value in results.items():
        print(f"{name:32s} {value:9.2f}")


def training_figures(args: argparse.Namespace, results: dict[str, float]) -> None:
    """Training throughput: synthetic batches, stage 2 on cached F_env, and end to end from shards."""
    model = TWP().train()
    model.fit_normaliser(torch.randn(100, 12, 2).numpy() * 0.1)
    optimiser = torch.optim.AdamW(model.parameters(), lr=1e-4)
    batch = synthetic_batch(16, waypoints=4, resolution=128)

    def train_step() -> None:
        loss = model.losses(batch)["loss"]
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()

    results["train_twp_samples_per_s"] = 16 / (median_ms(train_step, max(3, args.repeats // 4), warmup=1) / 1000)
    f_env = torch.randn(16, 12, model.config.encoder.hidden)  # stage 2 of two-stage training: cached F_env
    head = [p for name, p in model.named_parameters() if not name.startswith(("encoder.", "prior."))]
    head_optimiser = torch.optim.AdamW(head, lr=1e-4)

    def head_step() -> None:
        loss = model.diffusion_loss(f_env, batch)
        head_optimiser.zero_grad()
        loss.backward()
        head_optimiser.step()

    results["train_twp_stage2_head_samples_per_s"] = 16 / (median_ms(head_step, args.repeats, warmup=2) / 1000)
    with tempfile.TemporaryDirectory() as tmp:
        shards = Path(args.shards) if args.shards else small_shards(Path(tmp))
        for name, cached in (("cache", True), ("shards", False)):
            config = TrainConfig(epochs=1, val_samples=0, calibration_samples=16, cache=cached, threads=args.threads)
            row = train_predictor("twp", shards, Path(tmp) / f"run_{name}", TWPConfig(), config)
            results[f"train_twp_end_to_end_{name}_samples_per_s"] = row["samples_per_s"]
            results[f"synthetic_over_end_to_end_{name}"] = results["train_twp_samples_per_s"] / row["samples_per_s"]


if __name__ == "__main__":
    main()
