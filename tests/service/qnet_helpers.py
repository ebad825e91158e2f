"""Helpers the model and runtime tests share: seeded inputs and a Q-network whose BatchNorm
running statistics are not their initial values."""

from __future__ import annotations

import numpy as np
import torch

from service.model import QNetwork

SMALL = (64, 64)


def random_batch(b: int, size=SMALL, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).standard_normal((b, 3, *size)).astype(np.float32)


def q_of(model: QNetwork, x: np.ndarray) -> torch.Tensor:
    with torch.no_grad():
        return model.eval()(torch.from_numpy(x))


def with_running_stats(model: QNetwork) -> QNetwork:
    # Train-mode passes move BN running stats off their (0, 1) init, so eval outputs depend on
    # buffers as well as parameters.
    model.train()
    with torch.no_grad():
        for seed in range(2):
            model(torch.from_numpy(random_batch(4, model.input_size, seed)) * 2 + 0.5)
    return model.eval()
