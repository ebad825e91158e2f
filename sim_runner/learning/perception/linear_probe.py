"""A linear probe of a frozen trunk: can a linear layer name the kinds in each cell?

Each cell of the trunk's output grid is one 512-d sample (its feature vector), with the
cell's kinds as its multi-label target. A logistic regression per kind (one linear layer, BCE,
features standardised by the train set's statistics) is fitted on cells of train-house frames
and scored on cells of val-house frames: average precision and ROC AUC per kind, and their
means over the kinds that both sets hold often enough. Comparing trunks this way asks what the
features make linearly available, which is what the Q-network's head gets from them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from sim_runner.learning.perception.frames import FrameSet
from sim_runner.learning.perception.model import to_input


@torch.inference_mode()
def cell_features(trunk: nn.Module, rgb: np.ndarray, batch_size: int = 128) -> np.ndarray:
    """(N * gh * gw, 512) float32: the trunk's (eval mode) feature of every cell of every frame
    of rgb (N, S, S, 3) uint8, frame-major then row-major over the grid."""
    trunk.eval()
    parts = []
    for i in range(0, len(rgb), batch_size):
        f = trunk(to_input(torch.from_numpy(np.ascontiguousarray(rgb[i : i + batch_size]))))
        parts.append(f.permute(0, 2, 3, 1).reshape(-1, f.shape[1]).numpy())
    return np.concatenate(parts)


def cell_targets(frames: FrameSet, min_share: float) -> np.ndarray:
    """(N * gh * gw, K) float32 0/1, in cell_features' order."""
    labels = frames.labels(min_share)  # (N, K, gh, gw)
    return labels.transpose(0, 2, 3, 1).reshape(-1, labels.shape[1])


def average_precision(scores: np.ndarray, labels: np.ndarray) -> float:
    """Mean over the positives of the precision at their rank (scores high to low); nan when
    there is no positive."""
    pos = np.asarray(labels) > 0.5
    if not pos.any():
        return math.nan
    order = np.argsort(-np.asarray(scores), kind="mergesort")
    hits = pos[order]
    precision = np.cumsum(hits) / np.arange(1, len(hits) + 1)
    return float(precision[hits].mean())


def roc_auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """The chance that a random positive scores above a random negative (ties count half);
    nan when either is absent."""
    scores = np.asarray(scores, np.float64)
    pos = np.asarray(labels) > 0.5
    n_pos, n_neg = int(pos.sum()), int((~pos).sum())
    if n_pos == 0 or n_neg == 0:
        return math.nan
    _, inverse, counts = np.unique(scores, return_inverse=True, return_counts=True)
    # Mid-ranks: a tie group of c values starting after r smaller ones has rank r + (c + 1) / 2.
    starts = np.cumsum(counts) - counts
    ranks = (starts + (counts + 1) / 2.0)[inverse]
    return float((ranks[pos].sum() - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))


def fit_probe(
    x: np.ndarray,
    y: np.ndarray,
    steps: int = 400,
    lr: float = 0.02,
    weight_decay: float = 1e-3,
    seed: int = 0,
) -> tuple[nn.Linear, np.ndarray, np.ndarray]:
    """Logistic regression of y (M, K) on x (M, D): full-batch Adam on BCE with an L2 penalty.
    Returns (layer, mean, std), the layer taking (x - mean) / std."""
    mean = x.mean(axis=0)
    std = x.std(axis=0) + 1e-6
    xt = torch.from_numpy(((x - mean) / std).astype(np.float32))
    yt = torch.from_numpy(y.astype(np.float32))
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        layer = nn.Linear(x.shape[1], y.shape[1])
    opt = torch.optim.Adam(layer.parameters(), lr=lr)
    for _ in range(steps):
        loss = F.binary_cross_entropy_with_logits(layer(xt), yt)
        loss = loss + weight_decay * layer.weight.square().sum() / y.shape[1]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return layer, mean, std


def probe_trunk(
    trunk: nn.Module,
    train: FrameSet,
    val: FrameSet,
    min_share: float,
    min_positives: int = 20,
    seed: int = 0,
) -> dict[str, Any]:
    """Fit the probe on train's cells, score it on val's. mean_ap / mean_auc: means over the
    kinds with at least min_positives positive cells in each set; chance_map: their mean val
    prevalence (what a probe that knows nothing scores)."""
    x_train, y_train = cell_features(trunk, train.rgb), cell_targets(train, min_share)
    x_val, y_val = cell_features(trunk, val.rgb), cell_targets(val, min_share)
    layer, mean, std = fit_probe(x_train, y_train, seed=seed)
    with torch.inference_mode():
        scores = layer(torch.from_numpy(((x_val - mean) / std).astype(np.float32))).numpy()
    per_kind: dict[str, dict[str, float]] = {}
    used = []
    for k, kind in enumerate(train.kinds):
        n_train, n_val = int(y_train[:, k].sum()), int(y_val[:, k].sum())
        row = {"train_cells": n_train, "val_cells": n_val}
        if n_train >= min_positives and n_val >= min_positives:
            row["ap"] = round(average_precision(scores[:, k], y_val[:, k]), 4)
            row["auc"] = round(roc_auc(scores[:, k], y_val[:, k]), 4)
            row["prevalence"] = round(n_val / len(y_val), 4)
            used.append(kind)
        per_kind[kind] = row
    scored = [per_kind[k] for k in used]
    return {
        "mean_ap": _mean([r["ap"] for r in scored]),
        "mean_auc": _mean([r["auc"] for r in scored]),
        "chance_map": _mean([r["prevalence"] for r in scored]),
        "kinds_scored": used,
        "train_cells": len(y_train),
        "val_cells": len(y_val),
        "per_kind": per_kind,
    }


def _mean(values: list[float]) -> float | None:
    return round(float(np.mean(values)), 4) if values else None
