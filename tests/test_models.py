"""The predictors' parts: NMS, views, denoisers, guidance, truncation, encoders, checkpoints."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from tiny_configs import TINY
from trajwp.atomic import umask
from trajwp.data.shard_dataset import synthetic_batch
from trajwp.errors import TrajwpError
from trajwp.models.checkpoint import load_checkpoint, save_checkpoint
from trajwp.models.denoiser import ConditionalUnet1D, TransformerDenoiser
from trajwp.models.encoders import DDPPO_PREFIX, DDPPODepthEncoder, DDPPOResNet50, PretrainedRGBEncoder
from trajwp.models.guidance import guidance_steps, safety_cost, tsdf_guidance
from trajwp.models.location_prior import box_nms
from trajwp.models.predictor_config import GuidanceConfig, TWPConfig
from trajwp.models.twp import TWP, endpoint_error, seed_points, view_of_direction


def test_box_nms_picks_peaks_suppresses_a_wrapping_window_and_stops_at_the_threshold():
    scores = torch.zeros(120, 12)
    scores[118, 3] = 5.0
    scores[2, 7] = 4.0  # within 5 bins of 118 across 0: suppressed
    scores[60, 0] = 3.0
    scores[66, 11] = 2.0
    seeds = box_nms(scores, 5, 5, threshold=1.0)
    assert [(s.direction_bin, s.steps) for s in seeds] == [(118, 4), (60, 1), (66, 12)]
    assert len(box_nms(scores, 2, 5)) == 2
    assert [s.score for s in seeds] == sorted((s.score for s in seeds), reverse=True)


def test_view_of_direction_matches_the_panorama_sectors():
    bins = torch.tensor([0, 4, 5, 115, 119, 30, 34, 35, 110])
    assert view_of_direction(bins).tolist() == [0, 0, 1, 0, 0, 3, 3, 4, 11]


def test_horizon_is_checked():
    with pytest.raises(TrajwpError, match=r"TWPConfig\.horizon"):
        TWPConfig(horizon=10, denoiser="unet", unet_channels=(32, 64, 128))
    TWPConfig(horizon=10)  # the transformer takes any horizon
    with pytest.raises(ValueError, match="horizon"):
        TransformerDenoiser(8, horizon=12, width=16, layers=1)(
            torch.zeros(1, 10, 2), torch.tensor(0), torch.zeros(1, 8)
        )
    unet = ConditionalUnet1D(8, (16, 32, 64))
    assert unet(torch.zeros(3, 12, 2), torch.tensor([0, 1, 2]), torch.zeros(3, 8)).shape == (3, 12, 2)


def test_guidance_steps_from_either_end():
    assert guidance_steps(GuidanceConfig(steps=3, end="first"), 10) == {0, 1, 2}
    assert guidance_steps(GuidanceConfig(steps=3, end="last"), 10) == {7, 8, 9}
    assert guidance_steps(GuidanceConfig(steps=0), 10) == set()


def wall_tsdf() -> torch.Tensor:
    """A wall along x = 0.5 m (right of the agent): TSDF = 0.5 - x, truncated to [-1, 1]."""
    coords = (torch.arange(128) + 0.5) * 0.05 - 3.2
    return (0.5 - coords).clamp(-1, 1).expand(128, 128).clone()[None]


def test_guidance_never_raises_the_cost_and_leaves_safe_trajectories_alone():
    cfg = GuidanceConfig(weight=0.003, step=1.0, epsilon=0.3)
    tsdf = wall_tsdf().expand(3, 128, 128)

    def unnormalise(x):
        return x * 0.25

    x = torch.zeros(3, 12, 2)
    x[0, :, 0] = 0.15  # drifts right into the wall
    x[1, :, 1] = 0.8  # straight ahead, 0.5 m from the wall: never within ε
    x[2, :, 0] = 0.1
    x[2, :, 1] = 0.5
    before = safety_cost(torch.cumsum(unnormalise(x), 1), tsdf, 6.4, cfg.epsilon)
    guided = tsdf_guidance(x, unnormalise, tsdf, 6.4, cfg)
    after = safety_cost(torch.cumsum(unnormalise(guided), 1), tsdf, 6.4, cfg.epsilon)
    assert before[1] == 0 and torch.equal(guided[1], x[1])
    assert (after <= before + 1e-6).all() and after[0] < before[0] and after[2] < before[2]
    assert (guided[0, :, 0] < x[0, :, 0]).all()  # pushed left, away from the wall


def test_guidance_substeps_add_up_to_one_step_on_a_constant_gradient_and_the_cap_bounds_the_move():
    """On a TSDF that slopes evenly and lies within ε everywhere, J_safe's gradient is the same wherever the
    sample goes: 4 steps of step / 4 move it exactly as one step does; the cap clips that move."""
    coords = (torch.arange(128) + 0.5) * 0.05 - 3.2
    tsdf = (0.2 - 0.01 * coords).expand(128, 128).clone()[None].expand(2, 128, 128)  # x along the last axis

    def unnormalise(x):
        return x * 0.25

    x = torch.zeros(2, 12, 2)
    x[1, :, 1] = 0.4
    one = GuidanceConfig(weight=0.003, step=50.0, epsilon=0.3)
    single = tsdf_guidance(x, unnormalise, tsdf, 6.4, one)
    moved = single - x
    assert moved.abs().max() > 0.01  # it moves
    split = tsdf_guidance(x, unnormalise, tsdf, 6.4, replace(one, substeps=4))
    torch.testing.assert_close(split, single, atol=1e-5, rtol=0)
    cap = float(moved.abs().max()) / 2
    capped = tsdf_guidance(x, unnormalise, tsdf, 6.4, replace(one, substeps=4, max_shift=cap))
    torch.testing.assert_close(capped, x + moved.clamp(-cap, cap), atol=1e-5, rtol=0)
    assert (capped - x).abs().max() <= cap + 1e-6
    with pytest.raises(TrajwpError, match=r"GuidanceConfig\.substeps"):
        GuidanceConfig(substeps=0)
    with pytest.raises(TrajwpError, match=r"GuidanceConfig\.max_shift"):
        GuidanceConfig(max_shift=0.0)


def test_a_checkpoint_saved_before_multi_step_guidance_guides_as_it_did(tmp_path):
    """Its config has no substeps or max_shift: it loads with one uncapped step whatever today's defaults,
    so its tables (and the navigators trained on its candidates) stay valid; a new one keeps its own."""
    import json

    model = TWP(replace(TINY, guidance=GuidanceConfig(substeps=4, max_shift=0.2)))
    save_checkpoint(tmp_path / "new", "twp", model)
    assert load_checkpoint(tmp_path / "new")[1].config.guidance == model.config.guidance
    save_checkpoint(tmp_path / "old", "twp", model)
    config = json.loads((tmp_path / "old" / "config.json").read_text())
    del config["config"]["guidance"]["substeps"], config["config"]["guidance"]["max_shift"]
    (tmp_path / "old" / "config.json").write_text(json.dumps(config))
    guidance = load_checkpoint(tmp_path / "old")[1].config.guidance
    assert (guidance.substeps, guidance.max_shift) == (1, None)


def test_normaliser_round_trip_and_truncation():
    torch.manual_seed(0)
    model = TWP(TINY).eval()
    deltas = np.random.default_rng(0).normal(0, 0.1, (50, 12, 2))
    model.fit_normaliser(deltas)
    x = torch.as_tensor(deltas, dtype=torch.float32)
    assert model.normalise(x).abs().max() <= 1.0 + 1e-6
    torch.testing.assert_close(model.unnormalise(model.normalise(x)), x)
    batch = synthetic_batch()
    candidates = model.predict(batch["rgb"], batch["depth"], batch["tsdf"], generator=torch.Generator().manual_seed(0))
    assert len(candidates) == 2
    for per_step in candidates:
        assert 1 <= len(per_step) <= 5
        probabilities = [c.probability for c in per_step]
        assert probabilities == sorted(probabilities, reverse=True)
        for c in per_step:
            assert c.points.shape == (c.steps, 2) and c.trajectory.shape == (12, 2)
            np.testing.assert_allclose(c.waypoint, c.trajectory[c.steps - 1])
            np.testing.assert_allclose(c.points, c.trajectory[: c.steps])


def test_losses_are_finite_and_the_denoiser_learns_a_batch():
    torch.manual_seed(0)
    model = TWP(TINY)
    batch = synthetic_batch(4)
    model.fit_normaliser(batch["adjusted"].numpy())
    optimiser = torch.optim.AdamW(model.parameters(), lr=3e-3)
    g = torch.Generator().manual_seed(0)
    first = None
    for _ in range(60):
        losses = model.losses(batch, g)
        optimiser.zero_grad()
        losses["loss"].backward()
        optimiser.step()
        first = first if first is not None else {k: float(v.detach()) for k, v in losses.items()}
    assert np.isfinite(first["loss"])
    assert float(losses["prior"].detach()) < first["prior"]
    assert float(losses["diffusion"].detach()) < 0.8 * first["diffusion"]


def test_the_endpoint_term_is_zero_for_a_trajectory_ending_on_its_seed():
    """Seed (bin 30: 90° clockwise, i.e. to the right; 4 steps: 1 m): its point is (1, 0). A trajectory
    whose 4th point is there scores 0; one 0.1 m beyond it 0.01 m²; steps past the horizon read its end."""
    bins, steps = torch.tensor([30, 30, 0]), torch.tensor([4, 4, 20])
    np.testing.assert_allclose(seed_points(bins, steps).numpy(), [[1.0, 0.0], [1.0, 0.0], [0.0, 5.0]], atol=1e-12)
    on_seed = torch.zeros(3, 12, 2, dtype=torch.float64)
    on_seed[0, :, 0] = torch.arange(1, 13) * 0.25  # straight right: point 4 at (1, 0)
    on_seed[1, :, 0] = torch.arange(1, 13) * 0.25
    on_seed[1, 3, 0] = 1.1
    on_seed[2, :, 1] = torch.arange(1, 13) * 0.25  # ends at (0, 3), the seed at (0, 5): 4 m²
    torch.testing.assert_close(
        endpoint_error(on_seed, bins, steps), torch.tensor([0.0, 0.01, 4.0], dtype=torch.float64)
    )


def test_the_endpoint_term_adds_to_the_diffusion_loss_and_end_at_seed_puts_waypoints_on_their_seeds():
    torch.manual_seed(0)
    batch = synthetic_batch(2)
    plain, weighted = TWP(TINY), TWP(replace(TINY, endpoint_weight=1.0))
    weighted.load_state_dict(plain.state_dict())
    for model in (plain, weighted):
        model.fit_normaliser(batch["adjusted"].numpy())
    losses = [float(m.losses(batch, torch.Generator().manual_seed(0))["diffusion"].detach()) for m in (plain, weighted)]
    assert losses[1] > losses[0] + 1e-3  # random trajectories do not end on their seeds

    snapped = TWP(replace(TINY, end_at_seed=True)).eval()
    snapped.load_state_dict(plain.state_dict())
    args = (batch["rgb"], batch["depth"], batch["tsdf"])
    free = plain.eval().predict(*args, generator=torch.Generator().manual_seed(0))
    ends = snapped.predict(*args, generator=torch.Generator().manual_seed(0))
    for free_step, snapped_step in zip(free, ends, strict=True):
        for a, b in zip(free_step, snapped_step, strict=True):
            seed = seed_points(torch.tensor([b.direction_bin]), torch.tensor([b.steps]))[0].numpy()
            np.testing.assert_allclose(b.waypoint, seed, atol=1e-9)
            # turned and scaled about the agent: every point's distance scales alike
            ratio = np.linalg.norm(b.trajectory, axis=1) / np.linalg.norm(a.trajectory, axis=1)
            np.testing.assert_allclose(ratio, ratio[0], rtol=1e-6)
    with pytest.raises(TrajwpError, match=r"TWPConfig\.endpoint_weight"):
        replace(TINY, endpoint_weight=-1.0)


def test_a_batch_without_a_valid_trajectory_adds_nothing_to_training():
    """Every waypoint of the batch collided: the diffusion loss is 0 with zero gradients (an empty
    mean would be NaN, as stage 2 of two-stage training logged on a small last batch)."""
    torch.manual_seed(0)
    model = TWP(TINY)
    batch = synthetic_batch(2)
    model.fit_normaliser(batch["adjusted"].numpy())
    batch["filled"] = torch.zeros_like(batch["filled"])
    losses = model.losses(batch, torch.Generator().manual_seed(0))
    assert float(losses["diffusion"]) == 0.0 and np.isfinite(float(losses["loss"]))
    losses["loss"].backward()
    denoiser = list(model.denoiser.parameters())
    assert denoiser and all(p.grad is None or torch.count_nonzero(p.grad) == 0 for p in denoiser)
    # The rest of the model learns from the prior alone: the same gradients as the prior loss by itself.
    total = {name: p.grad.clone() for name, p in model.named_parameters() if p.grad is not None}
    model.zero_grad(set_to_none=True)
    model.losses(batch, torch.Generator().manual_seed(0))["prior"].backward()
    prior = {name: p.grad for name, p in model.named_parameters() if p.grad is not None}
    assert total and total.keys() == prior.keys()
    for name, grad in total.items():
        torch.testing.assert_close(grad, prior[name], rtol=0, atol=0, msg=name)


def test_checkpoint_round_trip_and_shape_errors(tmp_path):
    torch.manual_seed(0)
    model = TWP(TINY).eval()
    model.fit_normaliser(np.random.default_rng(1).normal(0, 0.1, (20, 12, 2)))
    save_checkpoint(tmp_path / "run", "twp", model)
    kind, loaded = load_checkpoint(tmp_path / "run")
    assert kind == "twp"
    for (name, a), (_, b) in zip(model.state_dict().items(), loaded.state_dict().items(), strict=True):
        assert torch.equal(a, b), name
    assert torch.equal(loaded.delta_min, model.delta_min)
    ordinary = 0o666 & ~umask()  # what a plain open() gives, so a shared run folder can be read by others
    assert all((tmp_path / "run" / f).stat().st_mode & 0o777 == ordinary for f in ("model.safetensors", "config.json"))
    config = (tmp_path / "run" / "config.json").read_text().replace('"hidden": 32', '"hidden": 64')
    (tmp_path / "run" / "config.json").write_text(config)
    with pytest.raises(TrajwpError, match=r"tensor '.*' has shape .*, the config gives"):
        load_checkpoint(tmp_path / "run")
    with pytest.raises(TrajwpError, match=r"config\.json"):
        load_checkpoint(tmp_path / "nowhere")


def test_pretrained_rgb_encoders_load_frozen_from_a_local_folder(tmp_path):
    from transformers import DINOv3ViTConfig, DINOv3ViTModel, ResNetConfig, ResNetModel

    DINOv3ViTModel(
        DINOv3ViTConfig(
            hidden_size=32,
            num_hidden_layers=1,
            num_attention_heads=2,
            intermediate_size=64,
            image_size=32,
            patch_size=16,
        )
    ).save_pretrained(tmp_path / "dinov3")
    ResNetModel(ResNetConfig(embedding_size=8, hidden_sizes=[8, 16, 16, 32], depths=[1, 1, 1, 1])).save_pretrained(
        tmp_path / "resnet"
    )
    rgb = torch.randint(0, 255, (3, 40, 40, 3), dtype=torch.uint8)
    for kind, folder in (("dinov3", "dinov3"), ("resnet50", "resnet")):
        encoder = PretrainedRGBEncoder(kind, tmp_path / folder, feature_dim=24, image_size=32).train()
        assert not encoder.backbone.training
        assert all(not p.requires_grad for p in encoder.backbone.parameters())
        out = encoder(rgb)
        assert out.shape == (3, 24)
        out.sum().backward()
        assert encoder.project.weight.grad is not None
    with pytest.raises(TrajwpError, match="is a 'resnet' model, expected 'dinov3_vit'"):
        PretrainedRGBEncoder("dinov3", tmp_path / "resnet", 24, 32)
    with pytest.raises(TrajwpError, match=r"no config\.json"):
        PretrainedRGBEncoder("dinov3", tmp_path / "missing", 24, 32)


def test_ddppo_depth_encoder_loads_the_checkpoint_key_layout(tmp_path):
    reference = DDPPOResNet50()
    keys = set(reference.state_dict())
    # habitat-lab's layout, pinned: conv1 Sequential, bottleneck ``convs``, ``downsample``, compression.
    for key in (
        "backbone.conv1.0.weight",
        "backbone.conv1.1.bias",
        "backbone.layer1.0.convs.0.weight",
        "backbone.layer1.0.convs.7.weight",
        "backbone.layer1.0.downsample.0.weight",
        "backbone.layer4.2.convs.3.weight",
        "compression.0.weight",
        "compression.1.weight",
    ):
        assert key in keys, key
    assert reference.state_dict()["backbone.layer4.0.convs.6.weight"].shape == (1024, 256, 1, 1)
    state = {DDPPO_PREFIX + k: v.clone().normal_() for k, v in reference.state_dict().items()}
    state["actor_critic.net.state_encoder.rnn.weight_ih_l0"] = torch.zeros(3)
    torch.save({"state_dict": state, "config": None}, tmp_path / "gibson-2plus-resnet50.pth")
    encoder = DDPPODepthEncoder(16, tmp_path / "gibson-2plus-resnet50.pth")
    loaded = encoder.net.state_dict()
    assert all(torch.equal(loaded[k], state[DDPPO_PREFIX + k]) for k in loaded)
    assert encoder.net(torch.rand(2, 1, 128, 128)).shape == (2, 128, 4, 4)
    assert encoder(torch.rand(2, 96, 96) * 10).shape == (2, 16)
    bad = dict(state)
    bad[DDPPO_PREFIX + "compression.0.weight"] = torch.zeros(64, 2048, 3, 3)
    torch.save({"state_dict": bad}, tmp_path / "bad.pth")
    with pytest.raises(TrajwpError, match=r"compression\.0\.weight has shape \(64, 2048, 3, 3\)"):
        DDPPODepthEncoder(16, tmp_path / "bad.pth")
    damaged = dict(state)
    damaged[DDPPO_PREFIX + "backbone.conv1.0.weight"] = state[DDPPO_PREFIX + "backbone.conv1.0.weight"].clone()
    damaged[DDPPO_PREFIX + "backbone.conv1.0.weight"][0, 0, 0, 0] = float("nan")
    torch.save({"state_dict": damaged}, tmp_path / "nan.pth")
    with pytest.raises(TrajwpError, match=r"backbone\.conv1\.0\.weight' holds 1 non-finite"):
        DDPPODepthEncoder(16, tmp_path / "nan.pth")
    (tmp_path / "garbage.pth").write_text("not a checkpoint")
    with pytest.raises(TrajwpError, match="torch checkpoint"):
        DDPPODepthEncoder(16, tmp_path / "garbage.pth")


def test_nan_depth_is_named():
    from trajwp.errors import ObservationError

    model = TWP(TINY).eval()
    batch = synthetic_batch()
    batch["depth"][1, 4, 2, 3] = float("nan")
    with pytest.raises(ObservationError, match=r"observation 1, view 4, pixel \(row 2, col 3\)"):
        model.predict(batch["rgb"], batch["depth"])


def test_location_prior_places_each_views_output_in_its_sector():
    from trajwp.models.location_prior import LocationPrior

    prior = LocationPrior(8)
    f_env = torch.zeros(1, 12, 8)
    f_env[0, 3] = 1.0  # only view 3 (bins 25..34) differs from the others
    logits, base = prior(f_env)[0], prior(torch.zeros(1, 12, 8))[0]
    differs = (logits - base).abs().sum(dim=1) > 1e-6
    assert differs.nonzero().flatten().tolist() == list(range(25, 35))


def test_ddim_with_eta_zero_is_deterministic_for_a_seed():
    model = TWP(replace(TINY, sampler="ddim", ddim_eta=0.0)).eval()
    cond = torch.randn(4, TINY.encoder.hidden + TINY.location_embedding, generator=torch.Generator().manual_seed(1))
    initial = torch.randn(4, TINY.horizon, 2, generator=torch.Generator().manual_seed(2))
    runs = [
        model.sample(cond, set(), None, 6.4, torch.Generator().manual_seed(seed), initial=initial) for seed in (3, 4)
    ]
    assert torch.equal(runs[0], runs[1])  # no noise after x_T: the step generator does not matter
    ddpm = TWP(TINY).eval()
    ddpm.load_state_dict(model.state_dict())
    noisy = [ddpm.sample(cond, set(), None, 6.4, torch.Generator().manual_seed(s), initial=initial) for s in (3, 4)]
    assert not torch.equal(noisy[0], noisy[1])  # DDPM adds noise at every step but the last
    again = ddpm.sample(cond, set(), None, 6.4, torch.Generator().manual_seed(3), initial=initial)
    assert torch.equal(noisy[0], again)  # and is deterministic for a seed too


def test_ddim_can_skip_steps_and_guidance_counts_the_steps_it_takes():
    from trajwp.errors import TrajwpError

    fast = TWP(replace(TINY, sampler="ddim", inference_steps=5)).eval()
    assert fast.config.reverse_steps == 5
    fast.sampler.set_timesteps(5)
    assert len(fast.sampler.timesteps) == 5
    with pytest.raises(TrajwpError, match="inference_steps"):
        replace(TINY, inference_steps=5)  # DDPM cannot skip steps
    with pytest.raises(TrajwpError, match=r"guidance\.steps"):
        replace(TINY, sampler="ddim", inference_steps=2)  # 3 guided steps of 2
