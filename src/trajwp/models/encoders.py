"""Per-view image encoders: RGB (``cnn``, ``dinov3``, ``resnet50``, ``clip``) and depth (``cnn``, ``ddppo``).

Every encoder maps a batch of views to one feature vector per view, ``(N, feature_dim)``, and its
``forward_spatial`` also gives the spatial feature map it pooled, ``(N, map_channels, h, w)`` (what the
navigator's metric map projects through the depth). The
pretrained ones are loaded from a local folder the user gives (nothing downloads), frozen, and followed
by a trained linear projection; the images are normalised here, with ImageNet statistics (CLIP's for
CLIP), so that no
torchvision is needed. ``cnn`` is a small network trained from scratch, the embedded default.

The DD-PPO depth encoder is habitat-lab's GroupNorm ResNet-50 (base planes 32, 16 groups) with VLN-CE's
3 x 3 compression to 128 x 4 x 4, in the key layout of ``gibson-2plus-resnet50.pth``
(``actor_critic.net.visual_encoder.{backbone,compression}.*``); depth is metres clipped to [0, 10] / 10,
2x average-pooled first as VLN-CE does for its 256 x 256 input.
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from trajwp.errors import TrajwpError
from trajwp.models.weights import require_finite

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
CLIP_STD = (0.26862954, 0.26130258, 0.27577711)
PRETRAINED_MODEL_TYPES = {  # kind -> the transformers model types its folder may hold
    "dinov3": ("dinov3_vit",),
    "resnet50": ("resnet",),
    "clip": ("clip", "clip_vision_model"),
}
PRETRAINED_RGB_KINDS = tuple(PRETRAINED_MODEL_TYPES)
DDPPO_PREFIX = "actor_critic.net.visual_encoder."


class SmallCNN(nn.Module):
    """Four stride-2 convolutions with GroupNorm, global average pooling and a linear layer.

    Input (N, C, S, S) already scaled to about [-1, 1]; output (N, feature_dim).
    """

    def __init__(self, in_channels: int, feature_dim: int, width: int = 32) -> None:
        super().__init__()
        channels = [in_channels, width, 2 * width, 4 * width, 4 * width]
        layers: list[nn.Module] = []
        for i in range(4):
            kernel = 5 if i == 0 else 3
            layers += [
                nn.Conv2d(channels[i], channels[i + 1], kernel, stride=2, padding=kernel // 2),
                nn.GroupNorm(8, channels[i + 1]),
                nn.ReLU(inplace=True),
            ]
        self.body = nn.Sequential(*layers)
        self.head = nn.Linear(channels[-1], feature_dim)
        self.map_channels = channels[-1]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.forward_spatial(x)[0]

    def forward_spatial(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The feature vectors (N, feature_dim) and the spatial feature map (N, 4·width, S/16, S/16)."""
        feature_map = self.body(x)
        return self.head(feature_map.mean(dim=(2, 3))), feature_map


def area_resize(x: torch.Tensor, size: int) -> torch.Tensor:
    """(N, C, S, S) -> (N, C, size, size) by area averaging (unchanged at the same side): how every
    encoder here brings views to its input size, and how the training cache stores them."""
    return x if x.shape[-1] == size else F.interpolate(x, size=(size, size), mode="area")


class CNNRGBEncoder(nn.Module):
    """RGB views (N, S, S, 3) uint8 -> (N, feature_dim), resized to ``image_size`` first."""

    def __init__(self, feature_dim: int, image_size: int) -> None:
        super().__init__()
        self.image_size = image_size
        self.cnn = SmallCNN(3, feature_dim)

        self.map_channels = self.cnn.map_channels

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        return self.forward_spatial(rgb)[0]

    def forward_spatial(self, rgb: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(N, feature_dim) and the spatial map (N, C, h, w) (see :meth:`SmallCNN.forward_spatial`)."""
        x = rgb.permute(0, 3, 1, 2).float() / 127.5 - 1.0
        return self.cnn.forward_spatial(area_resize(x, self.image_size))


class CNNDepthEncoder(nn.Module):
    """Depth views (N, S, S) metres -> (N, feature_dim), clipped to [0, 10] m and scaled to [-1, 1]."""

    def __init__(self, feature_dim: int, image_size: int) -> None:
        super().__init__()
        self.image_size = image_size
        self.cnn = SmallCNN(1, feature_dim)

        self.map_channels = self.cnn.map_channels

    def forward(self, depth: torch.Tensor) -> torch.Tensor:
        return self.forward_spatial(depth)[0]

    def forward_spatial(self, depth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(N, feature_dim) and the spatial map (N, C, h, w)."""
        x = depth.clamp(0, 10).unsqueeze(1) / 5.0 - 1.0
        return self.cnn.forward_spatial(area_resize(x, self.image_size))


class PretrainedRGBEncoder(nn.Module):
    """A frozen transformers image model (``DINOv3ViTModel``, ``ResNetModel`` or CLIP's vision tower,
    from a saved ``CLIPModel`` or ``CLIPVisionModel``) from a local folder, then a trained projection.
    RGB (N, S, S, 3) uint8 -> (N, feature_dim).

    Args:
        kind: "dinov3", "resnet50" or "clip".
        weights: the folder ``save_pretrained`` wrote (config.json + weights).
        feature_dim: output size.
        image_size: the side the images are resized to (224 for the released models).
    """

    def __init__(self, kind: str, weights: str | Path, feature_dim: int, image_size: int) -> None:
        super().__init__()
        from transformers import AutoConfig, AutoModel

        path = Path(weights)
        if not (path / "config.json").is_file():
            raise TrajwpError(f"{kind} weights: {path} holds no config.json (give the folder of a saved model)")
        try:
            config = AutoConfig.from_pretrained(path, local_files_only=True)
        except (OSError, ValueError) as exc:
            raise TrajwpError(f"{kind} weights: {path}/config.json is not a transformers config ({exc})") from exc
        expected = PRETRAINED_MODEL_TYPES[kind]
        if config.model_type not in expected:
            raise TrajwpError(f"{kind} weights: {path} is a {config.model_type!r} model, expected {expected[0]!r}")
        try:
            if kind == "clip":  # the vision tower alone, from a whole CLIP model's folder or its own
                from transformers import CLIPVisionModel

                self.backbone = CLIPVisionModel.from_pretrained(path, local_files_only=True).eval()
            else:
                self.backbone = AutoModel.from_pretrained(path, local_files_only=True).eval()
        except (OSError, ValueError) as exc:
            raise TrajwpError(f"{kind} weights: cannot load the model in {path} ({exc})") from exc
        require_finite(self.backbone.state_dict(), f"{kind} weights {path}")
        self.backbone.requires_grad_(False)
        vision = getattr(config, "vision_config", config)
        width = vision.hidden_sizes[-1] if kind == "resnet50" else vision.hidden_size
        self.kind = kind
        self.map_channels = width
        # A ViT's sequence: the CLS token (DINOv3's register tokens after it), then the patches.
        self.prefix_tokens = 0 if kind == "resnet50" else 1 + int(getattr(vision, "num_register_tokens", 0))
        self.project = nn.Linear(width, feature_dim)
        # CLIP's position embeddings fix its input side (its config's); the others take image_size
        self.image_size = int(getattr(vision, "image_size", image_size)) if kind == "clip" else image_size
        mean, std = (CLIP_MEAN, CLIP_STD) if kind == "clip" else (IMAGENET_MEAN, IMAGENET_STD)
        self.register_buffer("mean", torch.tensor(mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(std).view(1, 3, 1, 1), persistent=False)

    def train(self, mode: bool = True) -> PretrainedRGBEncoder:
        super().train(mode)
        self.backbone.eval()  # frozen: never in training mode
        return self

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        return self.forward_spatial(rgb)[0]

    def forward_spatial(self, rgb: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(N, feature_dim) and the spatial map (N, C, h, w): a ViT's (DINOv3's, CLIP's) patch tokens
        laid out on the patch grid, or the ResNet's last feature map."""
        x = (rgb.permute(0, 3, 1, 2).float() / 255.0 - self.mean) / self.std
        with torch.no_grad():
            output = self.backbone(pixel_values=area_resize(x, self.image_size))
        if self.kind != "resnet50":
            patches = output.last_hidden_state[:, self.prefix_tokens :]
            side = int(round(patches.shape[1] ** 0.5))
            feature_map = patches.transpose(1, 2).reshape(len(x), -1, side, side)
        else:
            feature_map = output.last_hidden_state
        return self.project(output.pooler_output.flatten(1)), feature_map


class _Bottleneck(nn.Module):
    """habitat-lab's GroupNorm bottleneck (``convs`` Sequential; stride on the 3 x 3 conv)."""

    expansion = 4

    def __init__(self, inplanes: int, planes: int, groups: int, stride: int, downsample: nn.Module | None) -> None:
        super().__init__()
        self.convs = nn.Sequential(
            nn.Conv2d(inplanes, planes, 1, bias=False),
            nn.GroupNorm(groups, planes),
            nn.ReLU(True),
            nn.Conv2d(planes, planes, 3, stride=stride, padding=1, bias=False),
            nn.GroupNorm(groups, planes),
            nn.ReLU(True),
            nn.Conv2d(planes, planes * self.expansion, 1, bias=False),
            nn.GroupNorm(groups, planes * self.expansion),
        )
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        return F.relu(self.convs(x) + identity)


class DDPPOResNet50(nn.Module):
    """The DD-PPO depth backbone + compression: (N, 1, 128, 128) -> (N, 128, 4, 4)."""

    def __init__(self, base_planes: int = 32, groups: int = 16, layers: tuple[int, ...] = (3, 4, 6, 3)) -> None:
        super().__init__()
        backbone = nn.Module()
        backbone.conv1 = nn.Sequential(
            nn.Conv2d(1, base_planes, 7, stride=2, padding=3, bias=False),
            nn.GroupNorm(groups, base_planes),
            nn.ReLU(True),
        )
        backbone.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        inplanes = base_planes
        for i, blocks in enumerate(layers):
            planes, stride = base_planes * 2**i, 1 if i == 0 else 2
            downsample = None
            if stride != 1 or inplanes != planes * _Bottleneck.expansion:
                downsample = nn.Sequential(
                    nn.Conv2d(inplanes, planes * _Bottleneck.expansion, 1, stride=stride, bias=False),
                    nn.GroupNorm(groups, planes * _Bottleneck.expansion),
                )
            stage = [_Bottleneck(inplanes, planes, groups, stride, downsample)]
            inplanes = planes * _Bottleneck.expansion
            stage += [_Bottleneck(inplanes, planes, groups, 1, None) for _ in range(blocks - 1)]
            setattr(backbone, f"layer{i + 1}", nn.Sequential(*stage))
        self.backbone = backbone
        self.compression = nn.Sequential(
            nn.Conv2d(inplanes, 128, 3, padding=1, bias=False), nn.GroupNorm(1, 128), nn.ReLU(True)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b = self.backbone
        x = b.maxpool(b.conv1(x))
        x = b.layer4(b.layer3(b.layer2(b.layer1(x))))
        return self.compression(x)


def load_ddppo_state_dict(model: DDPPOResNet50, state: dict[str, torch.Tensor], source: str) -> None:
    """Load a DD-PPO checkpoint's ``state_dict`` (prefixed keys, as in ``gibson-2plus-resnet50.pth``)
    strictly into ``model``; the other actor-critic keys are ignored.

    Raises:
        TrajwpError: missing or unexpected encoder keys, or a tensor of the wrong shape (named).
    """
    encoder = {k[len(DDPPO_PREFIX) :]: v for k, v in state.items() if k.startswith(DDPPO_PREFIX)}
    encoder = {k: v for k, v in encoder.items() if k.startswith(("backbone.", "compression."))}
    own = model.state_dict()
    missing, unexpected = sorted(set(own) - set(encoder)), sorted(set(encoder) - set(own))
    if missing or unexpected:
        raise TrajwpError(
            f"{source}: not a DD-PPO ResNet-50 depth encoder (missing {missing[:3]}, unexpected {unexpected[:3]})"
        )
    for key, value in encoder.items():
        if tuple(value.shape) != tuple(own[key].shape):
            raise TrajwpError(
                f"{source}: tensor {DDPPO_PREFIX}{key} has shape {tuple(value.shape)}, expected {tuple(own[key].shape)}"
            )
    require_finite(encoder, source)
    model.load_state_dict(encoder, strict=True)


class DDPPODepthEncoder(nn.Module):
    """Depth views (N, S, S) metres -> (N, feature_dim) through the frozen DD-PPO ResNet-50.

    Args:
        feature_dim: output size.
        weights: ``gibson-2plus-resnet50.pth`` (a torch checkpoint with ``state_dict``), or None for a
            randomly initialised (and then trainable) encoder.
    """

    def __init__(self, feature_dim: int, weights: str | Path | None = None) -> None:
        super().__init__()
        self.net = DDPPOResNet50()
        if weights is not None:
            path = Path(weights)
            try:
                checkpoint = torch.load(path, map_location="cpu", weights_only=False)
            except Exception as exc:  # torch.load raises OS, pickle, zip and value errors for a bad file
                raise TrajwpError(
                    f"ddppo weights: cannot read {path} as a torch checkpoint ({type(exc).__name__}); give the "
                    "DD-PPO gibson-2plus-resnet50.pth file"
                ) from exc
            if not isinstance(checkpoint, dict):
                raise TrajwpError(f"ddppo weights: {path} holds a {type(checkpoint).__name__}, not a state dict")
            load_ddppo_state_dict(self.net, checkpoint.get("state_dict", checkpoint), str(path))
            self.net.requires_grad_(False)
        self.frozen = weights is not None
        self.project = nn.Linear(128 * 4 * 4, feature_dim)

    map_channels = 128

    def forward(self, depth: torch.Tensor) -> torch.Tensor:
        return self.forward_spatial(depth)[0]

    def forward_spatial(self, depth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(N, feature_dim) and the compressed map (N, 128, 4, 4)."""
        x = (depth.clamp(0, 10) / 10.0).unsqueeze(1)
        x = F.avg_pool2d(area_resize(x, 256), 2)
        with torch.set_grad_enabled(not self.frozen and torch.is_grad_enabled()):
            features = self.net(x)
        return self.project(features.flatten(1)), features


def build_rgb_encoder(kind: str, feature_dim: int, image_size: int, weights: str | None) -> nn.Module | None:
    """The RGB encoder of a config ("none" -> None)."""
    if kind == "none":
        return None
    if kind == "cnn":
        return CNNRGBEncoder(feature_dim, image_size)
    if weights is None:
        raise TrajwpError(f"rgb_encoder {kind!r} needs rgb_weights: the local folder of the saved model")
    return PretrainedRGBEncoder(kind, weights, feature_dim, 224 if image_size < 224 else image_size)


def build_depth_encoder(kind: str, feature_dim: int, image_size: int, weights: str | None) -> nn.Module:
    """The depth encoder of a config."""
    if kind == "cnn":
        return CNNDepthEncoder(feature_dim, image_size)
    return DDPPODepthEncoder(feature_dim, weights)
