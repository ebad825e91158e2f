"""A linear probe of a frozen trunk: can a linear layer name the kinds in each cell?

Each cell of the trunk's output grid is one 512-d sample (its feature vector), with the
cell's kinds as its multi-label target. A logistic regression per kind (one linear layer, BCE,
features standardised by the train set's statistics) is fitted on cells of train-house frames
and scored on cells of val-house frames: average precision and ROC AUC per kind, and their
means over the kinds that both sets hold often enough. Comparing trunks this way asks what the
features make linearly available, which is what the Q-network's head gets from them.

Two controls: the same probe on each cell's colour statistics alone (colour_probe: what paint
tells), and every probe scored again on the val frames with their hues turned at random
(hue_shifted); and a probe fitted and scored on hue-turned frames (hue_free): what the
features tell of the kinds when hue tells nothing.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from sim_runner.learning.perception.frames import FrameSet
from sim_runner.learning.perception.model import Jitter, colour_matrices, to_input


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


def probe_features(
    train: tuple[np.ndarray, np.ndarray],
    tests: dict[str, tuple[np.ndarray, np.ndarray]],
    kinds: tuple[str, ...],
    min_positives: int = 20,
    seed: int = 0,
) -> dict[str, dict[str, Any]]:
    """Fit the probe on train's (features, targets) and score it on each of tests' (one
    summary each, see summarise)."""
    x_train, y_train = train
    layer, mean, std = fit_probe(x_train, y_train, seed=seed)
    out = {}
    for name, (x, y) in tests.items():
        with torch.inference_mode():
            scores = layer(torch.from_numpy(((x - mean) / std).astype(np.float32))).numpy()
        out[name] = summarise(scores, y, y_train, kinds, min_positives)
    return out


def summarise(
    scores: np.ndarray,
    y_val: np.ndarray,
    y_train: np.ndarray,
    kinds: tuple[str, ...],
    min_positives: int,
) -> dict[str, Any]:
    """AP and AUC per kind; mean_ap / mean_auc: means over the kinds with at least
    min_positives positive cells in both sets; chance_map: their mean val prevalence (what a
    probe that knows nothing scores)."""
    per_kind: dict[str, dict[str, float]] = {}
    used = []
    for k, kind in enumerate(kinds):
        n_train, n_val = int(y_train[:, k].sum()), int(y_val[:, k].sum())
        row: dict[str, float] = {"train_cells": n_train, "val_cells": n_val}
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


def colour_probe(
    train: FrameSet, val: FrameSet, min_share: float, min_positives: int = 20, seed: int = 0
) -> dict[str, Any]:
    """The same probe on each cell's colour statistics alone (colour_features): what paint
    tells of the kinds, the floor a trunk should rise above."""
    featurise = functools.partial(colour_features, grid=train.spec.grid)
    return probe_with(featurise, train, val, min_share, min_positives, seed)


def probe_with(
    features: nn.Module | Callable[[np.ndarray], np.ndarray],
    train: FrameSet,
    val: FrameSet,
    min_share: float,
    min_positives: int = 20,
    seed: int = 0,
) -> dict[str, Any]:
    """The probe of a trunk's cell features (cell_features) or of any featurise function
    (frames -> per-cell features, in cell_features' order): fitted on train's cells and
    scored on val's (the summary's keys); that same fit scored on val's frames with their hues
    turned at random ("hue_shifted": a trunk that names kinds by colour falls there); and a
    probe fitted on hue-turned train frames, scored on the hue-turned val frames ("hue_free":
    what the features tell when hue tells nothing)."""
    if isinstance(features, nn.Module):
        featurise = functools.partial(cell_features, features)
    else:
        featurise = features
    y_train, y_val = cell_targets(train, min_share), cell_targets(val, min_share)
    x_val_turned = featurise(hue_shifted(val.rgb, seed))
    tests = {"val": (featurise(val.rgb), y_val), "hue_shifted": (x_val_turned, y_val)}
    kinds = train.kinds
    natural = probe_features((featurise(train.rgb), y_train), tests, kinds, min_positives, seed)
    turned = (featurise(hue_shifted(train.rgb, seed + 1)), y_train)
    free = probe_features(turned, {"hue_free": (x_val_turned, y_val)}, kinds, min_positives, seed)
    return {
        **natural["val"],
        "hue_shifted": _brief(natural["hue_shifted"]),
        "hue_free": _brief(free["hue_free"]),
    }


#: The probe of a trunk's cell features: probe_with, by the name the trunks' callers use.
probe_trunk = probe_with


def _brief(summary: dict[str, Any]) -> dict[str, Any]:
    per_kind = {k: r["ap"] for k, r in summary["per_kind"].items() if "ap" in r}
    return {"mean_ap": summary["mean_ap"], "mean_auc": summary["mean_auc"], "ap": per_kind}


def hue_shifted(rgb: np.ndarray, seed: int = 0) -> np.ndarray:
    """(N, S, S, 3) uint8 frames, each with its hue turned by a random angle (saturation and
    brightness kept, colours clipped to the RGB cube), seeded."""
    g = torch.Generator().manual_seed(seed + 7919)
    turn = Jitter(hue_deg=180.0, saturation=0.0, brightness=0.0, contrast=0.0, flip=0.0)
    out = np.empty_like(rgb)
    for i in range(0, len(rgb), 256):
        x = torch.from_numpy(np.ascontiguousarray(rgb[i : i + 256])).float() / 255.0
        m = colour_matrices(len(x), turn, g)  # (n, 3, 3)
        y = torch.einsum("bij,bhwj->bhwi", m, x).clamp(0.0, 1.0)
        out[i : i + 256] = (y * 255.0 + 0.5).to(torch.uint8).numpy()
    return out


#: Hue bins (of OpenCV's 0-180 hue) and saturation bins of colour_features' histogram.
_HUE_BINS, _SAT_BINS = 12, 3


def colour_features(rgb: np.ndarray, grid: tuple[int, int]) -> np.ndarray:
    """(N * gh * gw, 6 + 36 + 4) per-cell colour statistics of (N, S, S, 3) uint8 frames:
    mean and std of RGB, a 12 hue x 3 saturation histogram and a 4-bin brightness histogram
    (shares of the cell's pixels), in cell_features' order."""
    n, h, w, _ = rgb.shape
    gh, gw = grid
    rows = np.round(np.linspace(0, h, gh + 1)).astype(int)
    cols = np.round(np.linspace(0, w, gw + 1)).astype(int)
    out = np.zeros((n, gh, gw, 6 + _HUE_BINS * _SAT_BINS + 4), np.float32)
    for f in range(n):
        hsv = cv2.cvtColor(np.ascontiguousarray(rgb[f]), cv2.COLOR_RGB2HSV)
        hs = (hsv[..., 0].astype(int) * _HUE_BINS // 180) * _SAT_BINS
        hs += hsv[..., 1].astype(int) * _SAT_BINS // 256
        bright = hsv[..., 2].astype(int) * 4 // 256
        for i in range(gh):
            for j in range(gw):
                sl = (slice(rows[i], rows[i + 1]), slice(cols[j], cols[j + 1]))
                px = rgb[f][sl].reshape(-1, 3).astype(np.float32) / 255.0
                hist = np.bincount(hs[sl].ravel(), minlength=_HUE_BINS * _SAT_BINS)
                vals = np.bincount(bright[sl].ravel(), minlength=4)
                out[f, i, j] = np.concatenate(
                    [px.mean(0), px.std(0), hist / len(px), vals / len(px)]
                )
    return out.reshape(n * gh * gw, -1)


def _mean(values: list[float]) -> float | None:
    return round(float(np.mean(values)), 4) if values else None
