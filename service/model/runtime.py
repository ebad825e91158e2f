"""The model runtime seam: a normalised batch in, Q-values out.

Four runtimes: fp32 torch (the reference), fp32 ONNX Runtime, bf16 torch and INT8 ONNX Runtime
(:mod:`service.model.int8`); ``auto`` (:mod:`service.model.autoselect`) measures them and picks.
The server's batcher calls ``predict`` from one worker thread; each runtime also serialises
calls with a lock so a second caller waits instead of corrupting shared state. Nothing is traced
or compiled per call: the ONNX graph is exported once, at construction.
"""

from __future__ import annotations

import copy
import io
import threading
import warnings
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
import torch

from service.model.checkpoint import ModelMetadata, check_compatible
from service.model.qnetwork import QNetwork

if TYPE_CHECKING:
    from service.model.autoselect import Selection

RUNTIMES = ("torch", "onnx", "bf16", "int8")
#: bf16 computes in one of two ways (both measured in benchmarks/bench_value.py).
BF16_MODES = ("weights", "autocast")


class RuntimeUnavailableError(ImportError):
    """The requested runtime's optional dependency is not installed."""


@runtime_checkable
class ModelRuntime(Protocol):
    """Runs the Q-network: predict (B, 3, h, w) float32 normalised -> q (B, 5, 3) float32."""

    name: str
    metadata: ModelMetadata

    def predict(self, batch: np.ndarray) -> np.ndarray: ...


class _Runtime:
    """What every runtime does around its own forward pass.

    At construction: check the model against its metadata, build (``_build``), run one warm-up
    pass so the first request pays no lazy set-up. ``predict`` checks the batch, answers an
    empty one without running, and serialises calls with a lock.
    """

    name = "base"
    #: How ``auto`` chose this runtime (set by select_runtime's caller); None where named.
    selection: Selection | None = None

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


class TorchRuntime(_Runtime):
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


class OnnxRuntime(_Runtime):
    """The Q-network exported once to ONNX (in memory, dynamic batch) on onnxruntime's CPU EP.

    threads, if given, is onnxruntime's intra-op thread count for this session only.
    """

    name = "onnx"

    def _build(self, model: QNetwork, threads: int | None) -> None:
        self._session = onnx_session(export_onnx(model, self.metadata.input_size), threads)
        self._input = self._session.get_inputs()[0].name

    def _forward(self, batch: np.ndarray) -> np.ndarray:
        (q,) = self._session.run(None, {self._input: batch})
        return q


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


def make_runtime(
    name: str, model: QNetwork, metadata: ModelMetadata, threads: int | None = None
) -> ModelRuntime:
    """Build the runtime called name (one of RUNTIMES) for model."""
    if name == "torch":
        return TorchRuntime(model, metadata, threads)
    if name == "onnx":
        return OnnxRuntime(model, metadata, threads)
    if name == "bf16":
        return Bf16Runtime(model, metadata, threads)
    if name == "int8":
        from service.model.int8 import Int8Runtime  # onnxruntime's quantizer: loaded on demand

        return Int8Runtime(model, metadata, threads)
    raise ValueError(f"unknown model runtime {name!r}; choose one of {', '.join(RUNTIMES)}")


def onnx_session(model_bytes: bytes, threads: int | None) -> Any:
    """An onnxruntime CPU session on a serialized model, all graph optimisations on."""
    try:
        import onnxruntime as ort
    except ImportError as exc:
        raise RuntimeUnavailableError(
            "the 'onnx' and 'int8' runtimes need onnxruntime (pip install onnxruntime onnx)"
        ) from exc
    options = ort.SessionOptions()
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    if threads is not None:
        options.intra_op_num_threads = threads
    return ort.InferenceSession(model_bytes, options, providers=["CPUExecutionProvider"])


def export_onnx(model: QNetwork, input_size: tuple[int, int]) -> bytes:
    """The model as a serialized ONNX graph (opset 17, dynamic batch; input "image")."""
    model = copy.deepcopy(model).cpu().eval().to(memory_format=torch.contiguous_format)
    buffer = io.BytesIO()
    with warnings.catch_warnings():
        # The TorchScript exporter is deprecated in favour of the dynamo one, which needs
        # onnxscript (not a dependency); the legacy path is exact for this plain CNN.
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            model,
            (torch.zeros(2, 3, *input_size),),
            buffer,
            dynamo=False,
            input_names=["image"],
            output_names=["q"],
            dynamic_axes={"image": {0: "batch"}, "q": {0: "batch"}},
            opset_version=17,
            do_constant_folding=True,
        )
    return buffer.getvalue()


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
