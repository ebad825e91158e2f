"""The model runtime seam: a normalised batch in, Q-values out.

Four runtimes implement it: fp32 torch (the reference) and bf16 torch
(:mod:`~service.inference.runtimes.torch_cpu`), fp32 ONNX Runtime
(:mod:`~service.inference.runtimes.onnx_cpu`) and INT8 ONNX Runtime
(:mod:`~service.inference.runtimes.int8`); ``auto`` (:mod:`~service.inference.runtimes.auto`)
measures them and picks. The server's batcher calls ``predict`` from one worker thread; each
runtime also serialises calls with a lock so a second caller waits instead of corrupting shared
state. Nothing is traced or compiled per call: an ONNX graph is exported once, at construction.
"""

from __future__ import annotations

import threading
from typing import Protocol, runtime_checkable

import numpy as np

from service.model.checkpoint import ModelMetadata, check_compatible
from service.model.qnetwork import QNetwork


class RuntimeUnavailableError(ImportError):
    """The requested runtime's optional dependency is not installed."""


@runtime_checkable
class ModelRuntime(Protocol):
    """Runs the Q-network: predict (B, 3, h, w) float32 normalised -> q (B, 5, 3) float32."""

    name: str
    metadata: ModelMetadata

    def predict(self, batch: np.ndarray) -> np.ndarray: ...


class RuntimeBase:
    """What every runtime does around its own forward pass.

    At construction: check the model against its metadata, build (``_build``), run one warm-up
    pass so the first request pays no lazy set-up. ``predict`` checks the batch, answers an
    empty one without running, and serialises calls with a lock.
    """

    name = "base"

    def __init__(
        self, model: QNetwork, metadata: ModelMetadata, threads: int | None = None
    ) -> None:
        check_compatible(model, metadata)
        self.metadata = metadata
        self._lock = threading.Lock()
        self._build(model, threads)
        self.predict(np.zeros((1, 3, *metadata.input_size), np.float32))

    def _build(self, model: QNetwork, threads: int | None) -> None:
        raise NotImplementedError

    def _forward(self, batch: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def predict(self, batch: np.ndarray) -> np.ndarray:
        """q-values: (B, 3, h, w) float32 normalised -> (B, 5, 3) float32."""
        batch = _check_batch(batch, self.metadata)
        if len(batch) == 0:
            return _empty(self.metadata)
        with self._lock:
            return self._forward(batch)


def _check_batch(batch: np.ndarray, metadata: ModelMetadata) -> np.ndarray:
    batch = np.ascontiguousarray(batch, dtype=np.float32)
    expected = (3, *metadata.input_size)
    if batch.ndim != 4 or batch.shape[1:] != expected:
        raise ValueError(
            f"expected a batch of shape (B, {', '.join(map(str, expected))}), got {batch.shape}"
        )
    return batch


def _empty(metadata: ModelMetadata) -> np.ndarray:
    return np.zeros((0, len(metadata.classes), len(metadata.actions)), np.float32)
