"""The branching environment of S4.5 (Figure S8): sub-optimal demonstrations past a branch point.

A chain graph. From the start, a corridor of ``n1`` states leads to the branch point B; from B a
short branch of ``k1`` states and a long branch of ``k2 > k1`` states both lead to the goal G.
State ids::

    0 .. n1-1              corridor (0 = start)
    n1                     B
    n1+1 .. n1+k1          short branch
    n1+k1+1 .. n1+k1+k2    long branch
    n1+k1+k2+1             G (terminal, absorbing)

Actions are the Q-network's three (service.model.qnetwork.ACTIONS): 0 move_forward moves one
state along the corridor or the current branch; at B, 1 turn_left takes the short branch and
2 turn_right the long one. Every other (state, action) pair stays in place (a turn in a corridor,
forward at B). Entering G gives reward 1 and ends the episode. All 5 class heads carry the same
task (every class's object is at G), so the class-head averaging of the loss is exercised too.

The demonstrations walk the corridor, take the long branch with probability ``p_long``, and walk
it to G. Q-learning (double DQN) on them recovers V*(B) = gamma^k1; TD(0) and Monte-Carlo
policy evaluation learn the demonstrator's V^pi(B) = (1 - p) gamma^k1 + p gamma^k2. Training
uses the project's own ``QTrainer`` on one-hot states, so this is a check of that code.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from torch import nn

from client.vocabulary import MOVE_ACTIONS
from service.model.qnetwork import CLASSES
from sim_runner.learning.labels.pseudo_labels import Transitions
from sim_runner.learning.training.qlearning import QConfig, QTrainer

FORWARD, LEFT, RIGHT = 0, 1, 2
METHODS: tuple[str, ...] = ("double_dqn", "td0", "mc")
LABELS: dict[str, str] = {"double_dqn": "Q-learning", "td0": "TD(0)", "mc": "Monte Carlo"}
GAMMA = 0.99
# The deterministic parts of this problem get solved exactly; with Adam's default eps (1e-8)
# the ~1e-7 float residuals then become full lr-sized steps once the second moment has
# decayed: bursts of error that run back along the chain and settle again.
ADAM_EPS = 1e-4


@dataclass(frozen=True)
class BranchingEnv:
    """Sizes of the graph: corridor n1 >= 1 states, short branch k1 >= 1, long branch k2 > k1.

    The default long branch is long enough that at gamma 0.99 the demonstrator's value at B is
    clearly below the optimum (V^pi/V* = 0.76 with p_long 0.8).
    """

    n1: int = 5
    k1: int = 4
    k2: int = 40

    def __post_init__(self) -> None:
        if self.n1 < 1 or self.k1 < 1:
            raise ValueError(f"n1 and k1 must be >= 1, got n1={self.n1} k1={self.k1}")
        if self.k2 <= self.k1:
            raise ValueError(f"k2 must be > k1, got k1={self.k1} k2={self.k2}")

    @property
    def n_states(self) -> int:
        return self.n1 + self.k1 + self.k2 + 2

    @property
    def start(self) -> int:
        return 0

    @property
    def branch(self) -> int:
        """B."""
        return self.n1

    @property
    def goal(self) -> int:
        return self.n_states - 1

    def short_states(self) -> list[int]:
        return list(range(self.n1 + 1, self.n1 + 1 + self.k1))

    def long_states(self) -> list[int]:
        return list(range(self.n1 + 1 + self.k1, self.goal))

    def step(self, state: int, action: int) -> tuple[int, float, bool]:
        """(next state, reward, terminal) of the deterministic dynamics; G must not be left."""
        if state == self.goal:
            raise ValueError("G is terminal")
        if state == self.branch:
            nxt = {FORWARD: state, LEFT: self.n1 + 1, RIGHT: self.n1 + 1 + self.k1}[action]
        elif action != FORWARD:
            nxt = state
        elif state == self.n1 + self.k1:  # the short branch's last state
            nxt = self.goal
        else:  # corridor and long branch run on to consecutive ids (the long one into G)
            nxt = state + 1
        return nxt, float(nxt == self.goal), nxt == self.goal

    def path(self, branch: str) -> list[int]:
        """States from the start to G through the "short" or "long" branch, G included."""
        states = {"short": self.short_states(), "long": self.long_states()}[branch]
        return [*range(self.n1 + 1), *states, self.goal]


def demonstrations(
    env: BranchingEnv, episodes: int, p_long: float, seed: int = 0, gamma: float = GAMMA
) -> Transitions:
    """Episodes from the start to G taking the long branch with probability p_long.

    before, after: state ids (rows of torch.eye(n_states)); stream = episode index;
    reward, terminal, mc_return (M, 5) float32 with 5 identical columns.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if not 0.0 <= p_long <= 1.0:
        raise ValueError(f"p_long must be in [0, 1], got {p_long}")
    rng = np.random.default_rng(seed)
    before: list[int] = []
    after: list[int] = []
    action: list[int] = []
    next_action: list[int] = []
    reward: list[float] = []
    mc_return: list[float] = []
    stream: list[int] = []
    for episode in range(episodes):
        turn = RIGHT if rng.random() < p_long else LEFT
        states, actions = [env.start], []
        while states[-1] != env.goal:
            actions.append(turn if states[-1] == env.branch else FORWARD)
            states.append(env.step(states[-1], actions[-1])[0])
        t = len(actions)
        before += states[:-1]
        after += states[1:]
        action += actions
        next_action += [*actions[1:], -1]
        reward += [0.0] * (t - 1) + [1.0]  # only the transition into G is rewarded
        mc_return += [gamma ** (t - 1 - i) for i in range(t)]
        stream += [episode] * t

    def classes(x: list[float]) -> np.ndarray:  # (M,) -> (M, 5), the same task for every class
        return np.repeat(np.asarray(x, np.float32)[:, None], len(CLASSES), axis=1)

    return Transitions(
        before=np.asarray(before, np.int64),
        after=np.asarray(after, np.int64),
        action=np.asarray(action, np.int64),
        reward=classes(reward),
        terminal=classes(reward),
        next_action=np.asarray(next_action, np.int64),
        mc_return=classes(mc_return),
        stream=np.asarray(stream, np.int64),
    )


def optimal_values(env: BranchingEnv, gamma: float = GAMMA) -> np.ndarray:
    """V*(s) (n_states,) by value iteration; V*(G) = 0."""
    return _dp(env, gamma, policy=None)


def behaviour_values(env: BranchingEnv, gamma: float = GAMMA, p_long: float = 0.8) -> np.ndarray:
    """V^pi(s) (n_states,) of the demonstrator (long branch with probability p_long)."""
    return _dp(env, gamma, policy=p_long)


def _dp(env: BranchingEnv, gamma: float, policy: float | None) -> np.ndarray:
    """Bellman backups to the fixed point: optimal when policy is None, else the demonstrator."""
    v = np.zeros(env.n_states)
    # Values flow back one state per sweep; n_states sweeps reach the fixed point exactly on
    # this acyclic-but-for-self-loops graph (a self-loop is never better than moving on).
    for _ in range(env.n_states + 1):
        new = np.zeros_like(v)
        for s in range(env.n_states - 1):
            q = []
            for a in range(len(MOVE_ACTIONS)):
                nxt, r, done = env.step(s, a)
                q.append(r + gamma * v[nxt] * (not done))
            if policy is None:
                new[s] = max(q)
            elif s == env.branch:
                new[s] = (1.0 - policy) * q[LEFT] + policy * q[RIGHT]
            else:
                new[s] = q[FORWARD]
        v = new
    return v


class TabularQ(nn.Module):
    """One-hot state (B, n_states) -> q (B, 5, 3): a bias-free linear layer, zero init."""

    def __init__(self, n_states: int) -> None:
        super().__init__()
        self.n_classes, self.n_actions = len(CLASSES), len(MOVE_ACTIONS)
        self.table = nn.Linear(n_states, self.n_classes * self.n_actions, bias=False)
        nn.init.zeros_(self.table.weight)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.table(x).unflatten(1, (self.n_classes, self.n_actions))  # (B, 5, 3)


#: The tiny tabular problem's optimiser and target network: a large lr and batch, frequent
#: target syncs, ADAM_EPS; tabular_config fills in one run's method, steps, seed and discount.
TABULAR_Q = QConfig(lr=0.02, batch_size=256, target_sync=10, eps=ADAM_EPS)


def tabular_config(method: str, steps: int, seed: int = 0, gamma: float = GAMMA) -> QConfig:
    """TABULAR_Q for one run: a history row every 5% of the steps, a checkpoint at the end."""
    return replace(
        TABULAR_Q,
        mode=method,
        gamma=gamma,
        steps=steps,
        seed=seed,
        log_every=max(steps // 20, 1),
        checkpoint_every=steps,
    )


def train_tabular(
    method: str,
    env: BranchingEnv,
    data: Transitions,
    steps: int = 3000,
    seed: int = 0,
    gamma: float = GAMMA,
) -> TabularQ:
    """A TabularQ trained by QTrainer in mode method on one-hot states (torch.eye(n_states))."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    torch.manual_seed(seed)
    model = TabularQ(env.n_states)
    trainer = QTrainer(
        model, torch.eye(env.n_states), data, tabular_config(method, steps, seed, gamma)
    )
    # Matrices of a few thousand numbers: intra-op threads only add synchronisation (20x
    # slower with 2 threads on a busy 2-core machine).
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        trainer.fit(progress=False)
    finally:
        torch.set_num_threads(threads)
    return model


@torch.no_grad()
def state_values(method: str, model: TabularQ) -> np.ndarray:
    """V per state (n_states,) of a trained TabularQ, averaged over the 5 identical class heads:
    max over actions for double_dqn (it learns Q), the mean for td0 and mc (they regress every
    action on a state value, as qlearning.td0_targets reads it)."""
    q = model(torch.eye(model.table.in_features))  # (n_states, 5, 3)
    v = q.amax(dim=-1) if method == "double_dqn" else q.mean(dim=-1)
    return v.mean(dim=-1).numpy().astype(np.float64)


# -- Figure S8 and the CLI ----------------------------------------------------------------------


def plot_branching(
    results: dict[str, np.ndarray],
    env: BranchingEnv,
    path: str | Path,
    gamma: float = GAMMA,
    p_long: float = 0.8,
) -> Path:
    """Learned V (results: method -> (n_states,)) along the path through each branch, with V*
    and V^pi dashed and B marked; saved as a PNG (Figure S8)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    reference = {
        "V*": optimal_values(env, gamma),
        "V^pi (demonstrator)": behaviour_values(env, gamma, p_long),
    }
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharey=True)
    for ax, branch in zip(axes, ("short", "long")):
        states = env.path(branch)[:-1]  # G's value is 0 by definition and never learned
        x = np.arange(len(states))
        for method, v in results.items():
            ax.plot(x, v[states], "-", marker=".", ms=4, lw=1.2, label=LABELS.get(method, method))
        # On top: where a method is exact its line would hide the reference.
        for (label, v), colour in zip(reference.items(), ("black", "dimgrey")):
            ax.plot(x, v[states], "--", color=colour, lw=1.6, label=label, zorder=5)
        ax.axvline(env.branch, color="tab:red", lw=0.8, ls=":")
        ax.annotate(
            "B", (env.branch, 0.02), color="tab:red", xytext=(3, 0), textcoords="offset points"
        )
        ax.set_title(f"through the {branch} branch ({len(states) - env.n1 - 1} states after B)")
        ax.set_xlabel("steps from the start")
        ax.set_ylim(bottom=0.0)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("value")
    axes[1].legend(loc="lower right", fontsize=8)
    fig.suptitle(
        f"Branching environment (S4.5): demonstrations take the long branch w.p. {p_long}, "
        f"gamma {gamma}"
    )
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _segment(env: BranchingEnv, s: int) -> str:
    if s == env.branch:
        return "B"
    if s == env.goal:
        return "goal"
    if s < env.branch:
        return "corridor"
    return "short" if s in env.short_states() else "long"


def write_values_csv(path: Path, env: BranchingEnv, values: dict[str, np.ndarray]) -> None:
    """One row per state: id, segment, steps from the start, then each value column."""
    starts = {s: i for branch in ("long", "short") for i, s in enumerate(env.path(branch))}
    lines = [",".join(["state", "segment", "steps_from_start", *values])]
    for s in range(env.n_states):
        cells = [str(s), _segment(env, s), str(starts[s])]
        lines.append(",".join(cells + [f"{v[s]:.6f}" for v in values.values()]))
    path.write_text("\n".join(lines) + "\n")
