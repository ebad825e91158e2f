"""The torch runtimes on the CPU: fp32, the reference every other runtime is checked against,
and bf16, fast only where the CPU computes bfloat16 natively (:mod:`.cpu`)."""

from __future__ import annotations

import copy

import numpy as np
import torch

from service.inference.runtimes.base import RuntimeBase
from service.model.checkpoint import ModelMetadata
from service.model.qnetwork import QNetwork

#: bf16 computes in one of two ways (both measured in benchmarks/bench_runtimes.py).
BF16_MODES = ("weights", "autocast")


class TorchRuntime(RuntimeBase):
    """The Q-network in eval mode under torch.inference_mode, channels_last on the CPU.

    threads, if given, sets torch's intra-op thread count, which is process-wide.
    """

    name = "torch"

    def _build(self, model: QNetwork, threads: int | None) -> None:
        if threads is not None:
            torch.set_num_threads(threads)
        # A private copy: eval() and channels_last must not change the caller's (maybe
        # training) model, and the caller's later updates must not leak into serving.
        self._model = copy.deepcopy(model).cpu().eval().to(memory_format=torch.channels_last)

    def _forward(self, batch: np.ndarray) -> np.ndarray:
        if not batch.flags.writeable:  # torch.from_numpy warns on read-only memory
            batch = batch.copy()
        x = torch.from_numpy(batch).contiguous(memory_format=torch.channels_last)
        with torch.inference_mode():
            return self._model(x).numpy()


class Bf16Runtime(TorchRuntime):
    """The Q-network in bfloat16 on the CPU: fast where it has AMX or AVX-512-BF16, emulated
    (several times slower than fp32) elsewhere; ``auto`` picks it only where it is native.

    mode "weights": a bf16 copy of the weights, channels_last, the input cast to bf16;
    mode "autocast": fp32 weights under torch.autocast (oneDNN casts per layer).
    """

    name = "bf16"

    def __init__(
        self,
        model: QNetwork,
        metadata: ModelMetadata,
        threads: int | None = None,
        mode: str = "weights",
    ) -> None:
        if mode not in BF16_MODES:
            raise ValueError(f"unknown bf16 mode {mode!r}; choose one of {', '.join(BF16_MODES)}")
        self.mode = mode
        super().__init__(model, metadata, threads)

    def _build(self, model: QNetwork, threads: int | None) -> None:
        super()._build(model, threads)
        if self.mode == "weights":
            self._model = self._model.to(torch.bfloat16)

    def _forward(self, batch: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(batch).contiguous(memory_format=torch.channels_last)
        with torch.inference_mode():
            if self.mode == "weights":
                return self._model(x.to(torch.bfloat16)).float().numpy()
            with torch.autocast("cpu", dtype=torch.bfloat16):
                return self._model(x).float().numpy()
