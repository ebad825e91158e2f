"""The value function as the server uses it: ``predict(images) -> q`` behind the batcher."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Sequence

import numpy as np

from service.config import Settings
from service.inference.batching import Admission, DynamicBatcher
from service.inference.loading import LoadedModel, load_runtime
from service.inference.runtimes.auto import Selection
from service.inference.runtimes.base import ModelRuntime
from service.memory import release_memory
from service.model.checkpoint import ModelMetadata
from service.model.preprocess import preprocess
from service.telemetry import Metrics

log = logging.getLogger("service")


class ValueModel:
    """Scores RGB images: (N, H, W, 3) uint8 -> q-values (N, classes, actions) float32.

    Preprocessing runs on the caller's thread pool, forward passes go through the shared
    dynamic batcher, so concurrent requests are merged.
    """

    def __init__(self, loaded: LoadedModel, batcher: DynamicBatcher) -> None:
        self.loaded = loaded
        self.batcher = batcher

    @property
    def runtime(self) -> ModelRuntime:
        return self.loaded.runtime

    @property
    def checkpoint(self) -> str:
        """The served network's label: its checkpoint's path, or "untrained"."""
        return self.loaded.label

    @property
    def selection(self) -> Selection | None:
        """What ``auto`` measured and why it chose the runtime; None where it was named."""
        return self.loaded.selection

    @property
    def metadata(self) -> ModelMetadata:
        return self.loaded.metadata

    def prepare(self, images: Sequence[np.ndarray]) -> np.ndarray:
        """RGB uint8 images -> the network's (N, 3, h, w) float32 input."""
        m = self.metadata
        return preprocess(images, tuple(m.input_size), m.mean, m.std)

    async def predict(
        self,
        images: Sequence[np.ndarray],
        deadline: float | None = None,
        admission: Admission | None = None,
    ) -> np.ndarray:
        """(N, classes, actions) q-values for N RGB images, in order; deadline and admission
        as the batcher's ``submit`` takes them (Overloaded when the queue would keep them
        past the deadline)."""
        batch = await asyncio.to_thread(self.prepare, images)
        return await self.batcher.submit(batch, deadline, admission)


def runtime_from_settings(settings: Settings) -> LoadedModel:
    """The model the settings ask for (``VLV_CHECKPOINT``, ``VLV_UNTRAINED``), on their
    runtime (``VLV_RUNTIME``)."""
    return load_runtime(
        settings.checkpoint,
        untrained=settings.untrained,
        untrained_input_size=settings.untrained_input_size,
        runtime=settings.runtime,
        threads=settings.torch_threads,
    )


def build_value_model(settings: Settings, metrics: Metrics) -> ValueModel:
    """Load the model and wire its batcher to the metrics (the batcher is started separately)."""
    loaded = runtime_from_settings(settings)

    def on_batch(images: int, requests: int, seconds: float) -> None:
        metrics.batch_size.observe(images)
        metrics.batch_requests.observe(requests)
        metrics.forward_seconds.observe(seconds)
        metrics.images.inc(images)

    batcher = DynamicBatcher(
        loaded.runtime.predict,
        max_batch_size=settings.max_batch_size,
        max_wait_s=settings.max_wait_ms / 1000.0,
        enabled=settings.batching,
        on_batch=on_batch,
        on_queue=metrics.queue_depth.set,
        on_idle=release_memory,
        max_queued=settings.max_queued_images,
    )
    return ValueModel(loaded, batcher)
