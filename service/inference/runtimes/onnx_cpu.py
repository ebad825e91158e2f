"""The fp32 ONNX Runtime runtime: the Q-network exported once to ONNX and run on onnxruntime's
CPU execution provider; the export and the session are shared with the INT8 runtime."""

from __future__ import annotations

import copy
import io
import warnings
from typing import Any

import numpy as np
import torch

from service.inference.runtimes.base import RuntimeBase, RuntimeUnavailableError
from service.model.qnetwork import QNetwork


class OnnxRuntime(RuntimeBase):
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


def onnx_session(model_bytes: bytes, threads: int | None) -> Any:
    """An onnxruntime CPU session on a serialized model, all graph optimisations on."""
    try:  # an optional dependency: imported where a runtime needs it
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
