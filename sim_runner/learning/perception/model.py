"""The network perception pretraining trains, and the augmentations of its input.

PerceptionNet is the project's ResNet-18 trunk (torchvision's parameter names, so the trained
trunk loads into the Q-network) with a 1x1 conv per output cell naming the furniture kinds
(multi-label logits) and, optionally, a 1x1 conv for the cell's log depth.

The colour augmentation is one 3x3 matrix per image in YIQ space: the hue is rotated (by up
to 180 degrees: any hue), the saturation and the brightness scaled, then the contrast. The
furniture kinds have colour families of their own (red beds, violet couches), so without it a
trunk could name kinds by colour alone; with any hue it has to use shape, size and context.
A horizontal flip flips the labels' grid with the image.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from service.model.qnetwork import IMAGENET_MEAN, IMAGENET_STD
from service.model.resnet import TRUNK_CHANNELS, ResNet18Trunk

# RGB -> YIQ (NTSC): Y is luminance, (I, Q) the chroma plane, whose angle is the hue.
_YIQ = torch.tensor(
    [[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]], dtype=torch.float32
)
_RGB = torch.linalg.inv(_YIQ)


class PerceptionNet(nn.Module):
    """ResNet-18 trunk + per-cell heads.

    forward: x (B, 3, S, S) ImageNet-normalised -> (kind logits (B, K, gh, gw), log depth
    (B, gh, gw) or None without the depth head).
    """

    def __init__(self, n_kinds: int, depth_head: bool = True) -> None:
        super().__init__()
        self.trunk = ResNet18Trunk()
        self.kinds = nn.Conv2d(TRUNK_CHANNELS, n_kinds, kernel_size=1)
        self.depth = nn.Conv2d(TRUNK_CHANNELS, 1, kernel_size=1) if depth_head else None

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        f = self.trunk(x)  # (B, 512, gh, gw)
        depth = None if self.depth is None else self.depth(f)[:, 0]
        return self.kinds(f), depth


@dataclass(frozen=True)
class Jitter:
    """Augmentation strengths. hue_deg: the hue turns by uniform(-hue_deg, hue_deg);
    saturation, brightness, contrast: each scales by uniform(1 - s, 1 + s); flip: the share
    of images mirrored left-right (labels with them)."""

    hue_deg: float = 180.0
    saturation: float = 0.8
    brightness: float = 0.3
    contrast: float = 0.3
    flip: float = 0.5

    @classmethod
    def none(cls) -> Jitter:
        return cls(0.0, 0.0, 0.0, 0.0, 0.0)


def _uniform(n: int, spread: float, g: torch.Generator) -> torch.Tensor:
    return 1.0 + spread * (2.0 * torch.rand(n, generator=g) - 1.0)


def colour_matrices(n: int, jitter: Jitter, g: torch.Generator) -> torch.Tensor:
    """(n, 3, 3) RGB -> RGB matrices: hue rotation, saturation and brightness, in YIQ."""
    theta = torch.deg2rad(jitter.hue_deg * (2.0 * torch.rand(n, generator=g) - 1.0))
    sat = _uniform(n, jitter.saturation, g).clamp(min=0.0)
    bright = _uniform(n, jitter.brightness, g).clamp(min=0.0)
    m = torch.zeros(n, 3, 3)
    m[:, 0, 0] = bright
    cos, sin = torch.cos(theta) * sat * bright, torch.sin(theta) * sat * bright
    m[:, 1, 1], m[:, 1, 2], m[:, 2, 1], m[:, 2, 2] = cos, -sin, sin, cos
    return _RGB @ m @ _YIQ


def augment(
    rgb: torch.Tensor,
    labels: torch.Tensor,
    depth: torch.Tensor,
    jitter: Jitter,
    g: torch.Generator,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One training batch: rgb (B, S, S, 3) uint8, labels (B, K, gh, gw), depth (B, gh, gw)
    -> (x (B, 3, S, S) ImageNet-normalised, labels, depth), colours jittered and a share of
    the images flipped with their labels."""
    x = rgb.permute(0, 3, 1, 2).float() / 255.0  # (B, 3, S, S) in [0, 1]
    b = x.shape[0]
    if jitter.hue_deg or jitter.saturation or jitter.brightness:
        x = torch.einsum("bij,bjhw->bihw", colour_matrices(b, jitter, g), x)
    if jitter.contrast:
        grey = (x * _YIQ[0].view(1, 3, 1, 1)).sum(1, keepdim=True).mean((2, 3), keepdim=True)
        x = (x - grey) * _uniform(b, jitter.contrast, g).view(b, 1, 1, 1) + grey
    x = x.clamp(0.0, 1.0)
    if jitter.flip:
        flip = torch.rand(b, generator=g) < jitter.flip
        if flip.any():
            x, labels, depth = x.clone(), labels.clone(), depth.clone()
            x[flip] = x[flip].flip(-1)
            labels[flip] = labels[flip].flip(-1)
            depth[flip] = depth[flip].flip(-1)
    return normalise(x), labels, depth


def normalise(x: torch.Tensor) -> torch.Tensor:
    """(B, 3, S, S) RGB in [0, 1] -> ImageNet-normalised, as service.model.preprocess does."""
    mean = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
    return (x - mean) / std


def to_input(rgb: torch.Tensor) -> torch.Tensor:
    """(B, S, S, 3) uint8 -> (B, 3, S, S) ImageNet-normalised float32 (no augmentation)."""
    return normalise(rgb.permute(0, 3, 1, 2).float() / 255.0)


def log_depth(depth_m: torch.Tensor) -> torch.Tensor:
    """The depth head's target: log of metres, floored at 5 cm."""
    return torch.log(depth_m.float().clamp(min=0.05))


def seeded_net(n_kinds: int, depth_head: bool, seed: int) -> PerceptionNet:
    """A PerceptionNet initialised from seed (torchvision's init), the global RNG untouched."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return PerceptionNet(n_kinds, depth_head)
