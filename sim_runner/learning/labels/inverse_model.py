"""The inverse model: which action turned one frame into the next (seed S2.4 item 1).

Videos have no actions; a small network trained on a few frames with true actions (E_train
"active frames") labels every (before, after) pair of the tours with a pseudo-action. It sees
the frozen trunk's feature maps of both frames (sim_runner.learning.training.features), never
pixels: concat -> conv 1x1 (256) -> conv 3x3 (256) -> conv 3x3 (64) -> FC 128 -> dropout 0.5
-> FC 3.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from client.vocabulary import MOVE_ACTIONS
from service.model.resnet import TRUNK_CHANNELS
from sim_runner.learning.formats import check_format, config_from_dict, config_to_dict

INVERSE_FORMAT = "vlv-inverse"
INVERSE_VERSION = 1


class InverseModel(nn.Module):
    """Action logits from two trunk feature maps.

    forward: f0, f1 (B, C, fh, fw) float32 or float16, (C, fh, fw) == feature_shape
    -> logits (B, 3) in MOVE_ACTIONS order (move_forward, turn_left, turn_right).
    """

    def __init__(self, feature_shape: tuple[int, int, int] = (TRUNK_CHANNELS, 3, 3)) -> None:
        super().__init__()
        c, fh, fw = (int(s) for s in feature_shape)
        if min(c, fh, fw) < 1:
            raise ValueError(f"feature_shape must be positive (C, fh, fw), got {feature_shape!r}")
        self.feature_shape = (c, fh, fw)
        self.conv1 = nn.Conv2d(2 * c, 256, kernel_size=1)
        self.conv2 = nn.Conv2d(256, 256, kernel_size=3, padding=1)
        self.conv3 = nn.Conv2d(256, 64, kernel_size=3, padding=1)
        self.fc1 = nn.Linear(64 * fh * fw, 128)
        self.dropout = nn.Dropout(0.5)
        self.fc2 = nn.Linear(128, len(MOVE_ACTIONS))

    def forward(self, f0: torch.Tensor, f1: torch.Tensor) -> torch.Tensor:
        for f in (f0, f1):
            if tuple(f.shape[1:]) != self.feature_shape:
                raise ValueError(
                    f"expected features of shape (B, {self.feature_shape}), got {tuple(f.shape)}"
                )
        x = torch.cat([f0.float(), f1.float()], dim=1)  # (B, 2C, fh, fw)
        x = torch.relu(self.conv1(x))  # (B, 256, fh, fw)
        x = torch.relu(self.conv2(x))  # (B, 256, fh, fw)
        x = torch.relu(self.conv3(x))  # (B, 64, fh, fw)
        x = torch.relu(self.fc1(x.flatten(1)))  # (B, 128)
        return self.fc2(self.dropout(x))  # (B, 3)


@dataclass(frozen=True)
class InverseConfig:
    """Training options (the paper's optimiser: Adam 1e-4, betas (0.9, 0.999)).

    epochs passes over the training pairs, or exactly `steps` minibatches when steps is set;
    class_balanced weights the cross-entropy by inverse action frequency (tours are mostly
    forward moves, and an unweighted model learns "always forward" first); holdout_fraction of
    the TOURS (not pairs: consecutive pairs of one tour are near duplicates) is held out;
    views: which views' (n, v) -> (n + 1, v) pairs train (front only by default: active frames
    are the agent's own camera).
    """

    lr: float = 1e-4
    betas: tuple[float, float] = (0.9, 0.999)
    weight_decay: float = 0.0
    batch_size: int = 64
    epochs: int = 10
    steps: int | None = None
    class_balanced: bool = True
    holdout_fraction: float = 0.15
    seed: int = 0
    views: tuple[int, ...] = (0,)

    def __post_init__(self) -> None:
        if self.lr <= 0:
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if self.batch_size < 1 or self.epochs < 1:
            raise ValueError("batch_size and epochs must be >= 1")
        if self.steps is not None and self.steps < 1:
            raise ValueError(f"steps must be >= 1 or None, got {self.steps}")
        if not 0.0 <= self.holdout_fraction < 1.0:
            raise ValueError(f"holdout_fraction must be in [0, 1), got {self.holdout_fraction}")
        if not self.views or min(self.views) < 0:
            raise ValueError(f"views must be a non-empty tuple of view indices, got {self.views}")

    def to_dict(self) -> dict[str, Any]:
        return config_to_dict(self, ("betas", "views"))

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> InverseConfig:
        return config_from_dict(cls, d, ("betas", "views"))


def _pairs(action: np.ndarray, views: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(n, v) of every pair (n, v) -> (n + 1, v) with a true action, time-major."""
    action = np.asarray(action)
    if len(action) and action[-1] != -1:
        raise ValueError("the last step must end a tour (action -1)")
    steps = np.flatnonzero(action != -1)
    n = np.repeat(steps, len(views))
    v = np.tile(np.asarray(views, dtype=np.int64), len(steps))
    return n, v


def _gather(features: np.ndarray, n: np.ndarray, v: np.ndarray) -> torch.Tensor:
    # Fancy indexing reads only these rows, also from a memmap.
    return torch.from_numpy(np.ascontiguousarray(features[n, v]))


@torch.no_grad()
def _predict(
    model: InverseModel, features: np.ndarray, n: np.ndarray, v: np.ndarray, batch_size: int
) -> np.ndarray:
    """Argmax actions (len(n),) int64 of the pairs (n, v) -> (n + 1, v), in eval mode."""
    was_training = model.training
    model.eval()
    out = np.empty(len(n), dtype=np.int64)
    try:
        for s in range(0, len(n), batch_size):
            nb, vb = n[s : s + batch_size], v[s : s + batch_size]
            logits = model(_gather(features, nb, vb), _gather(features, nb + 1, vb))
            out[s : s + len(nb)] = logits.argmax(dim=1).numpy()
    finally:
        model.train(was_training)
    return out


def _split_tours(tour: np.ndarray, fraction: float, seed: int) -> np.ndarray:
    """Held-out mask over pairs: a seeded random `fraction` of the tours, at least one each side
    when there are two or more tours and fraction > 0."""
    ids = np.unique(tour)
    k = round(fraction * len(ids))
    if fraction > 0 and len(ids) >= 2:
        k = min(max(k, 1), len(ids) - 1)
    held = np.random.default_rng(seed).permutation(ids)[:k]
    return np.isin(tour, held)


def _confusion(true: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """(3, 3) int64 counts, rows true action, columns predicted, MOVE_ACTIONS order."""
    k = len(MOVE_ACTIONS)
    return np.bincount(true * k + pred, minlength=k * k).reshape(k, k)


@dataclass(frozen=True)
class _TrainingPairs:
    """The true-action pairs (n, v) -> (n + 1, v) of a training run, with their action label
    and tour, the train / held-out split (indices into the pairs), the training pairs' action
    counts and the cross-entropy's class weights."""

    n: np.ndarray
    v: np.ndarray
    label: np.ndarray
    tour: np.ndarray
    train_idx: np.ndarray
    held_idx: np.ndarray
    counts: np.ndarray
    weight: np.ndarray


def _training_pairs(features: np.ndarray, tours: Any, config: InverseConfig) -> _TrainingPairs:
    """The pairs train_inverse trains and evaluates on; ValueError when features and tours
    disagree or there is nothing to train on."""
    action = np.asarray(tours.action)
    if features.shape[0] != len(action):
        raise ValueError(f"features have {features.shape[0]} steps, tours {len(action)}")
    if max(config.views) >= features.shape[1]:
        raise ValueError(f"views {config.views} out of range of {features.shape[1]} views")
    n, v = _pairs(action, config.views)
    if len(n) == 0:
        raise ValueError("no pairs with a true action to train on")
    label = action[n].astype(np.int64)
    pair_tour = np.asarray(tours.tour)[n]
    held = _split_tours(pair_tour, config.holdout_fraction, config.seed)
    train_idx, held_idx = np.flatnonzero(~held), np.flatnonzero(held)
    k = len(MOVE_ACTIONS)
    counts = np.bincount(label[train_idx], minlength=k)
    if config.class_balanced:
        weight = np.where(counts > 0, counts.sum() / (k * np.maximum(counts, 1)), 0.0)
    else:
        weight = np.ones(k)
    return _TrainingPairs(n, v, label, pair_tour, train_idx, held_idx, counts, weight)


def train_inverse(
    features: np.ndarray, tours: Any, config: InverseConfig, progress: bool = True
) -> tuple[InverseModel, dict[str, Any]]:
    """Train the inverse model on the true-action pairs of tours -> (model in eval mode, report).

    features: (N, V, C, fh, fw) float16/float32 (a memmap is fine: minibatches are gathered by
    index); tours: reads `action` (N,) and `tour` (N,). Report: pair and tour counts, held-out
    accuracy overall / per action / balanced, the held-out confusion matrix (rows true), train
    accuracy (eval mode), loss at the start and end, wall time, steps/s. Deterministic for
    config.seed on CPU.
    """
    t0 = time.perf_counter()
    pairs = _training_pairs(features, tours, config)
    per_epoch = math.ceil(len(pairs.train_idx) / config.batch_size)
    total = config.steps if config.steps is not None else config.epochs * per_epoch
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(config.seed)
        model = InverseModel(tuple(features.shape[2:]))
        t_train = time.perf_counter()
        losses = _fit(model, features, pairs, config, total, progress)
        train_s = time.perf_counter() - t_train
    model.eval()
    report = _evaluate(model, features, pairs, losses, per_epoch)
    report["wall_s"] = time.perf_counter() - t0
    report["steps_per_s"] = total / max(train_s, 1e-9)
    return model, report


def _fit(
    model: InverseModel,
    features: np.ndarray,
    pairs: _TrainingPairs,
    config: InverseConfig,
    total: int,
    progress: bool,
) -> np.ndarray:
    """`total` Adam steps of the weighted cross-entropy on minibatches of the training pairs,
    in a seeded random order per pass; the loss of every step. train_inverse runs it under a
    forked, seeded torch RNG (dropout draws from it)."""
    optimizer = torch.optim.Adam(
        model.parameters(), lr=config.lr, betas=config.betas, weight_decay=config.weight_decay
    )
    loss_fn = nn.CrossEntropyLoss(weight=torch.tensor(pairs.weight, dtype=torch.float32))
    generator = torch.Generator().manual_seed(config.seed)
    train_idx, n, v = pairs.train_idx, pairs.n, pairs.v
    losses = np.empty(total)
    labels_t = torch.from_numpy(pairs.label)
    model.train()
    bar = tqdm(total=total, desc="inverse", unit="step", disable=not progress)
    order = torch.empty(0, dtype=torch.int64)
    pos = correct = seen = 0
    try:
        for step in range(total):
            if pos >= len(order):
                order = torch.from_numpy(train_idx)[
                    torch.randperm(len(train_idx), generator=generator)
                ]
                pos = 0
            batch = order[pos : pos + config.batch_size].numpy()
            pos += config.batch_size
            nb, vb = n[batch], v[batch]
            logits = model(_gather(features, nb, vb), _gather(features, nb + 1, vb))
            y = labels_t[batch]
            loss = loss_fn(logits, y)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            losses[step] = loss.item()
            correct += int((logits.argmax(1) == y).sum())
            seen += len(batch)
            if step % 20 == 0 or step == total - 1:
                bar.set_postfix(loss=f"{losses[step]:.3f}", acc=f"{correct / seen:.3f}")
                correct = seen = 0
            bar.update(1)
    finally:
        bar.close()
    return losses


def _evaluate(
    model: InverseModel,
    features: np.ndarray,
    pairs: _TrainingPairs,
    losses: np.ndarray,
    per_epoch: int,
) -> dict[str, Any]:
    """train_inverse's report but for the timings: counts, accuracies (the model in eval mode),
    the held-out confusion matrix and the loss at the start and end of training."""
    train_idx, held_idx, label = pairs.train_idx, pairs.held_idx, pairs.label
    train_pred = _predict(model, features, pairs.n[train_idx], pairs.v[train_idx], 256)
    held_pred = _predict(model, features, pairs.n[held_idx], pairs.v[held_idx], 256)
    held_true = label[held_idx]
    confusion = _confusion(held_true, held_pred)
    per_action = {
        name: (float(confusion[a, a] / confusion[a].sum()) if confusion[a].sum() else None)
        for a, name in enumerate(MOVE_ACTIONS)
    }
    present = [x for x in per_action.values() if x is not None]
    total = len(losses)
    window = max(1, total // 10)
    return {
        "pairs": {"train": len(train_idx), "heldout": len(held_idx)},
        "tours": {
            "train": len(np.unique(pairs.tour[train_idx])),
            "heldout": len(np.unique(pairs.tour[held_idx])),
        },
        "action_counts": {
            "train": pairs.counts.tolist(),
            "heldout": np.bincount(held_true, minlength=len(MOVE_ACTIONS)).tolist(),
        },
        "class_weights": [float(w) for w in pairs.weight],
        "steps": int(total),
        "epochs": total / per_epoch,
        "loss_start": float(losses[:window].mean()),
        "loss_end": float(losses[-window:].mean()),
        "train_accuracy": float((train_pred == label[train_idx]).mean()),
        "heldout_accuracy": float((held_pred == held_true).mean()) if len(held_idx) else None,
        "heldout_accuracy_per_action": per_action,
        "heldout_balanced_accuracy": float(np.mean(present)) if present else None,
        "confusion": confusion.tolist(),
    }


# Below this training accuracy (eval mode) an inverse model has not fitted its own pairs. Runs
# of the README recipe that trained fit 0.975-0.995; one that stalled at Adam 1e-3 fit 0.776.
FIT_FLOOR = 0.9


def fit_warning(report: dict[str, Any], floor: float = FIT_FLOOR) -> str | None:
    """A warning for a training report whose model fits less than `floor` of its own training
    pairs (training stalled, or stopped early), else None."""
    fit = report.get("train_accuracy")
    if fit is None or fit >= floor:
        return None
    held = report.get("heldout_accuracy")
    held_text = "" if held is None else f" (held-out {held:.3f})"
    return (
        f"the inverse model fits only {fit:.3f} of its own training pairs{held_text}, below "
        f"{floor:g}: its training stalled or stopped early, and its pseudo-actions will be "
        "poor. Try another --seed, a lower --inverse-lr or more --inverse-epochs."
    )


def predict_actions(
    model: InverseModel,
    features: np.ndarray,
    tours: Any,
    views: tuple[int, ...] = (0, 1, 2, 3),
    batch_size: int = 256,
) -> np.ndarray:
    """Pseudo-actions (N, V) int8 of the pairs (n, v) -> (n + 1, v) for v in views, -1 elsewhere.

    features: (N, V, C, fh, fw); tours: reads `action` (N,), only to know where tours end
    (action -1). Eval mode, no gradients.
    """
    action = np.asarray(tours.action)
    count, nviews = features.shape[:2]
    if count != len(action):
        raise ValueError(f"features have {count} steps, tours {len(action)}")
    if not views or min(views) < 0 or max(views) >= nviews:
        raise ValueError(f"views {views} out of range of {nviews} views")
    n, v = _pairs(action, tuple(views))
    out = np.full((count, nviews), -1, dtype=np.int8)
    out[n, v] = _predict(model, features, n, v, batch_size)
    return out


def save_inverse(
    path: str | Path, model: InverseModel, config: InverseConfig, report: dict[str, Any]
) -> Path:
    """One torch.save'd plain dict (loads with weights_only=True), written atomically."""
    path = Path(path)
    payload = {
        "format": INVERSE_FORMAT,
        "format_version": INVERSE_VERSION,
        "feature_shape": list(model.feature_shape),
        "config": config.to_dict(),
        "report": report,
        "state_dict": {k: t.detach().cpu().contiguous() for k, t in model.state_dict().items()},
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)
    return path


def load_inverse(path: str | Path) -> tuple[InverseModel, InverseConfig, dict[str, Any]]:
    """Read a save_inverse file on the CPU -> (model in eval mode, config, report)."""
    payload = torch.load(path, weights_only=True, map_location="cpu")
    check_format(payload, str(path), "saved inverse model", INVERSE_FORMAT, INVERSE_VERSION)
    model = InverseModel(tuple(payload["feature_shape"]))
    model.load_state_dict(payload["state_dict"])
    return model.eval(), InverseConfig.from_dict(payload["config"]), payload["report"]
