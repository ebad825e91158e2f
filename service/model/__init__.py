"""The value model: the Q-network, its checkpoints, preprocessing and runtimes."""

from service.model.checkpoint import (
    ARCHITECTURE,
    DEFAULT_CHECKPOINT,
    FORMAT,
    FORMAT_VERSION,
    CheckpointError,
    ModelMetadata,
    check_compatible,
    load_checkpoint,
    save_checkpoint,
    untrained_model,
)
from service.model.preprocess import preprocess
from service.model.qnetwork import (
    CLASSES,
    IMAGENET_MEAN,
    IMAGENET_STD,
    QNetwork,
    TrunkStateDictError,
    values,
)
from service.model.resnet import ResNet18, ResNet18Trunk
from service.model.runtime import (
    RUNTIMES,
    ModelRuntime,
    OnnxRuntime,
    RuntimeUnavailableError,
    TorchRuntime,
    make_runtime,
)

__all__ = [
    "ARCHITECTURE",
    "CLASSES",
    "DEFAULT_CHECKPOINT",
    "FORMAT",
    "FORMAT_VERSION",
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "RUNTIMES",
    "CheckpointError",
    "ModelMetadata",
    "ModelRuntime",
    "OnnxRuntime",
    "QNetwork",
    "ResNet18",
    "ResNet18Trunk",
    "RuntimeUnavailableError",
    "TorchRuntime",
    "TrunkStateDictError",
    "check_compatible",
    "load_checkpoint",
    "make_runtime",
    "preprocess",
    "save_checkpoint",
    "untrained_model",
    "values",
]
