"""Speed of the TWP (medians of repeated runs, on this machine's cores; torch threads = --threads).

    python benchmarks/twp.py [--repeats 21] [--threads 2] [--json]

Figures: the TWP head per navigation step (prior + NMS + K = 5 seeds x 10 denoising steps with 3 guided
steps + truncation), with and without guidance, for the transformer denoiser (the default) and the 1-D
U-Net; the whole prediction including the panorama encoder at 128²; the CWP baseline's prediction; and
training throughput (source poses per second, batch 16, forward + backward + AdamW).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable

import torch

from timing import median_seconds
from trajwp.models.config import TWPConfig
from trajwp.models.cwp import CWP
from trajwp.models.twp import TWP


def median_ms(fn: Callable[[], object], repeats: int, warmup: int = 3) -> float:
    return 1000 * median_seconds(fn, repeats, warmup)


def fake_batch(batch: int, resolution: int, waypoints: int = 4) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    return {
        "rgb": torch.randint(0, 255, (batch, 12, resolution, resolution, 3), dtype=torch.uint8, generator=g),
        "depth": torch.rand((batch, 12, resolution, resolution), generator=g) * 5,
        "tsdf": torch.rand((batch, 128, 128), generator=g) - 0.2,
        "heatmap": torch.rand((batch, 120, 12), generator=g),
        "waypoint_mask": torch.ones((batch, waypoints), dtype=torch.bool),
        "filled": torch.full((batch, waypoints), 12, dtype=torch.int16),
        "adjusted": torch.randn((batch, waypoints, 12, 2), generator=g) * 0.1,
        "direction_bin": torch.randint(0, 120, (batch, waypoints), generator=g).to(torch.int16),
        "steps": torch.randint(1, 13, (batch, waypoints), generator=g).to(torch.int16),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=21)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    results: dict[str, float] = {}
    one = fake_batch(1, 128)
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
        results[f"denoiser_{denoiser}_parameters_m"] = sum(p.numel() for p in model.denoiser.parameters()) / 1e6
        if denoiser == "transformer":
            results["twp_full_128_ms"] = median_ms(
                lambda m=model: m.predict(one["rgb"], one["depth"], one["tsdf"]), args.repeats
            )
            seeds = len(model.candidates(f_env, one["tsdf"])[0])
            results["seeds_per_step"] = seeds
    cwp = CWP().eval()
    results["cwp_full_128_ms"] = median_ms(lambda: cwp.predict_waypoints(None, one["depth"]), args.repeats)

    model = TWP().train()
    model.fit_normaliser(torch.randn(100, 12, 2).numpy() * 0.1)
    optimiser = torch.optim.AdamW(model.parameters(), lr=1e-4)
    batch = fake_batch(16, 128)

    def train_step() -> None:
        loss = model.losses(batch)["loss"]
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()

    results["train_twp_samples_per_s"] = 16 / (median_ms(train_step, max(3, args.repeats // 4), warmup=1) / 1000)
    if args.json:
        print(json.dumps(results, indent=1))
        return
    for name, value in results.items():
        print(f"{name:32s} {value:9.2f}")


if __name__ == "__main__":
    main()
