"""Offline value learning on transitions: double DQN (the paper's), and for comparison TD(0) and
Monte-Carlo policy evaluation and plain regression (the strong-supervision baseline).

One trainer serves every use: the Q-network head on cached trunk features, and the tabular
networks of the branching environment (S4.5), so the property that Q-learning recovers the
optimal value where policy evaluation underestimates it is checked on this code.

A model maps an input batch to q (B, C, A) (C classes, A actions). The data are transitions
(``sim_runner.learning.labels.pseudo_labels.Transitions`` or anything with the same fields):
flat row indices ``before``/``after`` into the input table, ``action`` (M,), ``reward`` and
``terminal`` (M, C), ``mc_return`` (M, C) for Monte Carlo, and for regression a ``target``
(M, C).

Modes (``QConfig.mode``):

- ``double_dqn``: y = r + gamma * Q_target(s', argmax_a Q(s', a)) * (1 - term), per class,
  clamped to [0, 1]; the loss is on the taken action's Q only.
- ``td0``: policy evaluation of the data's own behaviour: y = r + gamma * V_target(s') *
  (1 - term), V = the mean over actions of the net's output; the loss is on every action
  (a state value, as TD(0) learns).
- ``mc``: y = the Monte-Carlo return, every action.
- ``nstep``: TD(0) unrolled over the stream's next ``n_step`` transitions, then one bootstrap
  from V_target, every action (``sim_runner.learning.training.nstep``; needs ``stream``).
- ``regress``: y = the given target (strong supervision), every action.

Loss: 0.5 * (Q - y)^2 averaged over the batch and the 5 class heads (and the actions it covers).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from sim_runner.learning.formats import config_from_dict, config_to_dict
from sim_runner.learning.training.nstep import nstep_data

Mode = Literal["double_dqn", "td0", "mc", "nstep", "regress"]
MODES: tuple[str, ...] = ("double_dqn", "td0", "mc", "nstep", "regress")
TRAINER_FORMAT = "vlv-qtrainer"


@dataclass(frozen=True)
class QConfig:
    """Training options. The defaults are the paper's (S2.4 item 3; train_q_network.py):
    Adam 1e-4 (0.9, 0.999), batch 16, gamma 0.99, target sync every 8000 steps, 300K steps."""

    mode: str = "double_dqn"
    gamma: float = 0.99
    lr: float = 1e-4
    betas: tuple[float, float] = (0.9, 0.999)
    eps: float = 1e-8
    batch_size: int = 16
    steps: int = 300_000
    target_sync: int = 8000
    clamp: tuple[float, float] | None = (0.0, 1.0)
    seed: int = 0
    log_every: int = 500
    checkpoint_every: int = 20_000
    n_step: int = 8  # the nstep mode's window

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if not 0.0 <= self.gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {self.gamma}")
        names = ("batch_size", "steps", "target_sync", "log_every", "checkpoint_every", "n_step")
        for name in names:
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.lr <= 0 or self.eps <= 0:
            raise ValueError(f"lr and eps must be > 0, got {self.lr}, {self.eps}")
        if self.clamp is not None and not self.clamp[0] <= self.clamp[1]:
            raise ValueError(f"clamp must be (low, high) with low <= high, got {self.clamp}")

    def to_dict(self) -> dict[str, Any]:
        d = config_to_dict(self, ("betas",))
        d["clamp"] = None if self.clamp is None else list(self.clamp)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> QConfig:
        d = dict(d)
        # clamp None, or absent: no clamping.
        d["clamp"] = None if d.get("clamp") is None else tuple(d["clamp"])
        return config_from_dict(cls, d, ("betas",))


# -- targets and loss (pure functions, unit-tested) ----------------------------------------------


def bootstrap_targets(
    reward: torch.Tensor,
    next_value: torch.Tensor,
    terminal: torch.Tensor,
    gamma: float,
    clamp: tuple[float, float] | None,
) -> torch.Tensor:
    """y (B, C) = r + gamma * next_value * (1 - term), clamped to clamp (None: not): the step
    double DQN and TD(0) share; next_value (B, C) is each one's estimate of V(s')."""
    y = reward + gamma * next_value * (1.0 - terminal)
    return y if clamp is None else y.clamp(clamp[0], clamp[1])


def double_dqn_targets(
    q_next_online: torch.Tensor,
    q_next_target: torch.Tensor,
    reward: torch.Tensor,
    terminal: torch.Tensor,
    gamma: float,
    clamp: tuple[float, float] | None = (0.0, 1.0),
) -> torch.Tensor:
    """y (B, C) = r + gamma * Q_target(s', argmax_a Q_online(s', a)) * (1 - term), clamped.

    q_next_*: (B, C, A); reward, terminal: (B, C). The online net picks the action, the target
    net values it (van Hasselt et al.), per class.
    """
    best = q_next_online.argmax(dim=-1, keepdim=True)  # (B, C, 1)
    boot = q_next_target.gather(-1, best).squeeze(-1)  # (B, C)
    return bootstrap_targets(reward, boot, terminal, gamma, clamp)


def td0_targets(
    q_next_target: torch.Tensor,
    reward: torch.Tensor,
    terminal: torch.Tensor,
    gamma: float,
    clamp: tuple[float, float] | None = (0.0, 1.0),
) -> torch.Tensor:
    """y (B, C) = r + gamma * V_target(s') * (1 - term), V = mean over actions of q (B, C, A)."""
    return bootstrap_targets(reward, q_next_target.mean(dim=-1), terminal, gamma, clamp)


def nstep_targets(
    q_boot_target: torch.Tensor,
    reward_sum: torch.Tensor,
    boot_scale: torch.Tensor,
    clamp: tuple[float, float] | None = (0.0, 1.0),
) -> torch.Tensor:
    """y (B, C) = the window's discounted rewards + its bootstrap factor * V_target at the
    window's last after-frame, V = the mean over actions of q (B, C, A), clamped (nstep.py)."""
    y = reward_sum + boot_scale * q_boot_target.mean(dim=-1)
    return y if clamp is None else y.clamp(clamp[0], clamp[1])


def q_loss(q: torch.Tensor, y: torch.Tensor, action: torch.Tensor | None) -> torch.Tensor:
    """0.5 * (Q - y)^2 averaged over the batch and the class heads.

    q (B, C, A), y (B, C); action (B,) picks Q(s, a, c) of the taken action (Q-learning), or
    None to regress every action's output on y (a state value).
    """
    if action is None:
        return 0.5 * ((q - y.unsqueeze(-1)) ** 2).mean()
    index = action.view(-1, 1, 1).expand(-1, q.shape[1], 1)
    taken = q.gather(-1, index).squeeze(-1)  # (B, C)
    return 0.5 * ((taken - y) ** 2).mean()


# -- the trainer ---------------------------------------------------------------------------------


@dataclass
class TrainState:
    step: int = 0
    history: list[dict[str, float]] = field(default_factory=list)
    wall_s: float = 0.0


class QTrainer:
    """Minibatch training of ``model`` on ``data`` over the input table ``inputs``.

    inputs: (R, ...) tensor (float16 trunk features or one-hot states), rows indexed by the
    data's before/after; model: inputs[idx].float() -> q (B, C, A). The target network is a
    copy of the model, synced every config.target_sync steps. Deterministic for a seed on CPU:
    minibatches come from a torch.Generator seeded by config.seed, stored in resumes.
    """

    def __init__(
        self,
        model: nn.Module,
        inputs: torch.Tensor,
        data: Any,
        config: QConfig,
        params: list[nn.Parameter] | None = None,
    ) -> None:
        self.model = model
        self.inputs = inputs
        self.config = config
        self.data = _tensors(data, config)
        if len(self.data["before"]) == 0:
            raise ValueError("no transitions to train on")
        rows = int(inputs.shape[0])
        for key in ("before", "after"):
            idx = self.data.get(key)
            if idx is not None and (int(idx.min()) < 0 or int(idx.max()) >= rows):
                raise ValueError(f"{key} indices out of range of the {rows} input rows")
        action = self.data.get("action")
        if action is not None:
            with torch.no_grad():
                actions = int(model(self._rows(self.data["before"][:1])).shape[-1])
            if int(action.min()) < 0 or int(action.max()) >= actions:
                raise ValueError(f"actions must be in [0, {actions}), got {action.unique()[:8]}")
        self.target = copy.deepcopy(model).eval()
        for p in self.target.parameters():
            p.requires_grad_(False)
        trainable = params if params is not None else [p for p in model.parameters()]
        self.optimizer = torch.optim.Adam(
            trainable, lr=config.lr, betas=config.betas, eps=config.eps
        )
        self.generator = torch.Generator().manual_seed(config.seed)
        self.state = TrainState()

    # -- one step ---------------------------------------------------------------------------------

    def _rows(self, idx: torch.Tensor) -> torch.Tensor:
        return self.inputs[idx].float()

    def loss_on(self, batch: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(loss, y) on the transitions at positions batch of the data."""
        c, d = self.config, self.data
        q = self.model(self._rows(d["before"][batch]))
        if c.mode == "double_dqn":
            with torch.no_grad():
                nxt = self._rows(d["after"][batch])
                y = double_dqn_targets(
                    self.model(nxt),
                    self.target(nxt),
                    d["reward"][batch],
                    d["terminal"][batch],
                    c.gamma,
                    c.clamp,
                )
            return q_loss(q, y, d["action"][batch]), y
        if c.mode == "td0":
            with torch.no_grad():
                nxt = self._rows(d["after"][batch])
                y = td0_targets(
                    self.target(nxt), d["reward"][batch], d["terminal"][batch], c.gamma, c.clamp
                )
            return q_loss(q, y, None), y
        if c.mode == "nstep":
            with torch.no_grad():
                boot = self.target(self._rows(d["boot_after"][batch]))
                y = nstep_targets(boot, d["reward_sum"][batch], d["boot_scale"][batch], c.clamp)
            return q_loss(q, y, None), y
        y = d["target"][batch]
        return q_loss(q, y, None), y

    def fit(
        self,
        steps: int | None = None,
        progress: bool = True,
        checkpoint: str | Path | None = None,
        on_log: Callable[[dict[str, float]], None] | None = None,
    ) -> list[dict[str, float]]:
        """Train up to `steps` total steps (default config.steps); returns the history.

        Every config.log_every steps a history row: step, loss and mean Q/target over the
        window, steps/s. With checkpoint, the trainer's state is saved there every
        config.checkpoint_every steps and at the end (continue with QTrainer.load).
        """
        c = self.config
        total = int(steps if steps is not None else c.steps)
        m = len(self.data["before"])
        self.model.train()
        bar = tqdm(
            total=total, initial=self.state.step, desc=c.mode, unit="step", disable=not progress
        )
        window_loss = window_y = 0.0
        window_n = 0
        t_window = time.perf_counter()
        t_start = time.perf_counter()
        wall0 = self.state.wall_s
        try:
            while self.state.step < total:
                batch = torch.randint(m, (c.batch_size,), generator=self.generator)
                loss, y = self.loss_on(batch)
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                self.optimizer.step()
                self.state.step += 1
                window_loss += float(loss.detach())
                window_y += float(y.mean())
                window_n += 1
                if self.state.step % c.target_sync == 0:
                    self.target.load_state_dict(self.model.state_dict())
                if self.state.step % c.log_every == 0 or self.state.step == total:
                    now = time.perf_counter()
                    row = {
                        "step": float(self.state.step),
                        "loss": window_loss / window_n,
                        "target_mean": window_y / window_n,
                        "steps_per_s": window_n / max(now - t_window, 1e-9),
                        "wall_s": wall0 + now - t_start,
                    }
                    row["value_mean"] = self.mean_value(batch)
                    self.state.history.append(row)
                    bar.set_postfix(
                        loss=f"{row['loss']:.2e}",
                        v=f"{row['value_mean']:.3f}",
                        sps=f"{row['steps_per_s']:.0f}",
                    )
                    if on_log is not None:
                        on_log(row)
                    window_loss = window_y = 0.0
                    window_n = 0
                    t_window = now
                bar.update(1)
                if checkpoint is not None and self.state.step % c.checkpoint_every == 0:
                    self.state.wall_s = wall0 + time.perf_counter() - t_start
                    self.save(checkpoint)
        finally:
            bar.close()
            self.state.wall_s = wall0 + time.perf_counter() - t_start
            self.model.eval()
        if checkpoint is not None:
            self.save(checkpoint)
        return self.state.history

    @torch.no_grad()
    def mean_value(self, batch: torch.Tensor) -> float:
        """Mean over the batch's before-rows and classes of max_a Q."""
        q = self.model(self._rows(self.data["before"][batch]))
        return float(q.amax(dim=-1).mean())

    # -- resumable state ---------------------------------------------------------------------------

    def save(self, path: str | Path) -> Path:
        """The whole training state (model, target, optimizer, RNG, step, history)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        payload = {
            "format": TRAINER_FORMAT,
            "config": self.config.to_dict(),
            "model": self.model.state_dict(),
            "target": self.target.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "generator": self.generator.get_state(),
            "step": self.state.step,
            "wall_s": self.state.wall_s,
            "history": self.state.history,
        }
        tmp = path.with_name(path.name + ".tmp")
        torch.save(payload, tmp)
        tmp.replace(path)
        return path

    def load(self, path: str | Path) -> None:
        """Continue from a save(): same model architecture and config expected."""
        payload = torch.load(path, weights_only=True, map_location="cpu")
        if payload.get("format") != TRAINER_FORMAT:
            raise ValueError(f"{path} is not a {TRAINER_FORMAT} state")
        saved = QConfig.from_dict(payload["config"])
        if saved.mode != self.config.mode or saved.seed != self.config.seed:
            raise ValueError(
                f"{path} was made with mode={saved.mode} seed={saved.seed}, not "
                f"mode={self.config.mode} seed={self.config.seed}"
            )
        self.model.load_state_dict(payload["model"])
        self.target.load_state_dict(payload["target"])
        self.optimizer.load_state_dict(payload["optimizer"])
        self.generator.set_state(payload["generator"])
        self.state = TrainState(
            int(payload["step"]), list(payload["history"]), float(payload["wall_s"])
        )


def _tensors(data: Any, config: QConfig) -> dict[str, torch.Tensor]:
    mode = config.mode

    def get(name: str, dtype: torch.dtype) -> torch.Tensor:
        value = getattr(data, name, None)
        if value is None and isinstance(data, dict):
            value = data.get(name)
        if value is None:
            raise ValueError(f"mode {mode} needs the data's {name!r}")
        return torch.as_tensor(np.asarray(value), dtype=dtype)

    # Keys are the trainer's; the error messages name the data's own fields.
    out = {"before": get("before", torch.int64)}
    if mode in ("double_dqn", "td0"):
        out["after"] = get("after", torch.int64)
        out["reward"] = get("reward", torch.float32)
        out["terminal"] = get("terminal", torch.float32)
    if mode == "double_dqn":
        out["action"] = get("action", torch.int64)
    if mode == "mc":
        out["target"] = get("mc_return", torch.float32)
    if mode == "regress":
        out["target"] = get("target", torch.float32)
    if mode == "nstep":
        windows = nstep_data(
            out["before"].numpy(),
            get("after", torch.int64).numpy(),
            get("reward", torch.float32).numpy(),
            get("terminal", torch.float32).numpy(),
            get("stream", torch.int64).numpy(),
            config.gamma,
            config.n_step,
        )
        out["boot_after"] = torch.as_tensor(windows.boot_after)
        out["reward_sum"] = torch.as_tensor(windows.reward_sum)
        out["boot_scale"] = torch.as_tensor(windows.boot_scale)
    m = len(out["before"])
    source = {"target": "mc_return" if mode == "mc" else "target"}
    for key, value in out.items():
        name = source.get(key, key)
        if len(value) != m:
            raise ValueError(f"data field {name!r} has {len(value)} rows, expected {m}")
        if value.is_floating_point() and not bool(torch.isfinite(value).all()):
            raise ValueError(f"data field {name!r} has non-finite values")
    return out


class HeadOnly(nn.Module):
    """A QNetwork seen through its head: cached trunk features in, q out (shares weights)."""

    def __init__(self, qnet: nn.Module) -> None:
        super().__init__()
        self.qnet = qnet

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.qnet.head(features)


def head_parameters(qnet: nn.Module) -> list[nn.Parameter]:
    """The trainable parameters when the trunk is frozen (and the object head's kind head,
    which is perception's, never trains here)."""
    return [
        p
        for name, p in qnet.named_parameters()
        if not name.startswith("trunk.") and p.requires_grad
    ]


def plot_learning_curve(history: list[dict[str, float]], path: str | Path, title: str) -> Path:
    """Loss (log scale) and mean value against steps, saved as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [h["step"] for h in history]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6))
    a.plot(steps, [max(h["loss"], 1e-12) for h in history], lw=1.2)
    a.set_yscale("log")
    a.set_xlabel("step")
    a.set_ylabel("TD loss (window mean)")
    a.grid(alpha=0.3)
    b.plot(steps, [h["value_mean"] for h in history], lw=1.2, label="mean max_a Q")
    b.plot(steps, [h["target_mean"] for h in history], lw=1.2, label="mean target")
    b.set_xlabel("step")
    b.legend()
    b.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def discount_value(
    distance_m: np.ndarray, gamma: float = 0.99, step_m: float = 0.25, dtype: type = np.float32
) -> np.ndarray:
    """Strong-supervision value gamma^(d / step): 1 at the object, 0 where d is inf."""
    d = np.asarray(distance_m, np.float64)
    out = np.zeros_like(d)
    finite = np.isfinite(d)
    out[finite] = np.power(gamma, np.maximum(d[finite], 0.0) / step_m)
    return out.astype(dtype)
