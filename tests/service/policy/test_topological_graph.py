"""The graph, its heap of open directions, and goal sampling."""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.policy.topological_graph import (
    DIRECTION_STEP_RAD,
    DIRECTIONS,
    METHOD_LAMBDAS,
    ScoreWeights,
    TopologicalGraph,
    near_visited,
    sample_goals,
)


def graph_with(n: int, seed: int = 0) -> TopologicalGraph:
    rng = np.random.default_rng(seed)
    g = TopologicalGraph()
    for i in range(n):
        g.add_node(
            rng.uniform(-5, 5, 2),
            rng.uniform(-math.pi, math.pi),
            rng.uniform(0, 1, DIRECTIONS),
            rng.uniform(0, 1, DIRECTIONS),
            parent=i - 1,
        )
    return g


def f_comb(g: TopologicalGraph, w: ScoreWeights, d: np.ndarray) -> np.ndarray:
    """The seed's Eq. 1 written out term by term, independently of TopologicalGraph.scores."""
    out = np.empty_like(g.values)
    for n in range(len(g)):
        for i in range(DIRECTIONS):
            D = g.detections[n, i]
            detector = (1.0 + D) if D >= 0.5 else 0.0
            out[n, i] = w.l1 * g.values[n, i] + w.l2 * detector + 0.05 * w.l3 * max(10 - d[n, i], 0)
    return out


def test_scores_are_eq1() -> None:
    g = graph_with(4)
    d = np.random.default_rng(1).uniform(0, 14, (4, DIRECTIONS))
    for lam in METHOD_LAMBDAS.values():
        w = ScoreWeights(*lam)
        np.testing.assert_allclose(g.scores(w, d), f_comb(g, w, d))


def test_pop_order_follows_f_comb_and_popped_entries_are_gone() -> None:
    g = graph_with(3)
    d = np.random.default_rng(2).uniform(0, 12, (3, DIRECTIONS))
    w = ScoreWeights()
    expected = f_comb(g, w, d)
    order = np.argsort(-expected, axis=None, kind="stable")
    popped = []
    for k in range(3 * DIRECTIONS):
        assert g.heap_size == 3 * DIRECTIONS - k  # 12N - pops
        node, direction, score = g.pop(g.scores(w, d))
        assert score == pytest.approx(expected[node, direction])
        assert not g.open[node, direction]
        popped.append(node * DIRECTIONS + direction)
    assert popped == list(order)
    assert g.pop(g.scores(w, d)) is None and g.heap_size == 0


def test_heap_size_after_pops_and_new_nodes() -> None:
    g = graph_with(1)
    w = ScoreWeights()
    g.pop(g.scores(w, np.zeros((1, DIRECTIONS))))
    g.add_node((0, 0), 0.0, np.zeros(DIRECTIONS))
    assert g.heap_size == 11 * 1 + 12  # the seed's 11N + 1 at the next pop, with N = 2
    assert len(g) == 2


def test_topological_exploration_pops_the_nearest_open_direction() -> None:
    g = graph_with(5, seed=3)
    d = np.random.default_rng(4).uniform(0.5, 9.5, (5, DIRECTIONS))
    w = ScoreWeights(*METHOD_LAMBDAS["topological_exploration"])
    for _ in range(10):
        node, direction, _ = g.pop(g.scores(w, d))
        remaining = np.where(g.open, d, np.inf)
        assert d[node, direction] <= remaining.min()


def test_spatial_term_changes_when_the_agent_moves() -> None:
    g = TopologicalGraph()
    g.add_node((0.0, 0.0), 0.0, np.zeros(DIRECTIONS))
    w = ScoreWeights(*METHOD_LAMBDAS["topological_exploration"])
    proposals = g.proposal_points(1.5)
    near_east = np.linalg.norm(proposals - np.array([2.0, 0.0]), axis=-1)
    near_west = np.linalg.norm(proposals - np.array([-2.0, 0.0]), axis=-1)
    east = g.scores(w, near_east)
    west = g.scores(w, near_west)
    assert not np.allclose(east, west)
    assert int(np.argmax(east)) == 0  # direction 0 faces +x, toward the agent in the east
    assert int(np.argmax(west)) == 6  # direction 6 faces -x


def test_proposal_points_follow_the_direction_convention() -> None:
    g = TopologicalGraph()
    g.add_node((1.0, 2.0), math.pi / 2, np.zeros(DIRECTIONS))
    p = g.proposal_points(2.0)[0]
    np.testing.assert_allclose(p[0], [1.0, 4.0], atol=1e-12)  # direction 0 = the pose heading
    np.testing.assert_allclose(p[3], [-1.0, 2.0], atol=1e-12)  # + 90 degrees, CCW
    assert g.direction_heading(0, 3) == pytest.approx(math.pi / 2 + 3 * DIRECTION_STEP_RAD)


def test_sampled_goals_lie_in_the_wedge_and_are_deterministic() -> None:
    node, heading = np.array([0.5, -1.0]), 2.0
    goals = sample_goals(node, heading, np.random.default_rng(7), k=100)
    again = sample_goals(node, heading, np.random.default_rng(7), k=100)
    np.testing.assert_array_equal(goals, again)
    rel = goals - node
    r = np.linalg.norm(rel, axis=1)
    assert ((r >= 1.0) & (r <= 2.0)).all()
    off = np.angle(np.exp(1j * (np.arctan2(rel[:, 1], rel[:, 0]) - heading)))
    assert np.abs(off).max() <= math.radians(7) + 1e-12
    assert np.abs(off).max() > math.radians(5)  # the wedge is used, not a single ray
    assert len(np.unique(goals, axis=0)) == 100


def test_near_visited() -> None:
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]])
    visited = np.array([[0.5, 0.0], [3.95, 0.0]])
    np.testing.assert_array_equal(near_visited(pts, visited, 0.9), [True, True, False])
    assert not near_visited(pts, np.zeros((0, 2)), 0.9).any()


def test_add_node_rejects_bad_input() -> None:
    g = TopologicalGraph()
    with pytest.raises(ValueError, match="12 finite"):
        g.add_node((0, 0), 0.0, np.zeros(11))
    with pytest.raises(ValueError, match="12 finite"):
        g.add_node((0, 0), 0.0, np.full(12, np.nan))
    with pytest.raises(ValueError, match="parent"):
        g.add_node((0, 0), 0.0, np.zeros(12), parent=3)
