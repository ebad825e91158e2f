"""The runtime a name names, built on a model: what ``VLV_RUNTIME=<name>`` serves."""

from __future__ import annotations

from service.inference.runtimes.base import ModelRuntime, RuntimeBase
from service.inference.runtimes.int8 import Int8Runtime
from service.inference.runtimes.names import RUNTIMES
from service.inference.runtimes.onnx_cpu import OnnxRuntime
from service.inference.runtimes.torch_cpu import Bf16Runtime, TorchRuntime
from service.model.checkpoint import ModelMetadata
from service.model.qnetwork import QNetwork

#: Each runtime's class by its name: the names of ``names.RUNTIMES``, in its order.
RUNTIME_CLASSES: dict[str, type[RuntimeBase]] = {
    cls.name: cls for cls in (TorchRuntime, OnnxRuntime, Bf16Runtime, Int8Runtime)
}


def make_runtime(
    name: str, model: QNetwork, metadata: ModelMetadata, threads: int | None = None
) -> ModelRuntime:
    """Build the runtime called name (one of RUNTIMES) for model; it has run one warm-up pass.

    Raises ``ValueError`` for a name that is no runtime ("auto" included: that is a choice
    among them, :func:`service.inference.runtimes.choice.choose_runtime`) and
    ``RuntimeUnavailableError`` where the runtime's optional dependency is missing.
    """
    cls = RUNTIME_CLASSES.get(name)
    if cls is None:
        raise ValueError(f"unknown model runtime {name!r}; choose one of {', '.join(RUNTIMES)}")
    return cls(model, metadata, threads)
