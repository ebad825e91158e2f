"""Targets, loss and trainer of the offline value learning (learning/training/qlearning.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from service.model.qnetwork import QNetwork
from sim_runner.learning.training.qlearning import (
    HeadOnly,
    QConfig,
    QTrainer,
    discount_value,
    double_dqn_targets,
    head_parameters,
    plot_learning_curve,
    q_loss,
    td0_targets,
)

# q(s', ., c) of one next state, 2 classes x 3 actions. Online argmax: class 0 -> action 1,
# class 1 -> action 0. The target net's value there (0.2, 0.1) is not its own max (0.8, 0.7).
ONLINE = torch.tensor([[[0.1, 0.5, 0.3], [0.9, 0.2, 0.4]]])
TARGET = torch.tensor([[[0.8, 0.2, 0.6], [0.1, 0.7, 0.3]]])


# -- targets ---------------------------------------------------------------------------------------


def test_double_dqn_target_online_picks_target_values_per_class() -> None:
    y = double_dqn_targets(ONLINE, TARGET, torch.tensor([[0.0, 0.5]]), torch.zeros(1, 2), 0.9)
    assert y.shape == (1, 2)
    torch.testing.assert_close(y, torch.tensor([[0.9 * 0.2, 0.5 + 0.9 * 0.1]]))


def test_double_dqn_target_clamp() -> None:
    online = ONLINE.repeat(2, 1, 1)
    target = torch.stack([TARGET[0], -TARGET[0]])  # row 1: negative values
    reward = torch.tensor([[1.0, 1.0], [0.0, 0.0]])
    terminal = torch.zeros(2, 2)
    raw = torch.tensor([[1.0 + 0.9 * 0.2, 1.0 + 0.9 * 0.1], [-0.9 * 0.2, -0.9 * 0.1]])
    y = double_dqn_targets(online, target, reward, terminal, 0.9)  # default clamp (0, 1)
    torch.testing.assert_close(y, torch.tensor([[1.0, 1.0], [0.0, 0.0]]))
    torch.testing.assert_close(double_dqn_targets(online, target, reward, terminal, 0.9, None), raw)
    y = double_dqn_targets(online, target, reward, terminal, 0.9, (-0.1, 1.1))
    torch.testing.assert_close(y, torch.tensor([[1.1, 1.09], [-0.1, -0.09]]))


def test_double_dqn_target_terminal_per_class() -> None:
    reward = torch.tensor([[1.0, 0.0]])
    terminal = torch.tensor([[1.0, 0.0]])  # class 0 ends here, class 1 goes on
    y = double_dqn_targets(ONLINE, TARGET, reward, terminal, 0.9)
    torch.testing.assert_close(y, torch.tensor([[1.0, 0.9 * 0.1]]))
    y = double_dqn_targets(ONLINE, TARGET, torch.zeros(1, 2), torch.ones(1, 2), 0.9)
    torch.testing.assert_close(y, torch.zeros(1, 2))


def test_td0_target_is_the_mean_over_actions() -> None:
    v_next = TARGET.mean(dim=-1)  # (1, 2): 0.5333, 0.3667
    y = td0_targets(TARGET, torch.tensor([[0.1, 0.0]]), torch.zeros(1, 2), 0.9)
    torch.testing.assert_close(y, torch.tensor([[0.1 + 0.9 * v_next[0, 0], 0.9 * v_next[0, 1]]]))
    y = td0_targets(TARGET, torch.tensor([[1.0, 0.0]]), torch.tensor([[1.0, 0.0]]), 0.9)
    torch.testing.assert_close(y, torch.tensor([[1.0, 0.9 * v_next[0, 1]]]))
    y = td0_targets(TARGET, torch.tensor([[1.0, -1.0]]), torch.zeros(1, 2), 0.9)
    torch.testing.assert_close(y, torch.tensor([[1.0, 0.0]]))
    y = td0_targets(TARGET, torch.tensor([[1.0, -1.0]]), torch.zeros(1, 2), 0.9, None)
    torch.testing.assert_close(y, torch.tensor([[1.0, -1.0]]) + 0.9 * v_next)


# -- the loss --------------------------------------------------------------------------------------


def test_q_loss_taken_action_half_factor_and_mean_over_batch_and_classes() -> None:
    q = torch.tensor(
        [[[9.0, 9.0, 0.4], [9.0, 9.0, 0.7]], [[0.3, 9.0, 9.0], [0.2, 9.0, 9.0]]],
        requires_grad=True,
    )
    action = torch.tensor([2, 0])
    # class 1's taken-action Q equals its target in both rows: zero error there.
    y = torch.tensor([[0.1, 0.7], [0.5, 0.2]])
    loss = q_loss(q, y, action)
    expected = 0.5 * (0.3**2 + 0.2**2 + 0.0 + 0.0) / 4  # the mean over 2 rows x 2 classes
    assert float(loss.detach()) == pytest.approx(expected)
    loss.backward()
    assert q.grad is not None
    taken = torch.zeros_like(q, dtype=torch.bool)
    taken[0, :, 2] = taken[1, :, 0] = True
    assert not q.grad[~taken].any()  # the untaken actions (the 9.0s included) get no gradient
    torch.testing.assert_close(q.grad[0, 0, 2], torch.tensor(0.3 / 4))


def test_q_loss_without_action_regresses_every_action() -> None:
    q = torch.tensor([[[0.0, 0.2, 0.4], [0.5, 0.5, 0.5]]])
    y = torch.tensor([[0.2, 0.5]])
    expected = 0.5 * (0.2**2 + 0.0 + 0.2**2 + 0 + 0 + 0) / 6
    assert float(q_loss(q, y, None)) == pytest.approx(expected)


# -- QConfig ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mode": "sarsa"}, "mode"),
        ({"gamma": 1.5}, "gamma"),
        ({"gamma": -0.1}, "gamma"),
        ({"batch_size": 0}, "batch_size"),
        ({"steps": 0}, "steps"),
        ({"target_sync": 0}, "target_sync"),
        ({"log_every": 0}, "log_every"),
        ({"checkpoint_every": 0}, "checkpoint_every"),
        ({"lr": 0.0}, "lr"),
        ({"clamp": (1.0, 0.0)}, "clamp"),
    ],
)
def test_qconfig_validation(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        QConfig(**kwargs)


def test_qconfig_defaults_are_the_papers_and_round_trip() -> None:
    c = QConfig()
    assert (c.mode, c.gamma, c.lr, c.betas, c.batch_size) == (
        "double_dqn",
        0.99,
        1e-4,
        (0.9, 0.999),
        16,
    )
    assert (c.target_sync, c.clamp) == (8000, (0.0, 1.0))
    for config in (c, QConfig(mode="td0", clamp=None, seed=4)):
        assert QConfig.from_dict(config.to_dict()) == config


# -- the trainer -----------------------------------------------------------------------------------

ROWS = 6


class Table(nn.Module):
    """One-hot rows (B, ROWS) -> q (B, 5, 3), a bias-free linear layer."""

    def __init__(self) -> None:
        super().__init__()
        self.linear = nn.Linear(ROWS, 15, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.linear(x).unflatten(1, (5, 3))


def chain_data() -> dict[str, np.ndarray]:
    """A 6-state chain 0 -> 1 -> ... -> 5, reward 1 (terminal) entering 5, for classes 0-2;
    classes 3-4 never rewarded. Actions cycle through 0, 1, 2."""
    before = np.arange(5)
    reward = np.zeros((5, 5), np.float32)
    reward[4, :3] = 1.0
    return {
        "before": before,
        "after": before + 1,
        "action": before % 3,
        "reward": reward,
        "terminal": reward.copy(),
        "mc_return": (0.9 ** np.arange(5)[::-1])[:, None] * (reward.max(0) > 0)[None, :],
        "target": np.linspace(0.1, 0.5, 25, dtype=np.float32).reshape(5, 5),
    }


def make_trainer(seed: int = 0, init: int = 0, **config: object) -> QTrainer:
    torch.manual_seed(init)
    options: dict[str, object] = {"lr": 0.05, "batch_size": 4, "target_sync": 7, "seed": seed}
    options.update(config)
    return QTrainer(Table(), torch.eye(ROWS), chain_data(), QConfig(**options))  # type: ignore[arg-type]


def weights(module: nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in module.state_dict().items()}


def assert_same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_trainer_double_dqn_target_uses_online_argmax_and_target_values() -> None:
    trainer = make_trainer()
    with torch.no_grad():
        trainer.model.linear.weight.copy_(torch.rand(15, ROWS))
        trainer.target.linear.weight.copy_(torch.rand(15, ROWS))
    batch = torch.arange(5)
    _, y = trainer.loss_on(batch)
    data = chain_data()
    x_next = torch.eye(ROWS)[data["after"]]
    with torch.no_grad():
        online, target = trainer.model(x_next), trainer.target(x_next)
    best = online.argmax(-1, keepdim=True)
    boot = target.gather(-1, best).squeeze(-1)
    expected = torch.as_tensor(data["reward"]) + 0.99 * boot * (
        1 - torch.as_tensor(data["terminal"])
    )
    torch.testing.assert_close(y, expected.clamp(0, 1))
    assert not torch.equal(boot, target.amax(-1))  # the online net's pick is not the target's max


def test_trainer_td0_uses_target_net_mean_over_actions() -> None:
    trainer = make_trainer(mode="td0", clamp=None)
    with torch.no_grad():
        trainer.target.linear.weight.copy_(torch.rand(15, ROWS))
        trainer.model.linear.weight.copy_(torch.rand(15, ROWS))
    data = chain_data()
    loss, y = trainer.loss_on(torch.arange(5))
    with torch.no_grad():
        v_next = trainer.target(torch.eye(ROWS)[data["after"]]).mean(-1)
        q = trainer.model(torch.eye(ROWS)[data["before"]])
    expected = torch.as_tensor(data["reward"]) + 0.99 * v_next * (
        1 - torch.as_tensor(data["terminal"])
    )
    torch.testing.assert_close(y, expected)
    torch.testing.assert_close(loss, 0.5 * ((q - y[..., None]) ** 2).mean())


@pytest.mark.parametrize(("mode", "field"), [("mc", "mc_return"), ("regress", "target")])
def test_trainer_mc_and_regress_use_their_targets_on_every_action(mode: str, field: str) -> None:
    trainer = make_trainer(mode=mode)
    batch = torch.tensor([4, 0, 2])
    loss, y = trainer.loss_on(batch)
    expected = torch.as_tensor(chain_data()[field], dtype=torch.float32)[batch]
    torch.testing.assert_close(y, expected)
    with torch.no_grad():
        q = trainer.model(torch.eye(ROWS)[batch])
    torch.testing.assert_close(loss, 0.5 * ((q - expected[..., None]) ** 2).mean())
    loss.backward()
    grad = trainer.model.linear.weight.grad.view(5, 3, ROWS)[:, :, batch]  # (class, action, row)
    assert bool((grad != 0).all())  # every action of every class moves


def test_trainer_is_deterministic_for_a_seed() -> None:
    a, b, c = make_trainer(seed=1), make_trainer(seed=1), make_trainer(seed=2)
    for t in (a, b, c):
        t.fit(30, progress=False)
    assert_same(weights(a.model), weights(b.model))
    assert_same(weights(a.target), weights(b.target))
    assert not torch.equal(a.model.linear.weight, c.model.linear.weight)


def test_trainer_resumes_exactly(tmp_path: Path) -> None:
    straight = make_trainer()
    straight.fit(20, progress=False)
    first = make_trainer()
    first.fit(10, progress=False, checkpoint=tmp_path / "trainer.pt")  # a sync at 7, then 14
    resumed = make_trainer(init=5)  # another initialisation: load must replace it
    resumed.load(tmp_path / "trainer.pt")
    assert resumed.state.step == 10
    resumed.fit(20, progress=False)
    assert_same(weights(straight.model), weights(resumed.model))
    assert_same(weights(straight.target), weights(resumed.target))
    assert resumed.state.history[-1]["step"] == 20
    with pytest.raises(ValueError, match="seed"):
        make_trainer(seed=9).load(tmp_path / "trainer.pt")
    with pytest.raises(ValueError, match="mode"):
        make_trainer(mode="td0").load(tmp_path / "trainer.pt")
    torch.save({"format": "something-else"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="vlv-qtrainer"):
        make_trainer().load(tmp_path / "other.pt")


def test_target_net_syncs_exactly_at_multiples_of_target_sync() -> None:
    trainer = make_trainer(target_sync=5)
    w0 = weights(trainer.model)
    trainer.fit(4, progress=False)
    assert_same(weights(trainer.target), w0)
    assert not torch.equal(trainer.model.linear.weight, w0["linear.weight"])
    trainer.fit(5, progress=False)
    w5 = weights(trainer.model)
    assert_same(weights(trainer.target), w5)
    trainer.fit(9, progress=False)
    assert_same(weights(trainer.target), w5)
    assert not torch.equal(trainer.model.linear.weight, w5["linear.weight"])
    trainer.fit(10, progress=False)
    assert_same(weights(trainer.target), weights(trainer.model))


def test_head_only_fit_on_cached_features_lowers_the_loss() -> None:
    torch.manual_seed(0)
    qnet = QNetwork((64, 64))
    rows, m = 16, 32
    features = torch.randn(rows, 512, 2, 2).half()  # the trunk's cache at 64x64, float16
    with torch.no_grad():
        torch.testing.assert_close(HeadOnly(qnet)(features.float()), qnet.head(features.float()))
    rng = np.random.default_rng(0)
    reward = (rng.random((m, 5)) < 0.2).astype(np.float32)
    data = {
        "before": rng.integers(0, rows, m),
        "after": rng.integers(0, rows, m),
        "action": rng.integers(0, 3, m),
        "reward": reward,
        "terminal": reward,
    }
    params = head_parameters(qnet)
    names = [n for n, p in qnet.named_parameters() if any(p is q for q in params)]
    assert names and not any(n.startswith("trunk.") for n in names)
    trunk_before = weights(qnet.trunk)
    head_before = weights(qnet.fc3)
    config = QConfig(lr=1e-3, batch_size=16, steps=100, target_sync=1000, log_every=25)
    history = QTrainer(HeadOnly(qnet), features, data, config, params=params).fit(progress=False)
    assert [h["step"] for h in history] == [25, 50, 75, 100]
    assert history[-1]["loss"] < 0.6 * history[0]["loss"]
    assert_same(weights(qnet.trunk), trunk_before)
    assert not torch.equal(qnet.fc3.weight, head_before["weight"])


# -- data validation -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("before", np.array([0, 1, 2, 3, ROWS]), "before"),
        ("after", np.array([-1, 2, 3, 4, 5]), "after"),
        ("reward", np.full((5, 5), np.nan, np.float32), "reward"),
        ("terminal", np.full((5, 5), np.inf, np.float32), "terminal"),
        ("action", np.arange(4), "action"),
    ],
)
def test_bad_data_raises_value_error(field: str, value: np.ndarray, match: str) -> None:
    data = chain_data()
    data[field] = value
    with pytest.raises(ValueError, match=match):
        QTrainer(Table(), torch.eye(ROWS), data, QConfig())


def test_non_finite_targets_missing_fields_and_empty_data_raise() -> None:
    data = chain_data()
    data["mc_return"] = np.full((5, 5), np.inf)
    with pytest.raises(ValueError, match="non-finite"):
        QTrainer(Table(), torch.eye(ROWS), data, QConfig(mode="mc"))
    data = chain_data()
    del data["action"]
    with pytest.raises(ValueError, match="action"):
        QTrainer(Table(), torch.eye(ROWS), data, QConfig())
    QTrainer(Table(), torch.eye(ROWS), data, QConfig(mode="td0"))  # td0 needs no action
    empty = {k: v[:0] for k, v in chain_data().items()}
    with pytest.raises(ValueError, match="no transitions"):
        QTrainer(Table(), torch.eye(ROWS), empty, QConfig())


@pytest.mark.parametrize("bad", [-1, 3])
def test_out_of_range_action_raises_value_error(bad: int) -> None:
    data = chain_data()
    data["action"] = np.array([0, 1, 2, 0, bad])
    with pytest.raises(ValueError, match="action"):
        QTrainer(Table(), torch.eye(ROWS), data, QConfig(batch_size=5))


# -- plot and strong-supervision values ------------------------------------------------------------


def test_plot_learning_curve_writes_a_png(tmp_path: Path) -> None:
    history = make_trainer(log_every=5).fit(20, progress=False)
    assert len(history) == 4
    path = plot_learning_curve(history, tmp_path / "curve.png", "tiny")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 2000


def test_discount_value() -> None:
    d = np.array([[0.0, 0.25, 1.0], [np.inf, -0.5, 2.5]])
    v = discount_value(d, gamma=0.9, step_m=0.25)
    assert v.shape == (2, 3) and v.dtype == np.float32
    np.testing.assert_allclose(v, [[1.0, 0.9, 0.9**4], [0.0, 1.0, 0.9**10]], rtol=1e-6)
    assert discount_value(np.array([0.5]))[0] == pytest.approx(0.99**2)
