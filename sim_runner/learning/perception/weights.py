"""Trunk weight files: the one ``train-trunk`` writes, and torchvision's ResNet-18 state dict.

A trunk file is one ``torch.save`` of ``{"format": "vlv-trunk", "format_version": 1, "info":
{...}, "state_dict": {...}}``; the state dict has torchvision's ResNet-18 names without the
classifier (conv1.weight, bn1.*, layer1.0.conv1.weight, ...), so
``QNetwork.load_torchvision_trunk(file["state_dict"])`` loads it. torchvision's own file
(resnet18-f37072fd.pth: a plain state dict, fc.* included) is read as well; fc.* and a
``module.`` prefix are ignored. Anything else is refused with the first key or shape that
does not fit. Both kinds of trunk expect ImageNet-normalised RGB (qnetwork.IMAGENET_MEAN/STD),
which is what the Q-network's preprocessing gives.

A trunk file from ``train-trunk`` also carries the kind head it was trained with
(``"kind_head": {"weight": (K, 512, 1, 1), "bias": (K,)}``, rows in ``info["kinds"]`` order):
the per-cell object chances the Q-network's object head reads (read_kind_head).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

from service.model.qnetwork import QNetwork
from service.model.resnet import TRUNK_CHANNELS, ResNet18Trunk

TRUNK_FORMAT = "vlv-trunk"
TRUNK_FORMAT_VERSION = 1
SOURCE_TRAINED = "train-trunk"
SOURCE_TORCHVISION = "torchvision"


class TrunkWeightsError(ValueError):
    """A file that is neither a trunk file nor a torchvision ResNet-18 state dict."""


def save_trunk(
    path: str | Path,
    trunk: nn.Module,
    info: Mapping[str, Any],
    kind_head: nn.Conv2d | None = None,
) -> Path:
    """Write trunk's state dict (torchvision names, float32) with info (JSON-like) as a trunk
    file, with kind_head's weights when given (its rows: info["kinds"]); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {
        k: (v.detach().cpu().float() if v.is_floating_point() else v.detach().cpu())
        for k, v in trunk.state_dict().items()
    }
    payload = {
        "format": TRUNK_FORMAT,
        "format_version": TRUNK_FORMAT_VERSION,
        "info": dict(info),
        "state_dict": state,
    }
    if kind_head is not None:
        kinds = list(info.get("kinds", ()))
        if kind_head.out_channels != len(kinds):
            raise ValueError(f"the kind head has {kind_head.out_channels} rows, info names {kinds}")
        payload["kind_head"] = {
            "weight": kind_head.weight.detach().cpu().float().clone(),
            "bias": kind_head.bias.detach().cpu().float().clone(),
        }
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)
    return path


def file_sha256(path: str | Path, chars: int = 16) -> str:
    """The first chars hex digits of the file's sha256."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:chars]


def read_trunk_weights(path: str | Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """(trunk state dict with torchvision names, identity) of a trunk file or a torchvision
    ResNet-18 state dict. identity: source ("train-trunk" or "torchvision"), file, sha256,
    and a trunk file's info. TrunkWeightsError for any other file."""
    path = Path(path)
    return _trunk_weights(path, _load(path))


def _load(path: Path) -> Mapping[str, Any]:
    """The file's torch.load'ed mapping (TrunkWeightsError for a missing or foreign file)."""
    if not path.is_file():
        raise TrunkWeightsError(f"{path}: no such file")
    try:
        obj = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as exc:  # unpickling errors have no common base class
        raise TrunkWeightsError(f"{path}: not a torch weights file ({exc})") from None
    if not isinstance(obj, Mapping):
        raise TrunkWeightsError(f"{path}: holds a {type(obj).__name__}, not a state dict")
    return obj


def _trunk_weights(
    path: Path, obj: Mapping[str, Any]
) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """read_trunk_weights of the mapping obj, already loaded from path."""
    identity: dict[str, Any] = {"file": str(path), "sha256": file_sha256(path)}
    if obj.get("format") == TRUNK_FORMAT:
        if obj.get("format_version") != TRUNK_FORMAT_VERSION:
            raise TrunkWeightsError(
                f"{path}: trunk file version {obj.get('format_version')}, this code reads "
                f"{TRUNK_FORMAT_VERSION}"
            )
        state, identity["source"] = obj["state_dict"], SOURCE_TRAINED
        identity["info"] = obj.get("info", {})
    elif "format" in obj:
        raise TrunkWeightsError(
            f"{path}: a {obj['format']!r} file, not a trunk file or a torchvision ResNet-18 "
            "state dict"
        )
    else:
        state, identity["source"] = obj, SOURCE_TORCHVISION
    return trunk_state(state, str(path)), identity


def trunk_state(state: Mapping[str, Any], name: str = "state dict") -> dict[str, torch.Tensor]:
    """The trunk's entries of a torchvision-named ResNet-18 state dict (fc.* and a ``module.``
    prefix dropped), checked key by key in the trunk's order; TrunkWeightsError names the first
    missing, mis-shaped or unexpected key. num_batches_tracked may be absent."""
    given: dict[str, Any] = {}
    for key, value in state.items():
        k = str(key).removeprefix("module.")
        if not k.startswith("fc."):
            given[k] = value
    with torch.device("meta"):
        own = ResNet18Trunk().state_dict()
    for key, want in own.items():
        if key not in given:
            if key.endswith(".num_batches_tracked"):
                continue
            raise TrunkWeightsError(f"{name}: not a ResNet-18 trunk: missing key {key}")
        value = given[key]
        if not isinstance(value, torch.Tensor):
            raise TrunkWeightsError(f"{name}: {key} is a {type(value).__name__}, not a tensor")
        if tuple(value.shape) != tuple(want.shape):
            raise TrunkWeightsError(
                f"{name}: not a ResNet-18 trunk: {key} has shape {tuple(value.shape)}, "
                f"expected {tuple(want.shape)}"
            )
    extra = [k for k in given if k not in own]
    if extra:
        raise TrunkWeightsError(f"{name}: not a ResNet-18 trunk: unexpected key {extra[0]}")
    return given


def load_trunk_weights(net: QNetwork, path: str | Path) -> dict[str, Any]:
    """Load a trunk file or torchvision ResNet-18 state dict into net's trunk; its identity."""
    state, identity = read_trunk_weights(path)
    net.load_torchvision_trunk(state)
    return identity


def read_kind_head(path: str | Path, classes: tuple[str, ...]) -> tuple[torch.Tensor, torch.Tensor]:
    """(weight (C, 512, 1, 1), bias (C,)) of a trunk file's kind head, one row per class in
    classes order. TrunkWeightsError when the file has no kind head (a torchvision file, or a
    trunk file written before kind heads were kept) or its kinds lack one of classes."""
    path = Path(path)
    obj = _load(path)
    _, identity = _trunk_weights(path, obj)
    head = obj.get("kind_head")
    if identity["source"] != SOURCE_TRAINED or not isinstance(head, Mapping):
        raise TrunkWeightsError(
            f"{path}: has no kind head (the object head needs a trunk file from train-trunk)"
        )
    kinds = [str(k) for k in identity.get("info", {}).get("kinds", ())]
    missing = [c for c in classes if c not in kinds]
    if missing:
        raise TrunkWeightsError(f"{path}: its kind head names no {missing[0]!r} (it has {kinds})")
    weight, bias = head.get("weight"), head.get("bias")
    n = len(kinds)
    if not (
        isinstance(weight, torch.Tensor)
        and isinstance(bias, torch.Tensor)
        and tuple(weight.shape) == (n, TRUNK_CHANNELS, 1, 1)
        and tuple(bias.shape) == (n,)
    ):
        raise TrunkWeightsError(f"{path}: its kind head is not ({n}, 512, 1, 1) weights and a bias")
    rows = [kinds.index(c) for c in classes]
    return weight[rows].float(), bias[rows].float()


def trunk_file_error(path: str | Path) -> str | None:
    """Why path cannot give the trunk its weights, or None when it can."""
    try:
        read_trunk_weights(path)
    except TrunkWeightsError as exc:
        return str(exc)
    return None


def weights_record(path: str | Path | None) -> dict[str, Any]:
    """What a checkpoint records of its trunk's weights: {"weights_source": source, file,
    sha256 and a trunk file's info less its report}, or {} for the seeded trunk (None)."""
    if not path:
        return {}
    _, identity = read_trunk_weights(path)
    info = identity.pop("info", None)
    if info:
        identity["info"] = {k: v for k, v in info.items() if k != "report"}
    return {"weights_source": identity}
