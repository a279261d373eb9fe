"""The Trajectory Waypoint Predictor (§4.1): panorama encoder -> location prior -> top-K seeds -> a
diffusion policy generating a T-step trajectory per seed -> TSDF guidance -> truncation.

For a seed (θ_k, s_k) the condition is S_k = F_target(the view containing θ_k) ⊕ E_loc(θ_k, s_k). The
denoiser works on min-max normalised displacements (the statistics are buffers, so they travel in the
checkpoint); DDPM through diffusers with squared-cosine betas, ε-prediction and clipped samples (and, as
an inference option, DDIM on the same betas, with fewer steps if asked). At inference the K seeds of every observation are denoised as one batch, the guidance (see
:mod:`trajwp.models.guidance`) runs after the chosen scheduler steps, and each trajectory is truncated
to its seed's step count: the trajectory waypoint is the truncated trajectory's end point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from trajwp.geometry.polar import DIRECTION_BIN_SIZE, DISTANCE_BIN_SIZE, NUM_DIRECTION_BINS, NUM_DISTANCE_BINS
from trajwp.models.denoiser import ConditionalUnet1D, TransformerDenoiser
from trajwp.models.guidance import guidance_steps, tsdf_guidance
from trajwp.models.location_prior import LocationPrior, box_nms
from trajwp.models.panorama import PanoramaEncoder
from trajwp.models.predictor_config import GuidanceConfig, TWPConfig

VIEWS = 12


def view_of_direction(direction_bin: torch.Tensor) -> torch.Tensor:
    """Panorama view whose 30° sector holds each direction bin (view i: bins 10i - 5 .. 10i + 4)."""
    return torch.div(direction_bin + 5, NUM_DIRECTION_BINS // VIEWS, rounding_mode="floor") % VIEWS


class LocationEmbedding(nn.Module):
    """E_loc(θ, s): Fourier features of the direction angle and a learned step embedding, mixed.

    Shapes: direction_bin (M,), steps (M,) in 1..12 -> (M, dim).
    """

    def __init__(self, dim: int, frequencies: int = 4) -> None:
        super().__init__()
        self.frequencies = frequencies
        self.steps = nn.Embedding(NUM_DISTANCE_BINS + 1, dim)
        self.mix = nn.Sequential(nn.Linear(4 * frequencies + dim, dim), nn.GELU(), nn.Linear(dim, dim))

    def forward(self, direction_bin: torch.Tensor, steps: torch.Tensor) -> torch.Tensor:
        angle = direction_bin.float()[:, None] * DIRECTION_BIN_SIZE * torch.arange(1, self.frequencies + 1)[None, :]
        fourier = torch.cat([angle.sin(), angle.cos(), (angle / 2).sin(), (angle / 2).cos()], dim=-1)
        return self.mix(torch.cat([fourier, self.steps(steps.clamp(0, NUM_DISTANCE_BINS))], dim=-1))


def prior_heatmap_loss(logits: torch.Tensor, heatmap: torch.Tensor, kind: str) -> torch.Tensor:
    """The location prior's loss on logits (B, 120, 12) against target heatmaps (B, 120, 12):
    "mse" on the logits (CWP's), or "cross_entropy" of the softmax over all cells to the heatmap
    normalised to a distribution (samples with an empty heatmap left out)."""
    if kind == "mse":
        return F.mse_loss(logits, heatmap)
    target = heatmap.flatten(1)
    mass = target.sum(dim=1, keepdim=True)
    keep = mass[:, 0] > 0
    if not keep.any():
        return logits.sum() * 0
    loss = -(target / mass.clamp_min(1e-9) * F.log_softmax(logits.flatten(1), dim=1)).sum(dim=1)
    return loss[keep].mean()


def seed_points(direction_bin: torch.Tensor, steps: torch.Tensor) -> torch.Tensor:
    """The egocentric points (M, 2) [right, forward] metres of seeds (M,): direction a·3° clockwise at
    s·0.25 m (:func:`trajwp.geometry.polar.polar_bin_centre` of distance bin s − 1)."""
    angle = direction_bin.double() * DIRECTION_BIN_SIZE
    radius = steps.double() * DISTANCE_BIN_SIZE
    return torch.stack([angle.sin(), angle.cos()], dim=-1) * radius[:, None]


def endpoint_error(points: torch.Tensor, direction_bin: torch.Tensor, steps: torch.Tensor) -> torch.Tensor:
    """The squared distance (M,) m² between each trajectory's ``steps``-th point (points (M, T, 2)
    egocentric metres) and its seed's point: the endpoint term of :attr:`TWPConfig.endpoint_weight`."""
    index = steps.long().clamp(1, points.shape[1]) - 1
    ends = points[torch.arange(len(points)), index]
    return ((ends - seed_points(direction_bin, steps).to(points.dtype)) ** 2).sum(dim=-1)


def ending_at_seeds(points: np.ndarray, seeds: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """Trajectories (M, T, 2) turned and scaled about the agent so that point ``steps - 1`` of each lies
    on its seed point (M, 2) (:attr:`TWPConfig.end_at_seed`); one whose end is at the agent is kept."""
    path = points[..., 0] + 1j * points[..., 1]
    ends = path[np.arange(len(path)), np.clip(steps, 1, points.shape[1]) - 1]
    target = seeds[:, 0] + 1j * seeds[:, 1]
    factor = np.where(np.abs(ends) > 1e-6, target / np.where(np.abs(ends) > 1e-6, ends, 1.0), 1.0)
    moved = path * factor[:, None]
    return np.stack([moved.real, moved.imag], axis=-1)


@dataclass(frozen=True)
class TrajectoryCandidate:
    """One of the K candidates of a navigation step (egocentric metres, see ``trajwp.geometry.polar``).

    Attributes:
        points: (s, 2) the truncated trajectory's points (the cumulative displacements).
        waypoint: (2,) its end point, the trajectory waypoint.
        trajectory: (T, 2) the full generated trajectory's points.
        direction_bin, steps: the seed (θ_k as a bin, ŝ_k).
        probability: the seed's prior probability.
    """

    points: np.ndarray
    waypoint: np.ndarray
    trajectory: np.ndarray
    direction_bin: int
    steps: int
    probability: float


def make_scheduler(steps: int, sampler: str = "ddpm"):
    """diffusers' DDPM (training, and the paper's sampler) or DDIM (the same betas, for sampling) with the
    Diffusion Policy settings (never linear betas at 10 steps)."""
    from diffusers import DDIMScheduler, DDPMScheduler

    settings = {
        "num_train_timesteps": steps,
        "beta_schedule": "squaredcos_cap_v2",
        "clip_sample": True,
        "prediction_type": "epsilon",
    }
    return DDIMScheduler(**settings) if sampler == "ddim" else DDPMScheduler(**settings)


class TWP(nn.Module):
    """The Trajectory Waypoint Predictor. Inputs: rgb (B, 12, S, S, 3) uint8, depth (B, 12, S, S) m."""

    def __init__(self, config: TWPConfig | None = None) -> None:
        super().__init__()
        self.config = cfg = config or TWPConfig()
        h = cfg.encoder.hidden
        self.encoder = PanoramaEncoder(cfg.encoder, VIEWS)
        self.prior = LocationPrior(h, VIEWS)
        self.location = LocationEmbedding(cfg.location_embedding)
        cond = h + cfg.location_embedding
        if cfg.denoiser == "unet":
            self.denoiser: nn.Module = ConditionalUnet1D(cond, cfg.unet_channels)
        else:
            self.denoiser = TransformerDenoiser(cond, cfg.horizon, cfg.denoiser_width, cfg.denoiser_layers)
        # Min-max statistics of the training displacements, (2,) metres: set by ``fit_normaliser``.
        self.register_buffer("delta_min", torch.full((2,), -0.25))
        self.register_buffer("delta_max", torch.full((2,), 0.25))
        self.scheduler = make_scheduler(cfg.diffusion_steps)
        self.sampler = self.scheduler if cfg.sampler == "ddpm" else make_scheduler(cfg.diffusion_steps, cfg.sampler)

    # -- normalisation ------------------------------------------------------------------------

    def fit_normaliser(self, displacements: np.ndarray) -> None:
        """Set the min-max statistics from training displacements (N, T, 2) metres."""
        flat = torch.as_tensor(np.asarray(displacements, dtype=np.float32).reshape(-1, 2))
        self.delta_min.copy_(flat.min(dim=0).values)
        self.delta_max.copy_(torch.maximum(flat.max(dim=0).values, self.delta_min + 1e-3))

    def normalise(self, deltas: torch.Tensor) -> torch.Tensor:
        return 2.0 * (deltas - self.delta_min) / (self.delta_max - self.delta_min) - 1.0

    def unnormalise(self, x: torch.Tensor) -> torch.Tensor:
        return (x + 1.0) / 2.0 * (self.delta_max - self.delta_min) + self.delta_min

    # -- training -------------------------------------------------------------------------------

    def condition(
        self, f_env: torch.Tensor, batch_index: torch.Tensor, direction_bin: torch.Tensor, steps: torch.Tensor
    ) -> torch.Tensor:
        """S_k (M, H + L) for seeds of observations ``batch_index`` (M,)."""
        target = f_env[batch_index, view_of_direction(direction_bin)]
        return torch.cat([target, self.location(direction_bin, steps)], dim=-1)

    def losses(
        self, batch: dict[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> dict[str, torch.Tensor]:
        """The prior's loss to the target heatmap (see ``TWPConfig.prior_loss``) and the denoiser's ε-MSE
        on the adjusted ground-truth trajectories (collided rollouts and padding left out)."""
        f_env = self.encoder(batch["rgb"], batch["depth"])
        prior_loss = self.prior_loss(f_env, batch)
        diffusion_loss = self.diffusion_loss(f_env, batch, generator)
        return {"prior": prior_loss, "diffusion": diffusion_loss, "loss": prior_loss + diffusion_loss}

    def prior_loss(self, f_env: torch.Tensor, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """The location prior's loss on F_env (B, 12, H) against ``batch["heatmap"]`` (B, 120, 12)."""
        return prior_heatmap_loss(self.prior(f_env), batch["heatmap"], self.config.prior_loss)

    def diffusion_loss(
        self, f_env: torch.Tensor, batch: dict[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """The denoiser's ε-MSE on the adjusted ground-truth trajectories of a batch (collided rollouts
        and padding left out), conditioned on F_env (B, 12, H): from the encoder, or cached (stage 2).
        A batch without one such trajectory gives 0 (not the NaN of an empty mean), with no gradient."""
        valid = batch["waypoint_mask"] & (batch["filled"] > 0)
        if not bool(valid.any()):
            return f_env.sum() * 0.0
        batch_index = torch.nonzero(valid, as_tuple=True)[0]
        x0 = self.normalise(batch["adjusted"][valid].float())
        cond = self.condition(f_env, batch_index, batch["direction_bin"][valid].long(), batch["steps"][valid].long())
        noise = torch.randn(x0.shape, generator=generator)
        t = torch.randint(0, self.config.diffusion_steps, (len(x0),), generator=generator)
        noisy = self.scheduler.add_noise(x0, noise, t)
        predicted = self.denoiser(noisy, t, cond)
        loss = F.mse_loss(predicted, noise)
        if self.config.endpoint_weight > 0:
            alpha = self.scheduler.alphas_cumprod.to(noisy.dtype)[t][:, None, None]
            clean = ((noisy - (1 - alpha).sqrt() * predicted) / alpha.sqrt()).clamp(-1, 1)  # as the sampler clips
            points = torch.cumsum(self.unnormalise(clean), dim=1)
            bins, steps = batch["direction_bin"][valid].long(), batch["steps"][valid].long()
            # weighted by ᾱ_t: the estimate of the clean trajectory is noise at the noisiest steps
            error = alpha[:, 0, 0] * endpoint_error(points, bins, steps)
            loss = loss + self.config.endpoint_weight * error.mean()
        return loss

    # -- inference ------------------------------------------------------------------------------

    @torch.no_grad()
    def location_prior(self, rgb: torch.Tensor | None, depth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """F_env (B, 12, H) and the prior's probabilities (B, 120, 12)."""
        f_env = self.encoder(rgb, depth)
        return f_env, self.prior_probabilities(f_env)

    def prior_probabilities(self, f_env: torch.Tensor) -> torch.Tensor:
        """The prior's probabilities (B, 120, 12): one softmax over all cells of its logits."""
        logits = self.prior(f_env)
        return logits.flatten(1).softmax(dim=1).view_as(logits)

    def predict(
        self,
        rgb: torch.Tensor | None,
        depth: torch.Tensor,
        tsdf: torch.Tensor | None = None,
        tsdf_size: float = 6.4,
        guidance: bool = True,
        generator: torch.Generator | None = None,
    ) -> list[list[TrajectoryCandidate]]:
        """The K candidates of every observation of a batch.

        Args:
            rgb, depth: the panoramas (see the class docstring).
            tsdf: (B, H, W) local TSDFs in metres (needed for guidance).
            tsdf_size: the TSDF maps' side in metres.
            guidance: apply the TSDF guidance (when ``tsdf`` is given and the config has guided steps).
            generator: the noise's random generator.
        """
        with torch.no_grad():
            f_env = self.encoder(rgb, depth)
        return self.candidates(f_env, tsdf, tsdf_size, guidance, generator)

    def candidates(
        self,
        f_env: torch.Tensor,
        tsdf: torch.Tensor | None = None,
        tsdf_size: float = 6.4,
        guidance: bool = True,
        generator: torch.Generator | None = None,
        guidance_config: GuidanceConfig | None = None,
    ) -> list[list[TrajectoryCandidate]]:
        """The TWP head on F_env (B, 12, H): prior, NMS seeds, guided denoising of all seeds as one
        batch, truncation.

        Args:
            guidance_config: this call's guidance settings (which steps, how strong); None: the
                config's. The model is never changed, so one TWP serves callers with other settings.
        """
        cfg = self.config
        guiding = cfg.guidance if guidance_config is None else guidance_config
        with torch.no_grad():
            probabilities = self.prior_probabilities(f_env)
        seeds = [box_nms(p, cfg.max_candidates, cfg.nms_window, cfg.nms_threshold) for p in probabilities]
        owner = torch.tensor([b for b, s in enumerate(seeds) for _ in s], dtype=torch.long)
        if len(owner) == 0:
            return [[] for _ in seeds]
        bins = torch.tensor([k.direction_bin for s in seeds for k in s], dtype=torch.long)
        steps = torch.tensor([k.steps for s in seeds for k in s], dtype=torch.long)
        with torch.no_grad():
            cond = self.condition(f_env, owner, bins, steps)
        guided = guidance_steps(guiding, cfg.reverse_steps) if guidance and tsdf is not None else set()
        maps = tsdf[owner] if tsdf is not None else None
        x = self.sample(cond, guided, maps, tsdf_size, generator, guidance_config=guiding)
        with torch.no_grad():
            points = torch.cumsum(self.unnormalise(x), dim=1).numpy().astype(np.float64)
        if cfg.end_at_seed:
            points = ending_at_seeds(points, seed_points(bins, steps).numpy(), steps.numpy())
        out: list[list[TrajectoryCandidate]] = [[] for _ in seeds]
        flat = [k for s in seeds for k in s]
        for m, (b, seed) in enumerate(zip(owner.tolist(), flat, strict=True)):
            s = min(seed.steps, cfg.horizon)
            out[b].append(
                TrajectoryCandidate(
                    points=points[m, :s],
                    waypoint=points[m, s - 1],
                    trajectory=points[m],
                    direction_bin=seed.direction_bin,
                    steps=s,
                    probability=seed.score,
                )
            )
        return out

    def sample(
        self,
        cond: torch.Tensor,
        guided: set[int],
        tsdf: torch.Tensor | None,
        tsdf_size: float,
        generator: torch.Generator | None = None,
        initial: torch.Tensor | None = None,
        guidance_config: GuidanceConfig | None = None,
    ) -> torch.Tensor:
        """The reverse process for M conditions at once: normalised trajectories (M, T, 2), with the
        configured sampler and steps (``guided``: indices into them).

        Args:
            initial: x_T (M, T, 2); drawn from ``generator`` when not given.
            guidance_config: the guidance's settings (None: the config's).
        """
        cfg = self.config
        guiding = cfg.guidance if guidance_config is None else guidance_config
        scheduler = self.sampler
        scheduler.set_timesteps(cfg.reverse_steps)
        x = initial.clone() if initial is not None else torch.randn((len(cond), cfg.horizon, 2), generator=generator)
        options = {"eta": cfg.ddim_eta} if cfg.sampler == "ddim" else {}
        for i, t in enumerate(scheduler.timesteps):
            with torch.no_grad():
                eps = self.denoiser(x, t, cond)
                x = scheduler.step(eps, t, x, generator=generator, **options).prev_sample
            if i in guided and tsdf is not None:
                x = tsdf_guidance(x, self.unnormalise, tsdf, tsdf_size, guiding)
        return x
