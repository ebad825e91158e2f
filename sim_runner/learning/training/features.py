"""The frozen trunk and its feature cache: every view of every tour step, through ResNet-18 once.

The paper fine-tunes an ImageNet ResNet-18 for 300K minibatches on a GPU (22 hours). Here no
weights can be downloaded and the default pipeline must run on a 2-core CPU, so the default
trunk is frozen: a seeded torchvision-style initialisation whose BatchNorm statistics are
re-estimated on the tours' own frames ("precise BN"), or a user's torchvision state dict
(``--trunk-weights``). Its output for every frame is computed once and cached (float16); the
inverse model and the Q-network head then train on the cache at thousands of steps per second,
which is what lets Q-learning run the many target syncs that value propagation along 40-step
tours needs. The shipped checkpoint is still the whole Q-network (trunk + head).
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from service.model.checkpoint import ModelMetadata, architecture_of, save_checkpoint
from service.model.preprocess import preprocess
from service.model.qnetwork import CLASSES, IMAGENET_MEAN, IMAGENET_STD, QNetwork
from service.model.resnet import TRUNK_CHANNELS

FEATURES_FORMAT = "vlv-features"
FEATURES_VERSION = 1


@dataclass(frozen=True)
class TrunkSpec:
    """How the frozen trunk is made.

    seed: initialisation of the whole Q-network (trunk and head); input_size: (h, w) the
    network sees; weights: a trunk file (``train-trunk``) or torchvision ResNet-18 state dict
    file, or None for the seeded initialisation; bn_images: frames used to re-estimate the
    BatchNorm statistics (0 keeps them as loaded); object_head: the network also reads the
    trunk's per-cell chances of each class's object (QNetwork's object head), whose kind head
    weights must then come in the trunk file (``train-trunk`` writes them); cell_head: Q is the
    best cell's score (QNetwork's cell head) instead of the fully connected layers'.
    """

    seed: int = 0
    input_size: tuple[int, int] = (96, 96)
    weights: str | None = None
    bn_images: int = 4096
    object_head: bool = False
    cell_head: bool = False


def make_network(
    spec: TrunkSpec, bn_frames: Iterable[np.ndarray] = (), classes: Sequence[str] = CLASSES
) -> QNetwork:
    """A Q-network of classes (its heads: default the five) with the frozen trunk of spec:
    seeded init, optional torchvision weights, BN statistics re-estimated on bn_frames (uint8
    (H, W, 3) RGB images, any size)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(spec.seed)
        net = QNetwork(
            tuple(spec.input_size),
            classes,
            object_head=spec.object_head,
            cell_head=spec.cell_head,
        )
    if spec.object_head and not spec.weights:
        raise ValueError("an object head needs a trunk file with a kind head (train-trunk's)")
    if spec.weights:  # a train-trunk file or torchvision's ResNet-18 state dict
        from sim_runner.learning.perception.weights import load_trunk_weights, read_kind_head

        load_trunk_weights(net, spec.weights)
        if spec.object_head:
            net.set_kind_head(*read_kind_head(spec.weights, net.classes))
    if spec.bn_images > 0:
        reestimate_bn_statistics(net.trunk, bn_frames, spec.input_size, limit=spec.bn_images)
    return net.eval()


def trained_metadata(net: QNetwork, training: dict[str, Any]) -> ModelMetadata:
    """The metadata of a trained net: its classes and input size, and the training record."""
    return ModelMetadata(
        net.classes,
        input_size=net.input_size,
        architecture=architecture_of(net),
        trained=True,
        training=training,
    )


def save_half(path: Path, net: QNetwork, metadata: ModelMetadata) -> Path:
    """save_checkpoint with float16 weights (half the size; loading casts back to float32)."""
    half = QNetwork(
        net.input_size, net.classes, object_head=net.object_head, cell_head=net.cell_head
    )
    half.load_state_dict(net.state_dict())
    half.half()
    return save_checkpoint(path, half, metadata)


@torch.inference_mode()
def reestimate_bn_statistics(
    trunk: nn.Module,
    frames: Iterable[np.ndarray],
    input_size: tuple[int, int],
    limit: int = 4096,
    batch_size: int = 128,
) -> int:
    """Re-estimate every BatchNorm's running mean/var as the plain average over frames.

    frames: uint8 RGB images; returns how many were used. The trunk is left in eval mode. With
    a frozen trunk this is what makes its activations well scaled for the head: a fresh
    initialisation's statistics (mean 0, var 1) are not those of real images.
    """
    bns = [m for m in trunk.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    for bn in bns:
        bn.reset_running_stats()
        bn.momentum = None  # cumulative moving average: the exact mean over all batches
    trunk.train()
    used = 0
    try:
        for batch in _batches(frames, batch_size, limit):
            trunk(torch.from_numpy(preprocess(batch, input_size)))
            used += len(batch)
    finally:
        for bn in bns:
            bn.momentum = 0.1
        trunk.eval()
    if used == 0 and bns:
        raise ValueError("no frames to re-estimate the BatchNorm statistics from")
    return used


def _batches(frames: Iterable[np.ndarray], size: int, limit: int) -> Iterator[list[np.ndarray]]:
    batch: list[np.ndarray] = []
    for seen, frame in enumerate(frames):
        if seen >= limit:
            break
        batch.append(frame)
        if len(batch) == size:
            yield batch
            batch = []
    if batch:
        yield batch


def trunk_fingerprint(net: QNetwork) -> str:
    """sha256 (16 hex) of the trunk's parameters and buffers: names the features it makes."""
    h = hashlib.sha256()
    for name, tensor in sorted(net.trunk.state_dict().items()):
        h.update(name.encode())
        h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def feature_shape(net: QNetwork) -> tuple[int, int, int]:
    """(512, h/32, w/32): one frame's trunk output."""
    fh, fw = net.feature_size
    return (TRUNK_CHANNELS, fh, fw)


@torch.inference_mode()
def extract_features(
    net: QNetwork,
    tours: Any,
    path: str | Path,
    chunk_steps: int = 64,
    progress: bool = True,
    views: tuple[int, ...] | None = None,
) -> np.ndarray:
    """Trunk features of every step of tours -> float16 (N, len(views), 512, fh, fw).

    views: which of the tours' views, in that order (default all; the inverse model's active
    frames need only the front one, (0,)). Written to path (.npy, memory-mapped while it is
    filled) with a JSON sidecar naming the trunk and the tours; a cache whose sidecar matches
    is opened instead of recomputed.
    """
    path = Path(path)
    all_views = int(tours.manifest["views"])
    chosen = list(range(all_views)) if views is None else [int(v) for v in views]
    if not chosen or min(chosen) < 0 or max(chosen) >= all_views:
        raise ValueError(f"views {views} out of range of the tours' {all_views} views")
    info = {**_cache_info(net, tours), "views": chosen}
    cached = open_features(path, expect=info)
    if cached is not None:
        return cached
    n = len(tours.action)
    shape = (n, len(chosen), *feature_shape(net))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    out = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.float16, shape=shape)
    t0 = time.perf_counter()
    bar = tqdm(total=n * len(chosen), desc="features", unit="img", disable=not progress)
    try:
        for start, rgb in tours.iter_rgb(chunk_steps):
            k = len(rgb)
            picked = rgb[:, chosen]  # (k, len(chosen), H, W, 3)
            flat = list(picked.reshape(k * len(chosen), *rgb.shape[2:]))
            x = torch.from_numpy(preprocess(flat, net.input_size))
            f = net.trunk(x).reshape(k, len(chosen), *shape[2:])
            out[start : start + k] = f.numpy().astype(np.float16)
            bar.update(k * len(chosen))
    finally:
        bar.close()
    out.flush()
    del out
    tmp.replace(path)
    info["wall_s"] = round(time.perf_counter() - t0, 1)
    _sidecar(path).write_text(json.dumps(info, indent=2) + "\n")
    return np.load(path, mmap_mode="r")


def open_features(path: str | Path, expect: dict | None = None) -> np.ndarray | None:
    """The cached features at path (memory-mapped), or None when absent or made by another
    trunk / from other tours than expect says."""
    path = Path(path)
    side = _sidecar(path)
    if not (path.is_file() and side.is_file()):
        return None
    info = json.loads(side.read_text())
    if expect is not None:
        keys = ("format", "format_version", "trunk", "input_size", "tours", "steps", "views")
        if any(info.get(k) != expect.get(k) for k in keys):
            return None
    return np.load(path, mmap_mode="r")


def _sidecar(path: Path) -> Path:
    return path.with_name(path.name + ".json")


def _cache_info(net: QNetwork, tours: Any) -> dict:
    m = tours.manifest
    return {
        "format": FEATURES_FORMAT,
        "format_version": FEATURES_VERSION,
        "trunk": trunk_fingerprint(net),
        "input_size": list(net.input_size),
        "tours": f"{m.get('split')}:{m.get('seed')}:{m.get('created')}",
        "steps": int(m["steps"]),
        "mean": list(IMAGENET_MEAN),
        "std": list(IMAGENET_STD),
        # Frames passed through a codec (learning.videos.codec.CodedTours) are other frames.
        **({"codec": m["codec"]} if m.get("codec") else {}),
    }


def spec_dict(spec: TrunkSpec) -> dict:
    """JSON-able spec (for metadata and model cards)."""
    d = asdict(spec)
    d["input_size"] = list(spec.input_size)
    return d
