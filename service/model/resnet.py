"""ResNet-18 with torchvision's exact parameter and buffer names.

No weights can be downloaded here and torchvision is not a dependency, so the network is defined
in the project. The module and attribute names (conv1, bn1, layer1..layer4 with
N.conv1/.bn1/.conv2/.bn2/.downsample.0/.downsample.1, fc) match
``torchvision.models.resnet18`` so that a user's ImageNet state dict loads with ``strict=True``.
"""

from __future__ import annotations

import torch
from torch import nn

TRUNK_CHANNELS = 512  # channels of layer4's output
TRUNK_STRIDE = 32  # total downsampling of the conv trunk


class BasicBlock(nn.Module):
    """Two 3x3 convs with an identity (or 1x1-projected) shortcut: torchvision's BasicBlock."""

    expansion = 1

    def __init__(self, in_channels: int, channels: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, channels, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(channels)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(channels, channels, 3, stride=1, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(channels)
        # The shortcut must change shape exactly when the main path does.
        self.downsample: nn.Module | None = None
        if stride != 1 or in_channels != channels:
            self.downsample = nn.Sequential(
                nn.Conv2d(in_channels, channels, 1, stride=stride, bias=False),
                nn.BatchNorm2d(channels),
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class ResNet18Trunk(nn.Module):
    """ResNet-18 up to layer4 (no avgpool, no fc).

    forward: (B, 3, H, W) float32 normalised -> (B, 512, ceil(H/32), ceil(W/32)).
    """

    def __init__(self) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, kernel_size=7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        self.layer1 = _make_layer(64, 64, stride=1)
        self.layer2 = _make_layer(64, 128, stride=2)
        self.layer3 = _make_layer(128, 256, stride=2)
        self.layer4 = _make_layer(256, TRUNK_CHANNELS, stride=2)
        _init_like_torchvision(self)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """Conv trunk: (B, 3, H, W) -> (B, 512, ceil(H/32), ceil(W/32)); also on ResNet18."""
        x = self.relu(self.bn1(self.conv1(x)))  # (B, 64, H/2, W/2)
        x = self.maxpool(x)  # (B, 64, H/4, W/4)
        x = self.layer1(x)  # (B, 64, H/4, W/4)
        x = self.layer2(x)  # (B, 128, H/8, W/8)
        x = self.layer3(x)  # (B, 256, H/16, W/16)
        x = self.layer4(x)  # (B, 512, H/32, W/32), each division rounded up
        return x

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.features(x)

    def output_size(self, input_size: tuple[int, int]) -> tuple[int, int]:
        """Spatial size (h, w) of layer4's output for an (H, W) input, by conv arithmetic."""
        # The main path sets the size (each downsample shortcut matches it by construction).
        path: list[nn.Conv2d | nn.MaxPool2d] = [self.conv1, self.maxpool]
        for layer in (self.layer1, self.layer2, self.layer3, self.layer4):
            for block in layer:
                path += [block.conv1, block.conv2]
        h, w = input_size
        for module in path:
            h, w = _conv_out(module, h, 0), _conv_out(module, w, 1)
        return h, w


class ResNet18(ResNet18Trunk):
    """The full ResNet-18 classifier (trunk, global average pool, fc), as torchvision's.

    forward: (B, 3, H, W) float32 normalised -> logits (B, num_classes).
    """

    def __init__(self, num_classes: int = 1000) -> None:
        super().__init__()
        self.avgpool = nn.AdaptiveAvgPool2d((1, 1))
        self.fc = nn.Linear(TRUNK_CHANNELS, num_classes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.features(x)  # (B, 512, h, w)
        x = self.avgpool(x).flatten(1)  # (B, 512)
        return self.fc(x)  # (B, num_classes)


def _make_layer(in_channels: int, channels: int, stride: int) -> nn.Sequential:
    # ResNet-18 has two BasicBlocks per stage; only the first one strides.
    return nn.Sequential(
        BasicBlock(in_channels, channels, stride=stride), BasicBlock(channels, channels)
    )


def _init_like_torchvision(model: nn.Module) -> None:
    # torchvision's ResNet init, so an untrained trunk behaves like torchvision's untrained one.
    for m in model.modules():
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
        elif isinstance(m, nn.BatchNorm2d):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)


def _conv_out(module: nn.Conv2d | nn.MaxPool2d, size: int, dim: int) -> int:
    def pick(v: int | tuple[int, ...]) -> int:
        return v if isinstance(v, int) else v[dim]

    k, s, p = pick(module.kernel_size), pick(module.stride), pick(module.padding)
    d = pick(module.dilation)
    return (size + 2 * p - d * (k - 1) - 1) // s + 1
