"""The observation encoder of Diffusion Policy's hybrid image policy (``DiffusionTransformerHybridImagePolicy``),
at evaluation time, in its state-dict layout key for key, so its workspace checkpoints load unchanged.

Diffusion Policy builds it from robomimic 0.2.0's ``ObservationEncoder``: per image key a ``VisualCore`` (a
ResNet-18 trunk, torchvision's layers up to ``layer4``, with every BatchNorm replaced by
``GroupNorm(C // 16, C)``; a ``SpatialSoftmax`` of 32 keypoints; flatten; ``Linear(64, 64)``) on the image's
centre crop (its eval-time crop, ``eval_fixed_crop``), each feature through a ReLU; the low-dim keys as they
are; all concatenated in the order of the checkpoint's ``shape_meta.obs``. Images enter in [-1, 1] (the
policy's normalizer maps the [0, 1] CHW frames there), low-dim keys normalized. A ``VisualCore`` holds its
trunk and pool twice (as ``backbone``/``pool`` and inside ``nets``), so its tensors appear under both names in
the state dict, as in Diffusion Policy's checkpoints.

The trunk is written here, not taken from torchvision: no torchvision wheel loads beside this project's CPU
torch (the registry's builds link CUDA's libraries), and the trunk is 40 lines of standard layers.

Example:
    >>> encoder = ObsEncoder({"image": (3, 96, 96), "agent_pos": (2,)}, crop_shape=(84, 84)).eval()
    >>> obs = {"image": torch.rand(5, 3, 96, 96) * 2 - 1, "agent_pos": torch.rand(5, 2)}
    >>> encoder(obs).shape, encoder.output_dim
    (torch.Size([5, 66]), 66)
    >>> [k for k in encoder.state_dict() if k.endswith("nets.0.weight")]  # the trunk's first conv, held twice
    ['obs_nets.image.backbone.nets.0.weight', 'obs_nets.image.nets.0.nets.0.weight']
"""

from __future__ import annotations

import torch
from torch import nn


def _norm(channels: int) -> nn.GroupNorm:
    return nn.GroupNorm(channels // 16, channels)


class BasicBlock(nn.Module):
    """torchvision's ResNet basic block (attribute names kept), GroupNorm for BatchNorm."""

    def __init__(self, in_channels: int, channels: int, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, channels, 3, stride, 1, bias=False)
        self.bn1 = _norm(channels)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(channels, channels, 3, 1, 1, bias=False)
        self.bn2 = _norm(channels)
        self.downsample = None
        if stride != 1 or in_channels != channels:
            self.downsample = nn.Sequential(nn.Conv2d(in_channels, channels, 1, stride, bias=False), _norm(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        return self.relu(self.bn2(self.conv2(out)) + identity)


class ResNet18Conv(nn.Module):
    """ResNet-18 up to ``layer4`` (no pooling, no classifier): ``nets`` = conv1, bn1, relu, maxpool, layer1-4."""

    def __init__(self, in_channels: int = 3):
        super().__init__()
        layers, width = [], 64
        for i, channels in enumerate((64, 128, 256, 512)):
            stride = 1 if i == 0 else 2
            layers.append(nn.Sequential(BasicBlock(width, channels, stride), BasicBlock(channels, channels)))
            width = channels
        self.nets = nn.Sequential(nn.Conv2d(in_channels, 64, 7, 2, 3, bias=False), _norm(64), nn.ReLU(inplace=True),
                                  nn.MaxPool2d(3, 2, 1), *layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.nets(x)


def _trunk_size(n: int) -> int:
    """A side of the trunk's output map for an input side ``n`` (conv1 and maxpool halve it, layers 2-4 too)."""
    for _ in range(5):
        n = (n - 1) // 2 + 1
    return n


class SpatialSoftmax(nn.Module):
    """robomimic's spatial softmax at eval: a 1x1 conv to ``num_kp`` maps, a softmax over each map's positions,
    and each keypoint the expected (x, y) on a [-1, 1] grid, keypoint after keypoint."""

    def __init__(self, in_channels: int, height: int, width: int, num_kp: int = 32, temperature: float = 1.0):
        super().__init__()
        self.nets = nn.Conv2d(in_channels, num_kp, kernel_size=1)
        pos_y, pos_x = torch.meshgrid(torch.linspace(-1, 1, height), torch.linspace(-1, 1, width), indexing="ij")
        self.register_buffer("temperature", torch.tensor([temperature]))
        self.register_buffer("pos_x", pos_x.reshape(1, -1).clone())
        self.register_buffer("pos_y", pos_y.reshape(1, -1).clone())
        self.num_kp = num_kp

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        maps = self.nets(x)
        attention = torch.softmax(maps.flatten(2).flatten(0, 1) / self.temperature, dim=-1)
        keypoints = torch.cat([(self.pos_x * attention).sum(1, keepdim=True), (self.pos_y * attention).sum(1, keepdim=True)], 1)
        return keypoints.view(-1, self.num_kp, 2)


class VisualCore(nn.Module):
    """Trunk, spatial softmax, flatten, linear to ``feature_dim`` (trunk and pool held twice, as robomimic does)."""

    def __init__(self, in_channels: int, crop_shape: tuple[int, int], feature_dim: int = 64, num_kp: int = 32):
        super().__init__()
        self.backbone = ResNet18Conv(in_channels)
        self.pool = SpatialSoftmax(512, _trunk_size(crop_shape[0]), _trunk_size(crop_shape[1]), num_kp)
        self.nets = nn.Sequential(self.backbone, self.pool, nn.Flatten(1), nn.Linear(2 * num_kp, feature_dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.nets(x)


def centre_crop(x: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """The crop Diffusion Policy's crop randomizer takes at eval (torchvision's ``center_crop`` offsets)."""
    top, left = int(round((x.shape[-2] - height) / 2.0)), int(round((x.shape[-1] - width) / 2.0))
    return x[..., top:top + height, left:left + width]


def encoder_output_dim(shape_meta: dict[str, tuple[int, ...]], feature_dim: int = 64) -> int:
    """The feature size of :class:`ObsEncoder` on ``shape_meta`` (``feature_dim`` per image, a low-dim key's own)."""
    return sum(feature_dim if len(shape) == 3 else shape[0] for shape in shape_meta.values())


# the eval-time crop of Diffusion Policy's image configs, by image side (Push-T 96 -> 84, robomimic 84 -> 76)
DEFAULT_CROPS = {96: 84, 84: 76}


def hybrid_fields(obs_shapes: dict | None, obs_dim: int, crop: int | None = None) -> dict:
    """The ``PolicyConfig`` fields of an observation: a flat vector of ``obs_dim`` (``obs_shapes`` None), or a
    task's image and low-dim keys for the hybrid policy, square centre crop ``crop`` (default Diffusion Policy's)."""
    if obs_shapes is None:
        return {"obs_dim": obs_dim}
    side = next(shape[1] for shape in obs_shapes.values() if len(shape) == 3)
    crop = crop or DEFAULT_CROPS.get(side)
    return {"obs_dim": encoder_output_dim(obs_shapes), "obs_shapes": obs_shapes,
            "crop_shape": None if crop is None else (crop, crop)}


class ObsEncoder(nn.Module):
    """``shape_meta``: the observation keys in the checkpoint's order, ``(C, H, W)`` for an image, ``(D,)`` for a
    low-dim key. Maps a dict of normalized ``(N, *shape)`` tensors to ``(N, output_dim)`` features."""

    def __init__(self, shape_meta: dict[str, tuple[int, ...]], crop_shape: tuple[int, int] | None = (76, 76),
                 feature_dim: int = 64, num_kp: int = 32):
        super().__init__()
        self.shape_meta = {key: tuple(shape) for key, shape in shape_meta.items()}
        self.crop_shape = None if crop_shape is None else tuple(crop_shape)
        images = [key for key, shape in self.shape_meta.items() if len(shape) == 3]
        self.obs_nets = nn.ModuleDict({key: VisualCore(self.shape_meta[key][0], self.crop_shape or self.shape_meta[key][1:],
                                                       feature_dim, num_kp) for key in images})
        self.output_dim = encoder_output_dim(self.shape_meta, feature_dim)

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        features = []
        for key in self.shape_meta:
            x = obs[key]
            if key in self.obs_nets:
                if self.crop_shape is not None:
                    x = centre_crop(x, *self.crop_shape)
                x = torch.relu(self.obs_nets[key](x))
            features.append(x.flatten(1))
        return torch.cat(features, dim=-1)
