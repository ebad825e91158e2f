"""The Q-network of Value Learning from Videos (seed S2.4 item 4).

ResNet-18 conv trunk -> conv 3x3 (64) -> FC 512 -> FC 256 -> FC C x 3, reshaped to C classes x 3
actions (the shipped model: the five CLASSES, FC 15). The value of an image for a class is the
max over actions: f(I, c) = max_a Q(I, a, c).

With ``object_head`` the network also reads, for each class, the trunk's own per-cell chance
that the cell shows an object of that class (a frozen 1x1 conv: the kind head of perception
pretraining, ``train-trunk``) and adds a learned weight per class, action and cell times that
chance to Q. The class's head then has a direct path from "a bed is there, left of centre" to
"turn left is worth more for bed", which the FC layers would otherwise have to find among
everything else the features hold (wall paint included).

With ``cell_head`` the layers after the trunk are per cell instead: two 1x1 convs score every
cell of the stride-32 grid for each class and action, a learned offset per class, action and
cell adds where the cell lies, and Q is the largest cell's score. One cell that shows a bed can
then carry the bed head's value on its own, as the kind head's chance of a bed does, instead of
being one small part of a fully connected layer's input (the default head's).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TypeVar

import numpy as np
import torch
from torch import nn

from client.vocabulary import CATEGORIES, MOVE_ACTIONS
from service.model.resnet import TRUNK_CHANNELS, ResNet18Trunk

#: The classes of a network that names none: the shipped model's five (client.vocabulary).
CLASSES: tuple[str, ...] = CATEGORIES
# ImageNet statistics of RGB in [0, 1]: what the torchvision trunk was trained with.
IMAGENET_MEAN: tuple[float, float, float] = (0.485, 0.456, 0.406)
IMAGENET_STD: tuple[float, float, float] = (0.229, 0.224, 0.225)

HEAD_CHANNELS = 64
#: The cell head's hidden channels (per cell, a 1x1 conv).
CELL_CHANNELS = 128

ArrayT = TypeVar("ArrayT", np.ndarray, torch.Tensor)


class TrunkStateDictError(ValueError):
    """A state dict does not fit the ResNet-18 trunk (missing/unexpected keys, wrong shapes)."""


class QNetwork(nn.Module):
    """Q(I, a, c) for C classes x 3 actions.

    forward: x (B, 3, H, W) float32, ImageNet-normalised RGB, (H, W) == input_size
    -> q (B, C, 3), q[b, c, a] with c indexing ``classes`` (default the five CLASSES) and a
    indexing MOVE_ACTIONS.
    """

    def __init__(
        self,
        input_size: tuple[int, int] = (128, 128),
        classes: Sequence[str] = CLASSES,
        object_head: bool = False,
        cell_head: bool = False,
    ) -> None:
        super().__init__()
        h, w = (int(v) for v in input_size)
        if h < 1 or w < 1:
            raise ValueError(f"input_size must be positive (h, w), got {input_size!r}")
        self.input_size = (h, w)
        self.classes = tuple(str(c) for c in classes)
        if not self.classes:
            raise ValueError("a Q-network needs at least one class")
        self.num_classes = len(self.classes)
        self.num_actions = len(MOVE_ACTIONS)

        self.trunk = ResNet18Trunk()
        # The 3x3 conv keeps the stride-32 grid (padding 1); the FC layers then see where in the
        # image features are, which a global pool would throw away.
        self.feature_size = self.trunk.output_size(self.input_size)  # (h/32, w/32), rounded up
        fh, fw = self.feature_size
        if object_head and cell_head:
            raise ValueError("a Q-network has the object head or the cell head, not both")
        ca = self.num_classes * self.num_actions
        self.cell1: nn.Conv2d | None = None
        self.cell2: nn.Conv2d | None = None
        self.cell_offset: nn.Parameter | None = None
        if cell_head:
            self.cell1 = nn.Conv2d(TRUNK_CHANNELS, CELL_CHANNELS, kernel_size=1)
            self.cell2 = nn.Conv2d(CELL_CHANNELS, ca, kernel_size=1)
            self.cell_offset = nn.Parameter(torch.zeros(self.num_classes, self.num_actions, fh, fw))
        else:
            self.conv = nn.Conv2d(TRUNK_CHANNELS, HEAD_CHANNELS, kernel_size=3, padding=1)
            self.fc1 = nn.Linear(HEAD_CHANNELS * fh * fw, 512)
            self.fc2 = nn.Linear(512, 256)
            self.fc3 = nn.Linear(256, ca)
        # Made after the layers above, so a seed gives those the same weights either way.
        self.kinds: nn.Conv2d | None = None
        self.object_q: nn.Parameter | None = None
        if object_head:
            self.kinds = nn.Conv2d(TRUNK_CHANNELS, self.num_classes, kernel_size=1)
            self.kinds.requires_grad_(False)  # perception's, set by set_kind_head
            self.object_q = nn.Parameter(torch.zeros(self.num_classes, self.num_actions, fh, fw))

    @property
    def object_head(self) -> bool:
        """Whether Q also reads the trunk's per-cell object chances (see the module doc)."""
        return self.kinds is not None

    @property
    def cell_head(self) -> bool:
        """Whether Q is the best cell's score (see the module doc), not the FC layers'."""
        return self.cell1 is not None

    def set_kind_head(self, weight: torch.Tensor, bias: torch.Tensor) -> None:
        """Give the object head its per-cell kind logits: weight (C, 512) or (C, 512, 1, 1) and
        bias (C,), rows in ``classes`` order (perception.weights.read_kind_head)."""
        if self.kinds is None:
            raise ValueError("this network has no object head")
        c = self.num_classes
        w = torch.as_tensor(weight, dtype=torch.float32).reshape(c, TRUNK_CHANNELS, 1, 1)
        b = torch.as_tensor(bias, dtype=torch.float32).reshape(c)
        with torch.no_grad():
            self.kinds.weight.copy_(w)
            self.kinds.bias.copy_(b)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # A wrong size would otherwise surface as an opaque matmul error in fc1. Tracing (ONNX
        # export) sees symbolic shapes, so the check is skipped there.
        if not torch.jit.is_tracing() and tuple(x.shape[-2:]) != self.input_size:
            raise ValueError(
                f"expected images of size {self.input_size} (h, w), got {tuple(x.shape[-2:])}"
            )
        return self.head(self.trunk(x))

    def head(self, features: torch.Tensor) -> torch.Tensor:
        """The layers after the trunk: features (B, 512, h/32, w/32) -> q (B, C, 3).

        Training on cached trunk features (a frozen trunk) runs only this part.
        """
        if self.cell1 is not None and self.cell2 is not None and self.cell_offset is not None:
            cells = self.cell2(torch.relu(self.cell1(features)))  # (B, C * 3, h/32, w/32)
            cells = cells.unflatten(1, (self.num_classes, self.num_actions)) + self.cell_offset
            return cells.flatten(3).amax(dim=-1)  # (B, C, 3): the best cell's score
        x = torch.relu(self.conv(features))  # (B, 64, h/32, w/32)
        x = x.flatten(1)  # (B, 64 * h/32 * w/32)
        x = torch.relu(self.fc1(x))  # (B, 512)
        x = torch.relu(self.fc2(x))  # (B, 256)
        x = self.fc3(x)  # (B, C * 3)
        q = x.unflatten(1, (self.num_classes, self.num_actions))  # (B, C, 3)
        if self.kinds is not None and self.object_q is not None:
            chances = torch.sigmoid(self.kinds(features))  # (B, C, h/32, w/32)
            q = q + torch.einsum("bchw,cahw->bca", chances, self.object_q)
        return q

    @staticmethod
    def values(q: torch.Tensor) -> torch.Tensor:
        """Values f(I, c) = max over actions: q (B, C, 3) -> (B, C)."""
        return values(q)

    def load_torchvision_trunk(self, state_dict: Mapping[str, torch.Tensor]) -> None:
        """Load a torchvision ResNet-18 state dict into the trunk (fc.* and `module.` ignored).

        Raises TrunkStateDictError naming the missing, unexpected or mis-shaped keys. A state
        dict without `num_batches_tracked` buffers (as older torchvision releases saved) is
        accepted: those counters do not affect inference.
        """
        own = self.trunk.state_dict()
        given: dict[str, torch.Tensor] = {}
        for key, value in state_dict.items():
            name = key.removeprefix("module.")  # saved from nn.DataParallel / DDP
            if name.startswith("fc."):  # the ImageNet classifier is not part of the trunk
                continue
            given[name] = value

        missing = sorted(
            k for k in own.keys() - given.keys() if not k.endswith(".num_batches_tracked")
        )
        unexpected = sorted(given.keys() - own.keys())
        mis_shaped = [
            f"{k}: expected {tuple(own[k].shape)}, got {tuple(_shape(given[k]))}"
            for k in sorted(own.keys() & given.keys())
            if tuple(_shape(given[k])) != tuple(own[k].shape)
        ]
        if missing or unexpected or mis_shaped:
            problems = []
            if missing:
                problems.append(f"{len(missing)} missing key(s): {_first(missing)}")
            if unexpected:
                problems.append(f"{len(unexpected)} unexpected key(s): {_first(unexpected)}")
            if mis_shaped:
                problems.append(f"{len(mis_shaped)} shape mismatch(es): {_first(mis_shaped)}")
            raise TrunkStateDictError(
                "not a torchvision ResNet-18 state dict: " + "; ".join(problems)
            )
        for k in own.keys() - given.keys():  # only num_batches_tracked can be absent here
            given[k] = own[k]
        self.trunk.load_state_dict(given, strict=True)


def values(q: ArrayT) -> ArrayT:
    """Values f(I, c) = max over actions: q (..., C, 3) -> (..., C); numpy or torch."""
    if isinstance(q, torch.Tensor):
        return q.amax(dim=-1)
    return np.asarray(q).max(axis=-1)


def _shape(value: object) -> tuple[int, ...]:
    if not isinstance(value, torch.Tensor):
        raise TrunkStateDictError(f"state dict values must be tensors, got {type(value).__name__}")
    return tuple(value.shape)


def _first(items: list[str], n: int = 5) -> str:
    shown = ", ".join(items[:n])
    return shown + (f", ... ({len(items) - n} more)" if len(items) > n else "")
