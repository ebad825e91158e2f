"""n-step returns (learning/training/nstep.py) and the trainer's nstep mode: TD(0) at n = 1, the
Monte Carlo return once the window reaches the reward, windows that end where a stream does."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from sim_runner.commands.train import N_STEP
from sim_runner.learning.training.nstep import nstep_data
from sim_runner.learning.training.qlearning import QConfig, QTrainer, nstep_targets

GAMMA = 0.9


def reference(
    before: np.ndarray,
    after: np.ndarray,
    reward: np.ndarray,
    terminal: np.ndarray,
    stream: np.ndarray,
    n: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The recursion written out one transition at a time."""
    m, c = reward.shape
    total, scale, boot = np.zeros((m, c)), np.ones((m, c)), np.zeros(m, np.int64)
    for i in range(m):
        j = i
        for k in range(n):
            j = i + k
            total[i] += scale[i] * reward[j]
            scale[i] *= GAMMA * (1 - terminal[j])
            linked = j + 1 < m and stream[j + 1] == stream[j] and before[j + 1] == after[j]
            if not linked:
                break
        boot[i] = after[j]
    return total, scale, boot


def chain(streams: list[int], seed: int) -> tuple[np.ndarray, ...]:
    """Streams of the given lengths (rows n * 4 + v as build_transitions makes them), binary
    rewards at random, terminal = reward."""
    rng = np.random.default_rng(seed)
    before, stream = [], []
    for s, length in enumerate(streams):
        start = int(rng.integers(0, 50))
        before += [(start + t) * 4 + s % 4 for t in range(length)]
        stream += [s] * length
    before_a = np.asarray(before, np.int64)
    reward = (rng.random((len(before), 3)) < 0.15).astype(np.float32)
    return before_a, before_a + 4, reward, reward.copy(), np.asarray(stream, np.int64)


@pytest.mark.parametrize("n", [1, 2, 5, 40])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_windows_match_the_recursion(n: int, seed: int) -> None:
    before, after, reward, terminal, stream = chain([7, 1, 12, 3], seed)
    got = nstep_data(before, after, reward, terminal, stream, GAMMA, n)
    total, scale, boot = reference(before, after, reward, terminal, stream, n)
    np.testing.assert_allclose(got.reward_sum, total, rtol=1e-6)
    np.testing.assert_allclose(got.boot_scale, scale, rtol=1e-6)
    np.testing.assert_array_equal(got.boot_after, boot)


def test_one_step_is_td0() -> None:
    before, after, reward, terminal, stream = chain([6, 4], 3)
    got = nstep_data(before, after, reward, terminal, stream, GAMMA, 1)
    np.testing.assert_array_equal(got.reward_sum, reward)
    np.testing.assert_allclose(got.boot_scale, GAMMA * (1 - terminal))
    np.testing.assert_array_equal(got.boot_after, after)


def test_a_window_that_reaches_the_reward_is_the_monte_carlo_return() -> None:
    """One stream of 6, class 0 rewarded entering the last frame, class 1 never."""
    before = np.arange(6) * 4
    reward = np.zeros((6, 2), np.float32)
    reward[5, 0] = 1.0
    got = nstep_data(before, before + 4, reward, reward.copy(), np.zeros(6, np.int64), GAMMA, 6)
    np.testing.assert_allclose(got.reward_sum[:, 0], GAMMA ** (5 - np.arange(6)), rtol=1e-6)
    np.testing.assert_array_equal(got.boot_scale[:, 0], np.zeros(6))  # nothing past the reward
    # Class 1 bootstraps from the stream's last frame, one factor per step left.
    np.testing.assert_allclose(got.boot_scale[:, 1], GAMMA ** (6 - np.arange(6)), rtol=1e-6)
    np.testing.assert_array_equal(got.boot_after, np.full(6, before[5] + 4))
    # A window shorter than the distance to the reward bootstraps instead.
    short = nstep_data(before, before + 4, reward, reward.copy(), np.zeros(6, np.int64), GAMMA, 2)
    assert short.reward_sum[0, 0] == 0.0 and short.boot_after[0] == before[1] + 4


def test_a_gap_in_a_stream_ends_the_window() -> None:
    """A subset that drops a transition must not join the frames on both sides of the gap."""
    before = np.array([0, 4, 12, 16])  # the transition 8 -> 12 is missing
    reward = np.zeros((4, 1), np.float32)
    reward[3, 0] = 1.0
    got = nstep_data(before, before + 4, reward, reward.copy(), np.zeros(4, np.int64), GAMMA, 4)
    assert got.reward_sum[0, 0] == 0.0 and got.boot_after[0] == 8  # stopped before the gap
    assert got.reward_sum[2, 0] == pytest.approx(GAMMA)  # after the gap: reward one step on
    # The same rows twice (a resampled mix) are not a chain either.
    twice = np.array([0, 0])
    dup = nstep_data(twice, twice + 4, np.zeros((2, 1)), np.zeros((2, 1)), np.zeros(2), GAMMA, 3)
    np.testing.assert_array_equal(dup.boot_after, [4, 4])
    np.testing.assert_allclose(dup.boot_scale[:, 0], [GAMMA, GAMMA])


def test_bad_input_is_refused_and_empty_data_is_empty() -> None:
    before, after, reward, terminal, stream = chain([3], 0)
    with pytest.raises(ValueError, match="n must be >= 1"):
        nstep_data(before, after, reward, terminal, stream, GAMMA, 0)
    with pytest.raises(ValueError, match="one row per transition"):
        nstep_data(before, after, reward[:2], terminal[:2], stream, GAMMA, 2)
    with pytest.raises(ValueError, match="one row per transition"):
        nstep_data(before, after, reward, terminal, stream[:1], GAMMA, 2)
    empty = np.zeros(0, np.int64)
    got = nstep_data(empty, empty, np.zeros((0, 3)), np.zeros((0, 3)), empty, GAMMA, 4)
    assert got.reward_sum.shape == (0, 3) and got.boot_after.shape == (0,)
    with pytest.raises(ValueError, match="n_step must be >= 1"):
        QConfig(mode="nstep", n_step=0)


def test_the_target_adds_the_scaled_mean_bootstrap_and_clamps() -> None:
    q = torch.tensor([[[0.2, 0.4, 0.6], [1.0, 1.0, 1.0]]])  # V = 0.4 and 1.0
    reward_sum, scale = torch.tensor([[0.1, 0.9]]), torch.tensor([[0.5, 0.5]])
    unclamped = nstep_targets(q, reward_sum, scale, None)
    torch.testing.assert_close(unclamped, torch.tensor([[0.3, 1.4]]))
    torch.testing.assert_close(nstep_targets(q, reward_sum, scale), torch.tensor([[0.3, 1.0]]))
    # The command line's default window is the trainer's.
    assert QConfig().n_step == N_STEP


class Table(nn.Module):
    """One-hot rows (B, 40) -> q (B, 3, 3), a bias-free linear layer."""

    def __init__(self) -> None:
        super().__init__()
        self.linear = nn.Linear(40, 9, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.linear(x).unflatten(1, (3, 3))


def test_the_trainer_bootstraps_the_target_nets_mean_at_the_windows_end() -> None:
    rows = np.arange(16, dtype=np.int64)  # two streams of 8 transitions over rows 0-17
    data = {
        "before": np.r_[rows[:8], rows[:8] + 9],
        "after": np.r_[rows[:8] + 1, rows[:8] + 10],
        "reward": np.zeros((16, 3), np.float32),
        "stream": np.repeat([0, 1], 8),
        "action": np.zeros(16, np.int64),
    }
    data["reward"][5, 0] = 1.0
    data["terminal"] = data["reward"].copy()
    torch.manual_seed(0)
    config = QConfig(mode="nstep", n_step=3, gamma=GAMMA, clamp=None, batch_size=4)
    trainer = QTrainer(Table(), torch.eye(40), data, config)
    with torch.no_grad():
        trainer.target.linear.weight.copy_(torch.rand(9, 40))
    batch = torch.tensor([0, 3, 6, 9])
    loss, y = trainer.loss_on(batch)
    windows = nstep_data(
        data["before"], data["after"], data["reward"], data["terminal"], data["stream"], GAMMA, 3
    )
    with torch.no_grad():
        v = trainer.target(torch.eye(40)[windows.boot_after[batch.numpy()]]).mean(-1).numpy()
        q = trainer.model(torch.eye(40)[data["before"][batch.numpy()]])
    expected = windows.reward_sum[batch.numpy()] + windows.boot_scale[batch.numpy()] * v
    np.testing.assert_allclose(y.numpy(), expected, rtol=1e-6)
    assert y[1, 0] == pytest.approx(GAMMA**2)  # transition 3 reaches the reward at 5
    assert windows.boot_after[6] == 8  # the stream ends before the window does
    assert windows.boot_after[9] == 13  # frames 10 -> 11 -> 12 -> 13
    torch.testing.assert_close(loss, 0.5 * ((q - y[..., None]) ** 2).mean())
    # At n = 1 the mode is TD(0), target for target.
    td0 = QTrainer(Table(), torch.eye(40), data, QConfig(mode="td0", gamma=GAMMA, clamp=None))
    one_step = QConfig(mode="nstep", n_step=1, gamma=GAMMA, clamp=None)
    one = QTrainer(Table(), torch.eye(40), data, one_step)
    one.target.load_state_dict(trainer.target.state_dict())
    td0.target.load_state_dict(trainer.target.state_dict())
    torch.testing.assert_close(one.loss_on(batch)[1], td0.loss_on(batch)[1])
