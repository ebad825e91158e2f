"""Open the network a checkpoint holds: what the server serves and the harness's tools score.

``load_network`` resolves the checkpoint (the one given, else the shipped default model when
it is installed) or builds the explicitly untrained network. Starting a runtime on it is
:func:`service.inference.loading.load_runtime`'s work.
"""

from __future__ import annotations

import logging
from pathlib import Path

from service.model.checkpoint import (
    DEFAULT_CHECKPOINT,
    CheckpointError,
    ModelMetadata,
    load_checkpoint,
    read_metadata,
    untrained_model,
)
from service.model.qnetwork import CLASSES, QNetwork

log = logging.getLogger("service")

#: The input side of the untrained network when none is asked for.
UNTRAINED_INPUT_SIZE = 128
#: The label of the untrained network, where a checkpoint's path would be.
UNTRAINED = "untrained"


def resolve_checkpoint(checkpoint: Path | None) -> Path | None:
    """The given checkpoint, else the shipped default if it is installed, else None."""
    if checkpoint is not None:
        return checkpoint
    return DEFAULT_CHECKPOINT if DEFAULT_CHECKPOINT.is_file() else None


def served_checkpoint(checkpoint: Path | None, untrained: bool = False) -> Path | None:
    """The checkpoint a server with these settings serves: None for the untrained network."""
    return None if untrained else resolve_checkpoint(checkpoint)


def served_classes(checkpoint: Path | None, untrained: bool = False) -> tuple[str, ...]:
    """The categories a server with these settings serves: its checkpoint's classes, read
    before the network loads (the five CLASSES for the untrained network, and for a
    checkpoint that cannot be read: its load fails and says why)."""
    path = served_checkpoint(checkpoint, untrained)
    if path is None:
        return CLASSES
    try:
        return read_metadata(path).classes
    except CheckpointError:
        return CLASSES


def load_network(
    checkpoint: Path | None = None,
    *,
    untrained: bool = False,
    untrained_input_size: int = UNTRAINED_INPUT_SIZE,
) -> tuple[QNetwork, ModelMetadata, str]:
    """The network, its metadata, and a label naming it (the checkpoint's path, or UNTRAINED).

    ``untrained`` wins over any checkpoint; without one and without the shipped default, the
    untrained network is loaded too, with a warning. Raises ``CheckpointError`` (a ValueError)
    for an unusable checkpoint.
    """
    path = served_checkpoint(checkpoint, untrained)
    if path is None:
        side = untrained_input_size
        model, metadata = untrained_model(input_size=(side, side))
        why = "an untrained model was asked for" if untrained else "no default model is installed"
        log.warning("%s: serving an explicitly untrained model", why)
        return model, metadata, UNTRAINED
    model, metadata = load_checkpoint(path)
    return model, metadata, str(path)
