"""The INT8 runtime: ONNX Runtime's static quantization, with activation ranges measured on
validation panoramas (what ONNX Runtime calls calibration).

The exported fp32 graph is quantized once, at construction: weights per output channel to
int8, activations per tensor to uint8 with ranges (min/max) observed on the first
``RANGE_PANORAMAS`` panoramas of the runtime panoramas file, in ONNX Runtime's operator
format (QLinearConv). The first convolution and the head (the 3x3 conv and the three fully
connected layers) stay fp32: they cost little and carry the most error. Where the CPU lacks
VNNI, weights use 7 bits (``reduce_range``) so the 8-bit products cannot saturate.

Whether INT8 is close enough to serve is the decision check's call
(:mod:`service.inference.runtimes.decisions`): ``auto`` serves it only if it passes.
"""

from __future__ import annotations

import contextlib
import logging
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from service.inference.runtimes.agreement import DEFAULT_PANORAMAS, load_panoramas
from service.inference.runtimes.base import RuntimeBase, RuntimeUnavailableError
from service.inference.runtimes.cpu import cpu_info
from service.inference.runtimes.onnx_cpu import export_onnx, onnx_session
from service.model.checkpoint import ModelMetadata
from service.model.preprocess import preprocess
from service.model.qnetwork import QNetwork

#: Panoramas (12 views each) whose activations set the quantization ranges; the agreement
#: check uses the others.
RANGE_PANORAMAS = 8
RANGE_BATCH = 24


class Int8Runtime(RuntimeBase):
    """The Q-network quantized to INT8 (see the module doc) on onnxruntime's CPU EP.

    range_images: (N, h, w, 3) uint8 RGB images (any size); None: the views of the first
    RANGE_PANORAMAS panoramas of the shipped runtime panoramas.
    """

    name = "int8"

    def __init__(
        self,
        model: QNetwork,
        metadata: ModelMetadata,
        threads: int | None = None,
        range_images: np.ndarray | None = None,
    ) -> None:
        self._range_images = range_images
        self.reduce_range = not cpu_info().vnni
        super().__init__(model, metadata, threads)

    def _build(self, model: QNetwork, threads: int | None) -> None:
        images = self._range_images
        if images is None:
            panoramas = load_panoramas(DEFAULT_PANORAMAS)[:RANGE_PANORAMAS]
            images = panoramas.reshape(-1, *panoramas.shape[2:])
        m = self.metadata
        batch = preprocess(list(images), m.input_size, m.mean, m.std)
        self._session = onnx_session(
            quantize(export_onnx(model, m.input_size), batch, self.reduce_range), threads
        )
        self._input = self._session.get_inputs()[0].name
        self._range_images = None  # the images are not needed again

    def _forward(self, batch: np.ndarray) -> np.ndarray:
        (q,) = self._session.run(None, {self._input: batch})
        return q


def quantize(fp32_model: bytes, range_images: np.ndarray, reduce_range: bool) -> bytes:
    """The serialized INT8 model of a serialized fp32 QNetwork graph, its activation ranges
    measured on the (N, 3, h, w) float32 normalised batch."""
    try:  # optional dependencies: imported where the INT8 runtime is built
        import onnx
        from onnxruntime.quantization import (
            CalibrationDataReader,
            QuantFormat,
            QuantType,
            quantize_static,
        )
    except ImportError as exc:
        raise RuntimeUnavailableError(
            "the 'int8' runtime needs onnxruntime and onnx (pip install onnxruntime onnx)"
        ) from exc
    if len(range_images) == 0:
        raise ValueError(
            "INT8 quantization needs at least one image to measure activation ranges on"
        )
    graph = onnx.load_from_string(fp32_model)
    _inline_shared_initializers(graph.graph)
    fp32_model = graph.SerializeToString()
    convs = [n.name for n in graph.graph.node if n.op_type == "Conv"]
    # The trunk's convolutions but its first; the head's conv and the Gemms stay fp32.
    trunk = [name for name in convs if name.startswith("/trunk/")][1:]

    class Batches(CalibrationDataReader):
        def __init__(self) -> None:
            self._it = (
                {"image": range_images[i : i + RANGE_BATCH]}
                for i in range(0, len(range_images), RANGE_BATCH)
            )

        def get_next(self) -> dict[str, np.ndarray] | None:
            return next(self._it, None)

    with tempfile.TemporaryDirectory(prefix="vlv-int8-") as tmp, _quiet_quantizer():
        src, dst = Path(tmp, "fp32.onnx"), Path(tmp, "int8.onnx")
        src.write_bytes(fp32_model)
        quantize_static(
            str(src),
            str(dst),
            Batches(),
            quant_format=QuantFormat.QOperator,
            per_channel=True,
            reduce_range=reduce_range,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
            nodes_to_quantize=trunk,
        )
        return dst.read_bytes()


def _inline_shared_initializers(graph: Any) -> None:
    """The exporter shares equal constants (an untrained network's zero biases) through
    Identity nodes; the quantizer wants each conv's bias as an initializer of its own."""
    from onnx import numpy_helper  # installed: quantize imported onnx before calling this

    initializers = {i.name: i for i in graph.initializer}
    for node in list(graph.node):
        if node.op_type == "Identity" and node.input[0] in initializers:
            array = numpy_helper.to_array(initializers[node.input[0]])
            graph.initializer.append(numpy_helper.from_array(array, node.output[0]))
            graph.node.remove(node)


@contextlib.contextmanager
def _quiet_quantizer() -> Iterator[None]:
    """The quantizer logs advice (pre-processing, unquantized shape tensors) on the root
    logger at WARNING; none of it is the server's business. Only its own records are
    dropped (a filter on the root logger sees what is logged on root, not what propagates)."""

    def not_quantizer(record: logging.LogRecord) -> bool:
        return "onnxruntime" not in record.pathname or record.levelno >= logging.ERROR

    root = logging.getLogger()
    root.addFilter(not_quantizer)
    try:
        yield
    finally:
        root.removeFilter(not_quantizer)
