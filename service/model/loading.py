"""Open a model runtime from a checkpoint: what the server serves and the harness's tools score.

``load_runtime`` resolves the checkpoint (the one given, else the shipped default model when it
is installed) or builds the explicitly untrained network, then starts the runtime on it. It
needs nothing of the web server: the harness's probes and value maps call it directly.
"""

from __future__ import annotations

import logging
from pathlib import Path

from service.model.checkpoint import DEFAULT_CHECKPOINT, load_checkpoint, untrained_model
from service.model.runtime import ModelRuntime, make_runtime

log = logging.getLogger("service")

#: The input side of the untrained network when none is asked for.
UNTRAINED_INPUT_SIZE = 128


def resolve_checkpoint(checkpoint: Path | None) -> Path | None:
    """The given checkpoint, else the shipped default if it is installed, else None."""
    if checkpoint is not None:
        return checkpoint
    return DEFAULT_CHECKPOINT if DEFAULT_CHECKPOINT.is_file() else None


def served_checkpoint(checkpoint: Path | None, untrained: bool = False) -> Path | None:
    """The checkpoint a server with these settings serves: None for the untrained network."""
    return None if untrained else resolve_checkpoint(checkpoint)


def load_runtime(
    checkpoint: Path | None = None,
    *,
    untrained: bool = False,
    untrained_input_size: int = UNTRAINED_INPUT_SIZE,
    runtime: str = "torch",
    threads: int | None = None,
) -> tuple[ModelRuntime, str]:
    """The runtime on the checkpoint (or the untrained network) and a label naming it.

    runtime is one of RUNTIMES, or "auto": the fastest that agrees with fp32 on this CPU
    (``select_runtime``; the runtime then carries its Selection as ``selection``).

    ``untrained`` wins over any checkpoint; without one and without the shipped default, the
    untrained network is served too, with a warning. Raises ``CheckpointError`` (a ValueError)
    for an unusable checkpoint and ``RuntimeUnavailableError`` for a runtime not installed.
    """
    path = served_checkpoint(checkpoint, untrained)
    if path is None:
        side = untrained_input_size
        model, metadata = untrained_model(input_size=(side, side))
        label = "untrained"
        why = "an untrained model was asked for" if untrained else "no default model is installed"
        log.warning("%s: serving an explicitly untrained model", why)
    else:
        model, metadata = load_checkpoint(path)
        label = str(path)
    if runtime == "auto":
        from service.model.autoselect import select_runtime

        chosen, selection = select_runtime(model, metadata, threads)
        log.info(
            "runtime auto chose %s in %.1f s: %s", chosen.name, selection.seconds, selection.reason
        )
        chosen.selection = selection
        return chosen, label
    # The runtime runs one warm-up forward pass, so the first request pays no lazy set-up.
    return make_runtime(runtime, model, metadata, threads=threads), label
