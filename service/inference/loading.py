"""A checkpoint on its runtime, ready to score: what the server serves and the harness's tools
(probes, value maps) call directly; it needs nothing of the web server."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

from service.inference.runtimes.auto import Selection
from service.inference.runtimes.base import ModelRuntime
from service.inference.runtimes.choice import RuntimeChoice, choose_runtime
from service.inference.runtimes.names import REFERENCE
from service.model.checkpoint import ModelMetadata
from service.model.loading import UNTRAINED_INPUT_SIZE, load_network

log = logging.getLogger("service")


@dataclass(frozen=True)
class LoadedModel:
    """The network a checkpoint holds (or the untrained one), started on its runtime.

    label names the network: the checkpoint's path, or ``"untrained"``. choice is the runtime
    and how it was chosen (with ``auto``, what was measured and why it won).
    """

    label: str
    choice: RuntimeChoice

    @property
    def runtime(self) -> ModelRuntime:
        return self.choice.runtime

    @property
    def metadata(self) -> ModelMetadata:
        return self.choice.runtime.metadata

    @property
    def selection(self) -> Selection | None:
        """What ``auto`` measured and why it chose; None where the runtime was named."""
        return self.choice.selection


def load_runtime(
    checkpoint: Path | None = None,
    *,
    untrained: bool = False,
    untrained_input_size: int = UNTRAINED_INPUT_SIZE,
    runtime: str = REFERENCE,
    threads: int | None = None,
) -> LoadedModel:
    """The checkpoint (``service.model.loading.load_network``'s rules) on the runtime named.

    runtime is one of ``names.RUNTIME_CHOICES``: a runtime, or "auto", the fastest that decides
    as fp32 does on this CPU (:func:`~service.inference.runtimes.choice.choose_runtime`). Raises
    ``CheckpointError`` (a ValueError) for an unusable checkpoint and
    ``RuntimeUnavailableError`` for a runtime not installed.
    """
    t0 = time.perf_counter()
    model, metadata, label = load_network(
        checkpoint, untrained=untrained, untrained_input_size=untrained_input_size
    )
    log.info(
        "network %s (input %s) loaded in %.1f s; starting runtime %s",
        label,
        metadata.input_size,
        time.perf_counter() - t0,
        runtime,
    )
    return LoadedModel(label, choose_runtime(runtime, model, metadata, threads))
