"""The supervised loop of perception pretraining: BCE on the kinds of every cell, smooth L1 on
the cells' log depth, Adam, augmented batches; resumable per epoch, with a loss plot.

With repainted pairs (frames rendered again with other walls and floors) and an invariance
weight, each step also sees every view's repainted twin, augmented the same way, and adds the
paint share of the trunk's features (paint_share: how far the paint moves each cell's feature
vector, against how far two unrelated cells lie apart) to the loss, so the trunk learns to see
furniture and ignore the paint.

With a balance exponent b > 0 a kind's positive cells weigh ((1 - p) / p) ** b in the kinds
BCE, p the share of training cells that show it (at most MAX_KIND_WEIGHT): rare kinds (a toilet
is in under 1% of cells, a chair in 5%) are not learned as "never there". The val losses stay
unweighted, so runs with other balances compare.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from sim_runner.learning.perception.frames import FrameSet
from sim_runner.learning.perception.model import (
    Jitter,
    PerceptionNet,
    augment,
    log_depth,
    to_input,
)


@dataclass(frozen=True)
class TrainConfig:
    """Options of the loop. lr: Adam's rate at the start, falling along a cosine to
    final_lr_share of it at the last step; min_share: a kind is in a cell when it covers at
    least this share of it; depth_weight: the depth loss's weight (0: no depth head);
    invariance: the paint share's weight (0: repainted twins unused); balance: the exponent
    of the kinds' positive weights (0: every cell weighs the same); log_every: steps per row
    of the training history."""

    epochs: int = 2
    batch_size: int = 64
    lr: float = 1e-3
    final_lr_share: float = 0.05
    weight_decay: float = 1e-4
    min_share: float = 0.1
    depth_weight: float = 0.5
    invariance: float = 0.0
    balance: float = 0.0
    seed: int = 0
    jitter: Jitter = field(default_factory=Jitter)
    log_every: int = 10

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


#: The largest positive weight balance gives a kind (a kind almost never seen stays bounded).
MAX_KIND_WEIGHT = 50.0


def kind_weights(labels: torch.Tensor, balance: float) -> torch.Tensor | None:
    """Per-kind positive weights of a training set's labels (N, K, gh, gw), shaped (K, 1, 1)
    for the BCE: ((1 - p) / p) ** balance, clipped to [1, MAX_KIND_WEIGHT], p a kind's share
    of cells (a kind never seen gets the maximum); None when balance is 0."""
    if balance < 0:
        raise ValueError(f"balance must be >= 0, got {balance}")
    if balance == 0:
        return None
    p = labels.float().mean(dim=(0, 2, 3)).clamp(min=1e-6, max=1.0)
    w = ((1.0 - p) / p).clamp(min=0.0).pow(balance).clamp(min=1.0, max=MAX_KIND_WEIGHT)
    return w.view(-1, 1, 1)


def kinds_bce(
    logits: torch.Tensor, labels: torch.Tensor, pos_weight: torch.Tensor | None = None
) -> torch.Tensor:
    """The kinds' BCE over every cell, positives weighted by pos_weight (K, 1, 1) if given."""
    return F.binary_cross_entropy_with_logits(logits, labels, pos_weight=pos_weight)


def batch_loss(
    net: PerceptionNet,
    x: torch.Tensor,
    labels: torch.Tensor,
    depth_m: torch.Tensor,
    depth_weight: float,
    pos_weight: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(loss, kinds BCE, depth smooth L1) of a normalised batch; depth is 0 without a head;
    pos_weight: the kinds' positive weights (kind_weights), None for the plain BCE."""
    logits, pred_depth = net(x)
    bce = kinds_bce(logits, labels, pos_weight)
    if pred_depth is None or depth_weight <= 0:
        zero = torch.zeros((), dtype=bce.dtype)
        return bce, bce, zero
    d = F.smooth_l1_loss(pred_depth, log_depth(depth_m))
    return bce + depth_weight * d, bce, d


def paint_share(fa: torch.Tensor, fb: torch.Tensor) -> torch.Tensor:
    """How much of the features the paint explains: fa, fb (B, C, gh, gw) the trunk's features
    of the same views before and after repainting -> the mean squared distance between a
    cell's two feature vectors over twice the features' variance (over all cells of both):
    0 when the paint changes nothing, about 1 when it changes them as much as another view
    would. Scale-free, so shrinking the features does not lower it."""
    diff = (fa - fb).pow(2).sum(1).mean()
    f = torch.cat([fa, fb]).permute(0, 2, 3, 1).reshape(-1, fa.shape[1])
    spread = (f - f.mean(0, keepdim=True)).pow(2).sum(1).mean()
    return diff / (2.0 * spread).clamp(min=1e-12)


def pair_loss(
    net: PerceptionNet,
    xa: torch.Tensor,
    xb: torch.Tensor,
    labels: torch.Tensor,
    depth_m: torch.Tensor,
    config: TrainConfig,
    pos_weight: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """(loss, kinds BCE, depth smooth L1, paint share) of views xa and their repainted twins
    xb (the same labels): the supervised losses over both, plus invariance x paint share."""
    f = net.trunk(torch.cat([xa, xb]))
    logits = net.kinds(f)
    both = torch.cat([labels, labels])
    bce = kinds_bce(logits, both, pos_weight)
    share = paint_share(*f.chunk(2))
    loss = bce + config.invariance * share
    d = torch.zeros((), dtype=bce.dtype)
    if net.depth is not None and config.depth_weight > 0:
        d = F.smooth_l1_loss(net.depth(f)[:, 0], log_depth(torch.cat([depth_m, depth_m])))
        loss = loss + config.depth_weight * d
    return loss, bce, d, share


@torch.inference_mode()
def evaluate(
    net: PerceptionNet, frames: FrameSet, config: TrainConfig, batch_size: int = 128
) -> dict[str, float]:
    """Mean losses over a set, unaugmented, the net in eval mode (left in it); with repainted
    twins also their paint share ("paint", the mean of the batches'), whatever the weight."""
    net.eval()
    labels = torch.from_numpy(frames.labels(config.min_share))
    depth = torch.from_numpy(frames.depth.astype(np.float32))
    rgb = torch.from_numpy(np.ascontiguousarray(frames.rgb))
    paint = None if frames.rgb_paint is None else torch.from_numpy(frames.rgb_paint)
    sums, shares = np.zeros(3), []
    for i in range(0, len(frames), batch_size):
        sl = slice(i, i + batch_size)
        out = batch_loss(net, to_input(rgb[sl]), labels[sl], depth[sl], config.depth_weight)
        sums += np.array([float(v) for v in out]) * len(rgb[sl])
        if paint is not None:
            fa, fb = net.trunk(to_input(rgb[sl])), net.trunk(to_input(paint[sl]))
            shares.append(float(paint_share(fa, fb)))
    loss, bce, d = sums / max(len(frames), 1)
    scores = {"loss": float(loss), "bce": float(bce), "depth": float(d)}
    if shares:
        scores["paint"] = float(np.mean(shares))
    return scores


class PerceptionTrainer:
    """Trains a PerceptionNet on a train set, scoring a val set after every epoch.

    history: {"train": rows every log_every steps (step, epoch, loss, bce, depth), "val": one
    row per epoch}; epoch, step: progress so far; train_s: seconds spent in training steps.
    """

    def __init__(
        self,
        net: PerceptionNet,
        train: FrameSet,
        val: FrameSet | None,
        config: TrainConfig,
    ) -> None:
        self.net, self.train, self.val, self.config = net, train, val, config
        self.opt = torch.optim.Adam(
            net.parameters(), lr=config.lr, weight_decay=config.weight_decay
        )
        self.epoch = self.step = 0
        self.train_s = 0.0
        self.history: dict[str, list[dict[str, float]]] = {"train": [], "val": []}
        self._labels = torch.from_numpy(train.labels(config.min_share))
        self._pos_weight = kind_weights(self._labels, config.balance)
        self._depth = torch.from_numpy(train.depth.astype(np.float32))
        self._rgb = torch.from_numpy(np.ascontiguousarray(train.rgb))
        self._paint: torch.Tensor | None = None
        if config.invariance > 0:
            if train.rgb_paint is None:
                raise ValueError("an invariance weight needs frames with repainted twins")
            self._paint = torch.from_numpy(np.ascontiguousarray(train.rgb_paint))

    @property
    def images_per_s(self) -> float:
        """Training throughput so far (augmentation, forward, backward, step)."""
        seen = self.step * self.config.batch_size
        return seen / self.train_s if self.train_s > 0 else 0.0

    def fit(
        self, progress: bool = True, checkpoint: Path | None = None, until: int | None = None
    ) -> dict[str, list]:
        """Run the remaining epochs (or up to epoch until); after each, score val and save
        checkpoint when given."""
        cfg = self.config
        last = cfg.epochs if until is None else min(until, cfg.epochs)
        per_epoch = max(1, len(self.train) // cfg.batch_size)  # the last partial batch dropped
        total = cfg.epochs * per_epoch
        bar = tqdm(total=total, initial=self.step, desc="train-trunk", disable=not progress)
        try:
            while self.epoch < last:
                self._one_epoch(per_epoch, bar)
                self.epoch += 1
                if self.val is not None:
                    scores = evaluate(self.net, self.val, cfg)
                    row = {"step": self.step, "epoch": self.epoch, **scores}
                    self.history["val"].append(row)
                    bar.set_postfix(val=f"{row['loss']:.4f}", img_s=f"{self.images_per_s:.1f}")
                if checkpoint is not None:
                    self.save(checkpoint)
        finally:
            bar.close()
        return self.history

    def learning_rate(self, per_epoch: int) -> float:
        """The rate of the next step: cosine from lr to lr * final_lr_share over all epochs."""
        cfg = self.config
        done = min(self.step / max(cfg.epochs * per_epoch - 1, 1), 1.0)
        share = cfg.final_lr_share + (1 - cfg.final_lr_share) * 0.5 * (1 + math.cos(math.pi * done))
        return cfg.lr * share

    def _one_epoch(self, batches: int, bar: tqdm) -> None:
        cfg = self.config
        g = torch.Generator().manual_seed(cfg.seed * 1_000_003 + self.epoch)
        order = torch.randperm(len(self.train), generator=g)
        self.net.train()
        sums, count = np.zeros(4), 0
        for b in range(batches):
            t0 = time.perf_counter()
            idx = order[b * cfg.batch_size : (b + 1) * cfg.batch_size]
            loss, bce, d, share = self._batch(idx, g)
            for group in self.opt.param_groups:
                group["lr"] = self.learning_rate(batches)
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            self.opt.step()
            self.train_s += time.perf_counter() - t0
            self.step += 1
            sums += (loss.item(), bce.item(), d.item(), share.item())
            count += 1
            if count == cfg.log_every or b == batches - 1:
                loss_, bce_, d_, share_ = (float(v) for v in sums / count)
                row = {"step": self.step, "epoch": self.epoch + (b + 1) / batches}
                row.update(loss=loss_, bce=bce_, depth=d_)
                if self._paint is not None:
                    row["paint"] = share_
                self.history["train"].append(row)
                sums, count = np.zeros(4), 0
                bar.set_postfix(loss=f"{loss_:.4f}", img_s=f"{self.images_per_s:.1f}")
            bar.update(1)

    def _batch(
        self, idx: torch.Tensor, g: torch.Generator
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(loss, bce, depth, paint share) of one augmented batch; the share is 0 without
        repainted twins. A twin gets its view's augmentation (the same draws of g)."""
        cfg = self.config
        state = g.get_state()
        x, labels, depth = augment(
            self._rgb[idx], self._labels[idx], self._depth[idx], cfg.jitter, g
        )
        if self._paint is None:
            loss, bce, d = batch_loss(
                self.net, x, labels, depth, cfg.depth_weight, self._pos_weight
            )
            return loss, bce, d, torch.zeros(())
        after = g.get_state()
        g.set_state(state)
        xb, _, _ = augment(self._paint[idx], self._labels[idx], self._depth[idx], cfg.jitter, g)
        if not torch.equal(g.get_state(), after):
            raise RuntimeError("a twin's augmentation drew other numbers than its view's")
        return pair_loss(self.net, x, xb, labels, depth, cfg, self._pos_weight)

    def save(self, path: Path) -> None:
        """Everything a resumed run needs: weights, optimiser, progress, history."""
        state = {
            "net": self.net.state_dict(),
            "opt": self.opt.state_dict(),
            "epoch": self.epoch,
            "step": self.step,
            "train_s": self.train_s,
            "history": self.history,
            "config": self.config.to_dict(),
            "frames": self.train.spec.key(),
        }
        tmp = path.with_name(path.name + ".tmp")
        torch.save(state, tmp)
        tmp.replace(path)

    def load(self, path: Path) -> None:
        """Resume from a save(); ValueError when it was made with other options (more epochs
        than it ran may be asked for)."""
        state = torch.load(path, weights_only=True, map_location="cpu")
        saved, now = dict(state["config"]), self.config.to_dict()
        saved.pop("epochs"), now.pop("epochs")
        saved.setdefault("invariance", 0.0)  # states from before repainted pairs existed
        saved.setdefault("balance", 0.0)  # states from before balanced kinds existed
        if saved != now:
            raise ValueError(f"{path} was made with other training options: {state['config']}")
        if state.get("frames") != self.train.spec.key():
            raise ValueError(f"{path} was trained on other frames")
        self.net.load_state_dict(state["net"])
        self.opt.load_state_dict(state["opt"])
        self.epoch, self.step = int(state["epoch"]), int(state["step"])
        self.train_s = float(state["train_s"])
        self.history = state["history"]


def plot_losses(history: dict[str, list], path: Path, title: str) -> Path:
    """The training loss (rows of history["train"]) and the val loss per epoch, as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    train, val = history["train"], history["val"]
    if train:
        ax.plot([r["epoch"] for r in train], [r["loss"] for r in train], label="train (augmented)")
        ax.plot([r["epoch"] for r in train], [r["bce"] for r in train], label="train kinds BCE")
    if val:
        ax.plot([r["epoch"] for r in val], [r["loss"] for r in val], "o-", label="val")
        ax.plot([r["epoch"] for r in val], [r["bce"] for r in val], "s--", label="val kinds BCE")
        if "paint" in val[0]:
            paint = [r["paint"] for r in val]
            ax.plot([r["epoch"] for r in val], paint, "^:", label="val paint share")
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss")
    ax.set_yscale("log")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
