"""The branching environment (S4.5, Figure S8) and its property on the project's QTrainer."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
import torch

from sim_runner.commands import build_parser
from sim_runner.learning.training.branching import (
    FORWARD,
    LEFT,
    METHODS,
    RIGHT,
    BranchingEnv,
    TabularQ,
    behaviour_values,
    demonstrations,
    optimal_values,
    state_values,
    train_tabular,
)

GAMMA = 0.99
P_LONG = 0.8
STEPS = 1500  # enough for every method to converge on the default env (about 1-2 s each)


# -- the environment and its exact values ---------------------------------------------------------


def test_dynamics_of_a_tiny_env() -> None:
    env = BranchingEnv(n1=1, k1=1, k2=2)  # 0 start, 1 B, 2 short, 3 4 long, 5 G
    assert (env.n_states, env.branch, env.goal) == (6, 1, 5)
    assert env.short_states() == [2] and env.long_states() == [3, 4]
    assert env.step(0, FORWARD) == (1, 0.0, False)
    assert env.step(0, LEFT) == (0, 0.0, False)  # a turn in a corridor stays
    assert env.step(1, FORWARD) == (1, 0.0, False)  # forward at B stays
    assert env.step(1, LEFT) == (2, 0.0, False)
    assert env.step(1, RIGHT) == (3, 0.0, False)
    assert env.step(2, FORWARD) == (5, 1.0, True)
    assert env.step(3, FORWARD) == (4, 0.0, False)
    assert env.step(4, FORWARD) == (5, 1.0, True)
    assert env.path("short") == [0, 1, 2, 5] and env.path("long") == [0, 1, 3, 4, 5]
    with pytest.raises(ValueError, match="terminal"):
        env.step(5, FORWARD)


@pytest.mark.parametrize(
    ("sizes", "why"),
    [
        ((0, 1, 2), "n1 and k1 must be >= 1, got n1=0 k1=1"),
        ((1, 0, 2), "n1 and k1 must be >= 1, got n1=1 k1=0"),
        ((1, 3, 3), "k2 must be > k1, got k1=3 k2=3"),
    ],
)
def test_env_rejects_bad_sizes(sizes: tuple[int, int, int], why: str) -> None:
    with pytest.raises(ValueError, match=why):
        BranchingEnv(*sizes)


def test_exact_values_match_gamma_powers() -> None:
    env, g, p = BranchingEnv(n1=1, k1=1, k2=2), 0.9, 0.75
    np.testing.assert_allclose(optimal_values(env, g), [g**2, g, 1, g, 1, 0], atol=1e-12)
    v_b = (1 - p) * g + p * g**2  # short: reward after 2 steps; long: after 3
    np.testing.assert_allclose(behaviour_values(env, g, p), [g * v_b, v_b, 1, g, 1, 0], atol=1e-12)


def test_exact_values_of_the_default_env() -> None:
    env = BranchingEnv()
    v_star, v_pi = optimal_values(env, GAMMA), behaviour_values(env, GAMMA, P_LONG)
    b = env.branch
    assert v_star[b] == pytest.approx(GAMMA**env.k1)
    assert v_star[env.start] == pytest.approx(GAMMA ** (env.n1 + env.k1))
    assert v_pi[b] == pytest.approx((1 - P_LONG) * GAMMA**env.k1 + P_LONG * GAMMA**env.k2)
    assert v_pi[b] < 0.8 * v_star[b]  # the gap the property needs


# -- demonstrations -------------------------------------------------------------------------------


def test_demonstrations_fields() -> None:
    env, g = BranchingEnv(n1=2, k1=1, k2=3), 0.9
    data = demonstrations(env, episodes=30, p_long=0.5, seed=3, gamma=g)
    m = len(data)
    for name in ("before", "after", "action", "next_action", "stream"):
        assert getattr(data, name).shape == (m,), name
    for name in ("reward", "terminal", "mc_return"):
        assert getattr(data, name).shape == (m, 5) and getattr(data, name).dtype == np.float32
    # The transitions replay the dynamics; every episode ends entering G, rewarded and terminal.
    for s, a, s2, r, t in zip(
        data.before, data.action, data.after, data.reward, data.terminal, strict=True
    ):
        nxt, reward, done = env.step(int(s), int(a))
        assert (nxt, reward, done) == (s2, r[0], bool(t[0]))
    assert np.all(data.reward == data.reward[:, :1]) and np.array_equal(data.terminal, data.reward)
    ends = np.flatnonzero(data.next_action == -1)
    assert len(ends) == 30 and np.all(data.after[ends] == env.goal)
    assert np.all(data.reward[ends] == 1) and data.reward.sum() == 30 * 5
    assert np.array_equal(data.stream[ends], np.arange(30))
    assert np.array_equal(
        data.next_action[:-1][data.next_action[:-1] != -1],
        data.action[1:][data.next_action[:-1] != -1],
    )
    # mc_return = gamma^(steps to go before the rewarded transition).
    for e in range(30):
        rows = np.flatnonzero(data.stream == e)
        assert data.before[rows[0]] == env.start
        np.testing.assert_allclose(data.mc_return[rows, 0], g ** np.arange(len(rows))[::-1])
    turns = data.action[data.before == env.branch]
    assert len(turns) == 30 and set(turns) == {LEFT, RIGHT}


def test_demonstrations_branch_choice_follows_p_long() -> None:
    env = BranchingEnv()
    always_long = demonstrations(env, 5, p_long=1.0)
    assert np.all(always_long.action[always_long.before == env.branch] == RIGHT)
    assert len(always_long) == 5 * (env.n1 + env.k2 + 1)
    always_short = demonstrations(env, 5, p_long=0.0)
    assert np.all(always_short.action[always_short.before == env.branch] == LEFT)
    many = demonstrations(env, 2000, p_long=P_LONG, seed=1)
    assert np.mean(many.action[many.before == env.branch] == RIGHT) == pytest.approx(0.8, abs=0.03)
    with pytest.raises(ValueError, match="episodes must be >= 1, got 0"):
        demonstrations(env, 0, 0.5)
    with pytest.raises(ValueError, match=r"p_long must be in \[0, 1\], got 1\.5"):
        demonstrations(env, 3, 1.5)


def test_tabular_q_shape_and_zero_init() -> None:
    q = TabularQ(7)(torch.eye(7))
    assert q.shape == (7, 5, 3) and not q.any()


# -- the S4.5 property, on QTrainer ----------------------------------------------------------------


@pytest.fixture(scope="module")
def trained() -> dict[str, TabularQ]:
    env = BranchingEnv()
    data = demonstrations(env, 40, P_LONG, seed=0, gamma=GAMMA)
    return {m: train_tabular(m, env, data, steps=STEPS, seed=0, gamma=GAMMA) for m in METHODS}


@pytest.mark.parametrize("state", ["branch", "start"])
def test_q_learning_recovers_v_star_where_policy_evaluation_does_not(
    trained: dict[str, TabularQ], state: str
) -> None:
    env = BranchingEnv()
    s = getattr(env, state)
    v_star = optimal_values(env, GAMMA)[s]
    v_pi = behaviour_values(env, GAMMA, P_LONG)[s]
    v = {m: state_values(m, model)[s] for m, model in trained.items()}
    assert v["double_dqn"] == pytest.approx(v_star, rel=0.05)
    for m in ("td0", "mc"):
        assert v[m] < 0.9 * v_star, m
        assert v[m] == pytest.approx(v_pi, rel=0.10), m


def test_greedy_action_at_the_branch_point(trained: dict[str, TabularQ]) -> None:
    env = BranchingEnv()
    with torch.no_grad():
        q_b = {
            m: model(torch.eye(env.n_states))[env.branch] for m, model in trained.items()
        }  # (5, 3)
    # Q-learning prefers the short branch in every class head and values the long one right.
    assert torch.all(q_b["double_dqn"].argmax(dim=-1) == LEFT)
    assert q_b["double_dqn"][:, RIGHT].numpy() == pytest.approx(GAMMA**env.k2, rel=0.05)
    # TD(0) and MC regress every action on one state value: no branch preference at all.
    for m in ("td0", "mc"):
        assert torch.equal(q_b[m][:, LEFT], q_b[m][:, RIGHT]), m
        assert torch.equal(q_b[m][:, FORWARD], q_b[m][:, RIGHT]), m


# -- the CLI ---------------------------------------------------------------------------------------


def _parse(argv: list[str]) -> argparse.Namespace:
    return build_parser().parse_args(["branching", *argv])


def test_cli_writes_values_and_figure(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    args = _parse(["--out", str(out), "--n1", "1", "--k1", "1", "--k2", "3", "--steps", "300"])
    assert args.func(args) == 0
    report = json.loads((out / "values.json").read_text())
    n_states = 1 + 1 + 3 + 2
    assert set(report["values"]) == {"optimal", "behaviour", *METHODS}
    assert all(len(v) == n_states for v in report["values"].values())
    assert report["values"]["optimal"][1] == pytest.approx(GAMMA)
    lines = (out / "values.csv").read_text().splitlines()
    assert lines[0].split(",")[:3] == ["state", "segment", "steps_from_start"]
    assert len(lines) == 1 + n_states and lines[2].split(",")[1] == "B"
    assert (out / "branching.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = capsys.readouterr().out
    assert "Q-learning" in table and "\nB " in table


@pytest.mark.parametrize(
    ("argv", "message"),
    [(["--k1", "5", "--k2", "5"], "k2 must be > k1"), (["--steps", "0"], "steps must be >= 1")],
)
def test_cli_rejects_bad_options(tmp_path, capsys, argv: list[str], message: str) -> None:
    args = _parse(["--out", str(tmp_path / "run"), *argv])
    assert args.func(args) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "run").exists()
