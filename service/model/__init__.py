"""The network: ResNet-18 and the Q-network, its checkpoints, preprocessing and loading.

The runtimes that run it are :mod:`service.inference.runtimes`.
"""

from service.model.checkpoint import (
    ARCHITECTURE,
    DEFAULT_CHECKPOINT,
    FORMAT,
    FORMAT_VERSION,
    CheckpointError,
    ModelMetadata,
    check_compatible,
    load_checkpoint,
    read_metadata,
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

__all__ = [
    "ARCHITECTURE",
    "CLASSES",
    "DEFAULT_CHECKPOINT",
    "FORMAT",
    "FORMAT_VERSION",
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "CheckpointError",
    "ModelMetadata",
    "QNetwork",
    "ResNet18",
    "ResNet18Trunk",
    "TrunkStateDictError",
    "check_compatible",
    "load_checkpoint",
    "preprocess",
    "read_metadata",
    "save_checkpoint",
    "untrained_model",
    "values",
]
