"""Checkpoints that carry their metadata: one torch.save'd dict, loadable with weights_only.

File layout (a plain dict, so ``torch.load(weights_only=True)`` can read it without unpickling
code)::

    {"format": "vlv-qnet", "format_version": 1,
     "metadata": ModelMetadata.to_dict(),   # JSON-able
     "state_dict": QNetwork.state_dict()}

The metadata's ``classes`` name the network's class rows, in order: the server serves exactly
those categories. A checkpoint whose metadata names none holds the five of
``client.vocabulary.CATEGORIES`` (the shipped model's).
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import torch

from client.vocabulary import MOVE_ACTIONS, is_category_name
from service.model.qnetwork import CLASSES, IMAGENET_MEAN, IMAGENET_STD, QNetwork

FORMAT = "vlv-qnet"
FORMAT_VERSION = 1
ARCHITECTURE = "qnet-resnet18"
#: The same network with the object head (QNetwork(object_head=True)).
ARCHITECTURE_OBJECTS = "qnet-resnet18-objects"
#: The network whose Q is its best cell's score (QNetwork(cell_head=True)).
ARCHITECTURE_CELLS = "qnet-resnet18-cells"
ARCHITECTURES = (ARCHITECTURE, ARCHITECTURE_OBJECTS, ARCHITECTURE_CELLS)
# The model shipped with the package (made by `python -m sim_runner train`, see its MODEL_CARD).
DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "default" / "vlv-qnet.pt"


class CheckpointError(ValueError):
    """A checkpoint cannot be read or does not describe the network it holds."""


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


@dataclass(frozen=True)
class ModelMetadata:
    """What a checkpoint's network expects and how it was made.

    input_size is (h, w) in pixels; mean/std are per RGB channel of images scaled to [0, 1];
    training is free-form and JSON-able (data, steps, seed, commit, wall time, ...); created is
    an ISO 8601 time.
    """

    classes: tuple[str, ...] = CLASSES
    actions: tuple[str, ...] = MOVE_ACTIONS
    input_size: tuple[int, int] = (128, 128)
    mean: tuple[float, float, float] = IMAGENET_MEAN
    std: tuple[float, float, float] = IMAGENET_STD
    architecture: str = ARCHITECTURE
    trained: bool = False
    training: dict[str, Any] = field(default_factory=dict)
    created: str = field(default_factory=_now)

    def __post_init__(self) -> None:
        # Normalise lists (from JSON or torch.load) to tuples, and reject what the server
        # could not use, here rather than at the first request.
        def put(name: str, value: object) -> None:
            object.__setattr__(self, name, value)

        try:
            put("classes", tuple(str(c) for c in self.classes))
            put("actions", tuple(str(a) for a in self.actions))
            put("input_size", tuple(int(v) for v in self.input_size))
            put("mean", tuple(float(v) for v in self.mean))
            put("std", tuple(float(v) for v in self.std))
        except (TypeError, ValueError) as exc:
            raise CheckpointError(f"malformed model metadata: {exc}") from exc
        _check_classes(self.classes)
        if len(self.input_size) != 2 or min(self.input_size) < 1:
            raise CheckpointError(f"input_size must be (h, w) > 0, got {self.input_size}")
        if len(self.mean) != 3 or len(self.std) != 3 or min(self.std) <= 0:
            raise CheckpointError(f"mean/std must be 3 values, std > 0: {self.mean}, {self.std}")
        if not isinstance(self.trained, bool):
            raise CheckpointError(f"trained must be a bool, got {self.trained!r}")
        if not isinstance(self.training, dict):
            raise CheckpointError(f"training must be a dict, got {type(self.training).__name__}")
        try:
            json.dumps(self.training)
        except (TypeError, ValueError) as exc:
            raise CheckpointError(f"training metadata must be JSON-able: {exc}") from exc

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict (tuples become lists)."""
        return json.loads(json.dumps(asdict(self)))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ModelMetadata:
        """Inverse of to_dict. Unknown keys are ignored so newer writers stay readable; without
        ``classes`` (older writers), the five CLASSES."""
        if not isinstance(data, Mapping):
            raise CheckpointError(f"metadata must be a dict, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        required = known - {"training", "created", "classes"}
        missing = sorted(required - data.keys())
        if missing:
            raise CheckpointError(f"metadata lacks {', '.join(missing)}")
        return cls(**{k: v for k, v in data.items() if k in known})


def _check_classes(classes: tuple[str, ...]) -> None:
    if not classes:
        raise CheckpointError("metadata classes are empty: a network has at least one class")
    bad = [c for c in classes if not is_category_name(c)]
    if bad:
        raise CheckpointError(
            f"metadata class {bad[0]!r} is no class name (a letter or digit, then up to 63 "
            "letters, digits, '_' or '-')"
        )
    if len(set(classes)) != len(classes):
        raise CheckpointError(f"metadata classes repeat a name: {list(classes)}")


def _check_architecture(architecture: str) -> None:
    if architecture not in ARCHITECTURES:
        raise CheckpointError(
            f"architecture {architecture!r} is not supported (expected one of "
            f"{', '.join(repr(a) for a in ARCHITECTURES)})"
        )


def check_compatible(model: QNetwork, metadata: ModelMetadata) -> None:
    """Raise CheckpointError unless metadata describes this network (classes, actions, size)."""
    _check_architecture(metadata.architecture)
    if metadata.architecture != architecture_of(model):
        raise CheckpointError(
            f"metadata architecture {metadata.architecture!r} disagrees with the network's "
            f"{architecture_of(model)!r}"
        )
    # The output rows are indexed by position, so the order matters as much as the names.
    if metadata.classes != model.classes:
        raise CheckpointError(
            f"metadata classes {list(metadata.classes)} disagree with the network's "
            f"{list(model.classes)}"
        )
    if metadata.actions != MOVE_ACTIONS:
        raise CheckpointError(
            f"metadata actions {list(metadata.actions)} disagree with the network's "
            f"{list(MOVE_ACTIONS)}"
        )
    if metadata.input_size != model.input_size:
        raise CheckpointError(
            f"metadata input_size {metadata.input_size} disagrees with the network's "
            f"{model.input_size}"
        )


def architecture_of(model: QNetwork) -> str:
    """The metadata's name of model's architecture."""
    if model.cell_head:
        return ARCHITECTURE_CELLS
    return ARCHITECTURE_OBJECTS if model.object_head else ARCHITECTURE


def network_for(metadata: ModelMetadata) -> QNetwork:
    """A fresh QNetwork of the shape metadata describes (CheckpointError for an architecture
    this code does not build)."""
    _check_architecture(metadata.architecture)
    return QNetwork(
        metadata.input_size,
        metadata.classes,
        object_head=metadata.architecture == ARCHITECTURE_OBJECTS,
        cell_head=metadata.architecture == ARCHITECTURE_CELLS,
    )


def save_checkpoint(path: str | os.PathLike[str], model: QNetwork, metadata: ModelMetadata) -> Path:
    """Write model and metadata to one file atomically (a reader never sees a partial file)."""
    check_compatible(model, metadata)
    path = Path(path)
    payload = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "metadata": metadata.to_dict(),
        # Contiguous CPU copies: a channels_last or GPU model still saves a portable file.
        "state_dict": {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()},
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(payload, f)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_checkpoint(path: str | os.PathLike[str]) -> tuple[QNetwork, ModelMetadata]:
    """Read a checkpoint on the CPU -> (QNetwork in eval mode, ModelMetadata).

    Raises CheckpointError for a missing file, a file that is not a vlv-qnet checkpoint, an
    unsupported format version, or metadata that disagrees with the weights.
    """
    path = Path(path)
    payload = _read_payload(path, mmap=False)
    state_dict = payload.get("state_dict")
    if not isinstance(state_dict, dict):
        raise CheckpointError(f"{path} has no state_dict")
    metadata = ModelMetadata.from_dict(payload.get("metadata"))

    model = network_for(metadata)
    check_compatible(model, metadata)
    try:
        model.load_state_dict(state_dict, strict=True)
    except RuntimeError as exc:
        detail = " ".join(str(exc).split())  # torch's message spans lines
        raise CheckpointError(
            f"{path}: weights do not fit the metadata's network: {detail}"
        ) from exc
    return model.eval(), metadata


def read_metadata(path: str | os.PathLike[str]) -> ModelMetadata:
    """A checkpoint's metadata alone, its weights left on disk (memory-mapped, not read): what
    the server knows of its model (its classes) before the network is loaded. Raises
    CheckpointError as load_checkpoint does for the file and its metadata."""
    return ModelMetadata.from_dict(_read_payload(Path(path), mmap=True).get("metadata"))


def _read_payload(path: Path, *, mmap: bool) -> dict[str, Any]:
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    try:
        payload = torch.load(path, weights_only=True, map_location="cpu", mmap=mmap)
    except Exception as exc:  # torch raises several types for foreign or corrupt files
        raise CheckpointError(f"{path} is not a readable torch checkpoint: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a {FORMAT} checkpoint (no format={FORMAT!r} key)")
    version = payload.get("format_version")
    if version != FORMAT_VERSION:
        raise CheckpointError(
            f"{path} has format_version {version!r}; this build reads {FORMAT_VERSION}"
        )
    return payload


def untrained_model(
    input_size: tuple[int, int] = (128, 128), seed: int = 0, classes: Sequence[str] = CLASSES
) -> tuple[QNetwork, ModelMetadata]:
    """A deterministically initialised, explicitly untrained network and its metadata, for
    ``classes`` (default the five CLASSES).

    The same seed gives the same weights; the global torch RNG is left as it was.
    """
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = QNetwork(input_size, classes)
    metadata = ModelMetadata(
        classes=model.classes,
        input_size=model.input_size,
        trained=False,
        training={"note": "untrained: random initialisation, values are meaningless", "seed": seed},
    )
    return model.eval(), metadata
