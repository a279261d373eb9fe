"""Typed configs of the predictors, with the paper's values as defaults (saved beside every checkpoint)."""

from __future__ import annotations

from dataclasses import dataclass, field

from trajwp.errors import require, require_finite_fields

RGB_ENCODERS = ("cnn", "dinov3", "resnet50", "none")
DEPTH_ENCODERS = ("cnn", "ddppo")
GUIDANCE_ENDS = ("first", "last")
DENOISERS = ("transformer", "unet")
PRIOR_LOSSES = ("mse", "cross_entropy")
SAMPLERS = ("ddpm", "ddim")


@dataclass(frozen=True)
class EncoderConfig:
    """The panorama encoder.

    Attributes:
        rgb: "cnn" (trained from scratch; the embedded default), "dinov3" or "resnet50" (frozen, from
            ``rgb_weights``), or "none" (depth only, as ETPNav's waypoint predictor).
        depth: "cnn" or "ddppo" (the DD-PPO ResNet-50; frozen when ``depth_weights`` is given).
        rgb_weights, depth_weights: local paths of pretrained weights (nothing downloads).
        image_size: side the views are resized to for the ``cnn`` encoders (pixels).
        hidden: feature size H of F_env (12 x H).
        layers, heads: the panorama transformer over the 12 views.
    """

    rgb: str = "cnn"
    depth: str = "cnn"
    rgb_weights: str | None = None
    depth_weights: str | None = None
    image_size: int = 64
    hidden: int = 128
    layers: int = 2
    heads: int = 4

    def __post_init__(self) -> None:
        require_finite_fields(self)
        owner = type(self).__name__
        require(self.rgb in RGB_ENCODERS, owner, "rgb", self.rgb, f"one of {RGB_ENCODERS}")
        require(self.depth in DEPTH_ENCODERS, owner, "depth", self.depth, f"one of {DEPTH_ENCODERS}")
        require(self.image_size >= 16, owner, "image_size", self.image_size, ">= 16 pixels")
        require(self.hidden % self.heads == 0, owner, "hidden", self.hidden, f"a multiple of heads ({self.heads})")
        require(self.layers >= 1, owner, "layers", self.layers, ">= 1")


@dataclass(frozen=True)
class GuidanceConfig:
    """TSDF guidance (§4.1 and the appendix): NaviDiffusor's cost weight, and its single update step taken
    in 10 smaller ones. The default (5.0 in 10 steps of 0.5, uncapped) was chosen on graph nodes of the
    train split: with the large TWP it opens 92.5 % of the waypoints against NaviDiffusor's single step
    of 1.0 (87.2 %) and leaves 3.8 % of the points nearer than ε (10.7 %); one step of 5.0 overshoots.
    Checkpoints saved before ``substeps`` existed load with one step (:data:`trajwp.models.checkpoint.
    LEGACY_GUIDANCE`) and keep their step.

    Attributes:
        weight: the cost weight (0.003).
        step: the update step on the normalised sample (5.0; NaviDiffusor's 1.0 in one step).
        steps: guided denoising steps (3).
        end: which end of the reverse process they are counted from: "first" (the noisiest steps) or
            "last" (the final ones). The predictor benchmark decides the default, "last": on the
            embedded val_unseen split, guiding the last 3 steps cuts the share of trajectory points
            within ε of an obstacle from 14.5 % to 9.3 %, while guiding the first 3 leaves it at 14.4 %
            (the later denoising steps undo early pushes).
        epsilon: the hinge distance ε of J_safe, metres.
        cost_in_cells: J_safe and the points in TSDF cells rather than metres (NaviDiffusor's cost map
            is an image in pixel units, for which its constants were tuned); False: metres.
        substeps: gradient steps per guided denoising step, each of ``step / substeps`` with the
            gradient taken afresh (10; 1: NaviDiffusor's single step).
        max_shift: the most one guided denoising step moves any normalised coordinate of a sample
            (its substeps together; None: no cap). The normalised range of a displacement is [-1, 1].
    """

    weight: float = 0.003
    step: float = 5.0
    steps: int = 3
    end: str = "last"
    epsilon: float = 0.3
    cost_in_cells: bool = True
    substeps: int = 10
    max_shift: float | None = None

    def __post_init__(self) -> None:
        require_finite_fields(self)
        owner = type(self).__name__
        require(self.weight >= 0, owner, "weight", self.weight, ">= 0")
        require(self.step >= 0, owner, "step", self.step, ">= 0")
        require(self.steps >= 0, owner, "steps", self.steps, ">= 0")
        require(self.end in GUIDANCE_ENDS, owner, "end", self.end, f"one of {GUIDANCE_ENDS}")
        require(self.epsilon > 0, owner, "epsilon", self.epsilon, "> 0 metres")
        require(self.substeps >= 1, owner, "substeps", self.substeps, ">= 1 gradient steps")
        require(self.max_shift is None or self.max_shift > 0, owner, "max_shift", self.max_shift, "None or > 0")


MAX_HORIZON = 1024  # trajectory steps (the paper's 12 are 3 m): a checkpoint's 1e12 would allocate petabytes


@dataclass(frozen=True)
class TWPConfig:
    """The Trajectory Waypoint Predictor.

    Attributes:
        encoder: the panorama encoder.
        horizon: T, displacements per trajectory (12; must divide by 2^(levels - 1)).
        max_candidates: K, seeds per navigation step (at most 5).
        nms_window: direction bins suppressed either side of a pick (5, wrapping round 360°).
        nms_threshold: seeds below this prior probability are dropped.
        diffusion_steps: DDPM steps of training, and of inference unless ``inference_steps`` is set (10).
        sampler: the reverse process at inference: "ddpm" (the paper's; diffusers' ``DDPMScheduler``) or
            "ddim" (diffusers' ``DDIMScheduler`` on the same trained model, no noise at ``ddim_eta`` 0).
        inference_steps: reverse steps at inference (None: ``diffusion_steps``); fewer than the training
            steps needs the "ddim" sampler, which can skip steps.
        ddim_eta: DDIM's η (0: deterministic given the initial noise; 1: as stochastic as DDPM).
        denoiser: "transformer" (the default: 10 steps for 5 seeds in about 15 ms on 2 CPU cores) or
            "unet" (the 1-D temporal U-Net with FiLM of Diffusion Policy; about 4x slower here).
        denoiser_width, denoiser_layers: the transformer's size.
        unet_channels: channels of the 1-D U-Net's levels (3 levels for T = 12).
        location_embedding: size of E_loc(θ, s).
        prior_loss: how the location prior learns the target heatmap: "mse" on its logits, as CWP
            learns its heatmap (the default: after 8 epochs on the embedded benchmark the TWP has mean
            |Δ| 1.03 and d_C 0.74 with it, 2.0 and 0.85 with "cross_entropy" to the normalised
            heatmap), or "cross_entropy". The seeds' probabilities are the softmax over all 1440 cells either way.
        guidance: the TSDF guidance at inference.
        endpoint_weight: λ of the endpoint term added to the denoiser's ε-MSE in training: λ times the
            squared distance (m²) between the s_k-th point of the denoiser's estimate of the clean
            trajectory and its seed's bin point, weighted by ᾱ_t (the estimate is noise at the noisiest
            steps); 0: the paper's ε-MSE alone.
        end_at_seed: at inference, turn and scale each trajectory about the agent so that its s_k-th
            point lands on its seed's bin point (its shape kept; the guided trajectory is moved after
            the guidance).
    """

    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    horizon: int = 12
    max_candidates: int = 5
    nms_window: int = 5
    nms_threshold: float = 0.0
    diffusion_steps: int = 10
    sampler: str = "ddpm"
    inference_steps: int | None = None
    ddim_eta: float = 0.0
    denoiser: str = "transformer"
    denoiser_width: int = 128
    denoiser_layers: int = 3
    unet_channels: tuple[int, ...] = (32, 64, 128)
    location_embedding: int = 64
    prior_loss: str = "mse"
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    endpoint_weight: float = 0.0
    end_at_seed: bool = False

    def __post_init__(self) -> None:
        require_finite_fields(self)
        owner = type(self).__name__
        levels = len(self.unet_channels)
        require(self.endpoint_weight >= 0, owner, "endpoint_weight", self.endpoint_weight, ">= 0")
        require(self.denoiser in DENOISERS, owner, "denoiser", self.denoiser, f"one of {DENOISERS}")
        require(self.prior_loss in PRIOR_LOSSES, owner, "prior_loss", self.prior_loss, f"one of {PRIOR_LOSSES}")
        require(
            self.horizon > 0 and (self.denoiser != "unet" or self.horizon % 2 ** (levels - 1) == 0),
            owner,
            "horizon",
            self.horizon,
            f"a positive multiple of 2^(levels - 1) = {2 ** (levels - 1)} (the U-Net halves it per level)",
        )
        require(self.horizon <= MAX_HORIZON, owner, "horizon", self.horizon, f"at most {MAX_HORIZON} steps")
        require(1 <= self.max_candidates <= 5, owner, "max_candidates", self.max_candidates, "in [1, 5]")
        require(self.diffusion_steps >= 1, owner, "diffusion_steps", self.diffusion_steps, ">= 1")
        require(self.sampler in SAMPLERS, owner, "sampler", self.sampler, f"one of {SAMPLERS}")
        steps = self.reverse_steps
        require(
            1 <= steps <= self.diffusion_steps and (self.sampler == "ddim" or steps == self.diffusion_steps),
            owner,
            "inference_steps",
            self.inference_steps,
            "None or in [1, diffusion_steps] (fewer than diffusion_steps with the 'ddim' sampler only)",
        )
        require(0.0 <= self.ddim_eta <= 1.0, owner, "ddim_eta", self.ddim_eta, "in [0, 1]")
        require(self.guidance.steps <= steps, owner, "guidance.steps", self.guidance.steps, "<= the reverse steps")

    @property
    def reverse_steps(self) -> int:
        """Reverse-process steps at inference."""
        return self.inference_steps if self.inference_steps is not None else self.diffusion_steps


@dataclass(frozen=True)
class CWPConfig:
    """The node-centric waypoint predictor of Hong et al. (CWP): a heatmap over 120 x 12 bins, MSE to
    the target heatmap, box NMS; depth-only (``encoder.rgb = "none"``, ETPNav) or RGB-D (RecBERT /
    SmartWay)."""

    encoder: EncoderConfig = field(default_factory=lambda: EncoderConfig(rgb="none"))
    max_candidates: int = 5
    nms_window: int = 5
    nms_threshold: float = 0.0

    def __post_init__(self) -> None:
        require_finite_fields(self)
        require(1 <= self.max_candidates <= 5, type(self).__name__, "max_candidates", self.max_candidates, "in [1, 5]")
