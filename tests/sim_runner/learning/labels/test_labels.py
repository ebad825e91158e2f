"""Pseudo-labels on hand-made tours: two tours (4 and 3 steps), two views, answers by hand."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from sim_runner.learning.labels.pseudo_labels import (
    LabelConfig,
    Transitions,
    build_transitions,
    fit_reward_thresholds,
    label_report,
)
from sim_runner.learning.labels.rewards import DEFAULT_THRESHOLDS

BED, CHAIR, COUCH, TABLE, TOILET = range(5)
G = 0.99


@dataclass
class FakeTours:
    """The arrays of a Tours the labels read (N steps, V views)."""

    action: np.ndarray  # (N,) int8
    det_score: np.ndarray  # (N, V, 5)
    visible: np.ndarray  # (N, V, 5)
    geodesic: np.ndarray  # (N, 5)


def tiny() -> FakeTours:
    """Tour A = steps 0-3 (actions F, L, R), tour B = steps 4-6 (F, F); V = 2."""
    action = np.array([0, 1, 2, -1, 0, 0, -1], np.int8)
    det = np.zeros((7, 2, 5), np.float32)
    det[0, 0, BED] = 1.0  # a before-frame only: rewards nothing
    det[1, 0, BED] = 0.94  # under bed's 0.95 ...
    det[1, 0, CHAIR] = 0.94  # ... over chair's 0.92
    det[2, 0, BED] = 0.99
    det[1, 0, COUCH] = det[3, 0, COUCH] = 0.98  # two terminals in one stream
    det[3, 1, TOILET] = 0.95  # at the end of the view-1 stream of tour A
    det[4, 0, BED] = 1.0  # the first frame of tour B: no transition arrives there
    visible = np.zeros((7, 2, 5), np.float32)
    visible[1, 0, CHAIR] = 0.2  # the noise-free score agrees here ...
    visible[2, 0, BED] = 0.001  # ... but not here (0.05) ...
    visible[5, 1, TABLE] = 0.2  # ... nor here (1.0, the detector missed it)
    geodesic = np.full((7, 5), 5.0, np.float32)
    geodesic[2, TOILET] = 0.5
    geodesic[:, COUCH] = np.inf
    return FakeTours(action, det, visible, geodesic)


# view 0 and view 1 pseudo-actions; -1 at tour ends.
PSEUDO = np.array([[0, 2], [1, 2], [2, 0], [-1, -1], [1, 0], [2, 1], [-1, -1]], np.int8)


def test_streams_flat_indices_and_no_transition_crosses_a_tour():
    tr = build_transitions(tiny(), PSEUDO, LabelConfig(views=(0, 1)))
    assert len(tr) == 10
    n = np.array([0, 1, 2, 0, 1, 2, 4, 5, 4, 5])
    v = np.array([0, 0, 0, 1, 1, 1, 0, 0, 1, 1])
    assert tr.before.tolist() == (n * 2 + v).tolist()
    assert tr.after.tolist() == ((n + 1) * 2 + v).tolist()
    assert tr.stream.tolist() == [0, 0, 0, 1, 1, 1, 2, 2, 3, 3]
    assert tr.before.dtype == tr.after.dtype == tr.action.dtype == np.int64
    assert tr.reward.dtype == tr.terminal.dtype == tr.mc_return.dtype == np.float32
    assert 3 * 2 not in tr.before.tolist()  # step 3 ends tour A: no 3 -> 4 pair


def test_actions_and_next_action_per_view_stream():
    tr = build_transitions(tiny(), PSEUDO, LabelConfig(views=(0, 1)))
    assert tr.action.tolist() == [0, 1, 2, 2, 2, 0, 1, 2, 0, 1]
    assert tr.next_action.tolist() == [1, 2, -1, 2, 0, -1, 2, -1, 1, -1]


def test_rewards_on_the_after_frame_with_per_class_thresholds():
    tr = build_transitions(tiny(), PSEUDO, LabelConfig(views=(0, 1)))
    expected = np.zeros((10, 5), np.float32)
    expected[0, CHAIR] = 1  # after (1, 0): chair 0.94 > 0.92, bed 0.94 < 0.95
    expected[0, COUCH] = expected[2, COUCH] = 1  # after (1, 0) and (3, 0)
    expected[1, BED] = 1  # after (2, 0)
    expected[5, TOILET] = 1  # after (3, 1)
    np.testing.assert_array_equal(tr.reward, expected)
    np.testing.assert_array_equal(tr.terminal, tr.reward)
    # A threshold is a class's own: raising chair's removes exactly that reward.
    config = LabelConfig(views=(0, 1), thresholds={**DEFAULT_THRESHOLDS, "chair": 0.95})
    higher = build_transitions(tiny(), PSEUDO, config)
    assert higher.reward.sum() == tr.reward.sum() - 1 and higher.reward[0, CHAIR] == 0


def test_monte_carlo_returns_stop_at_each_class_first_terminal():
    tr = build_transitions(tiny(), PSEUDO, LabelConfig(views=(0, 1)))
    mc = tr.mc_return
    np.testing.assert_allclose(mc[:3, BED], [G, 1, 0], rtol=1e-6)  # terminal in the middle
    np.testing.assert_allclose(mc[:3, CHAIR], [1, 0, 0], rtol=1e-6)
    np.testing.assert_allclose(mc[:3, COUCH], [1, G, 1], rtol=1e-6)  # two terminals
    np.testing.assert_allclose(mc[3:6, TOILET], [G * G, G, 1], rtol=1e-6)  # at the end
    # Nothing leaks across streams: view 0 of tour A has no toilet reward, tour B none at all.
    assert mc[:3, TOILET].sum() == 0 and mc[6:].sum() == 0
    gamma = build_transitions(tiny(), PSEUDO, LabelConfig(views=(0, 1), gamma=0.5)).mc_return
    np.testing.assert_allclose(gamma[3:6, TOILET], [0.25, 0.5, 1])


def _unchanged(a: Transitions, b: Transitions, *names: str) -> None:
    for name in names:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_true_actions_changes_only_the_actions():
    base = build_transitions(tiny(), PSEUDO, LabelConfig(views=(0, 1)))
    tr = build_transitions(tiny(), None, LabelConfig(views=(0, 1), true_actions=True))
    assert tr.action.tolist() == [0, 1, 2, 0, 1, 2, 0, 0, 0, 0]
    assert tr.next_action.tolist() == [1, 2, -1, 1, 2, -1, 0, -1, 0, -1]
    _unchanged(base, tr, "before", "after", "reward", "terminal", "mc_return", "stream")
    with pytest.raises(ValueError, match="pseudo_actions"):
        build_transitions(tiny(), None, LabelConfig(views=(0, 1)))


def test_true_detections_changes_only_the_rewards():
    base = build_transitions(tiny(), PSEUDO, LabelConfig(views=(0, 1)))
    tr = build_transitions(tiny(), PSEUDO, LabelConfig(views=(0, 1), true_detections=True))
    expected = np.zeros((10, 5), np.float32)
    expected[0, CHAIR] = 1  # visible 0.2 at (1, 0)
    expected[8, TABLE] = 1  # visible 0.2 at (5, 1) (tour B, view 1, 4 -> 5): a detector miss
    np.testing.assert_array_equal(tr.reward, expected)
    np.testing.assert_array_equal(tr.terminal, expected)
    _unchanged(base, tr, "before", "after", "action", "next_action", "stream")


def test_true_rewards_use_the_after_geodesic_in_every_view():
    base = build_transitions(tiny(), PSEUDO, LabelConfig(views=(0, 1)))
    tr = build_transitions(tiny(), PSEUDO, LabelConfig(views=(0, 1), true_rewards=True))
    expected = np.zeros((10, 5), np.float32)
    expected[[1, 4], TOILET] = 1  # after step 2 in both views
    np.testing.assert_array_equal(tr.reward, expected)
    np.testing.assert_allclose(tr.mc_return[3:6, TOILET], [G, 1, 0], rtol=1e-6)
    _unchanged(base, tr, "before", "after", "action", "next_action", "stream")
    wide = build_transitions(
        tiny(), PSEUDO, LabelConfig(views=(0, 1), true_rewards=True, true_reward_radius_m=6.0)
    )
    assert wide.reward[:, COUCH].sum() == 0 and wide.reward[:, BED].all()


def test_views_subset_and_pseudo_actions_must_cover_them():
    tr = build_transitions(tiny(), PSEUDO, LabelConfig(views=(1,)))
    assert tr.before.tolist() == [1, 3, 5, 9, 11] and tr.stream.tolist() == [0, 0, 0, 1, 1]
    front_only = PSEUDO.copy()
    front_only[:, 1] = -1
    with pytest.raises(ValueError, match="lack an action"):
        build_transitions(tiny(), front_only, LabelConfig(views=(0, 1)))
    with pytest.raises(ValueError, match="out of range"):
        build_transitions(tiny(), PSEUDO, LabelConfig(views=(0, 2)))
    # Thresholds may name any classes; labelling needs one for each class of the tours.
    with pytest.raises(ValueError, match="thresholds name no chair, couch, dining_table, toilet"):
        build_transitions(tiny(), PSEUDO, LabelConfig(views=(0,), thresholds={"bed": 0.9}))
    for bad in ({"bed": 1.5}, {"tv monitor": 0.9}, {}):
        with pytest.raises(ValueError, match="thresholds must be class names"):
            LabelConfig(thresholds=bad)


def test_subset_keeps_the_stream_labels():
    tr = build_transitions(tiny(), PSEUDO, LabelConfig(views=(0, 1)))
    part = tr.subset(tr.stream == 1)
    assert len(part) == 3 and part.before.tolist() == [1, 3, 5]
    assert part.next_action.tolist() == [2, 0, -1]
    np.testing.assert_allclose(part.mc_return[:, TOILET], [G * G, G, 1], rtol=1e-6)


def test_label_report_against_the_ground_truth():
    tours = tiny()
    tours.geodesic[3, COUCH] = 0.5  # one of the two couch rewards is right
    tours.geodesic[6, CHAIR] = 0.5  # a close chair no reward saw
    tr = build_transitions(tours, PSEUDO, LabelConfig(views=(0, 1)))
    r = label_report(tr, tours)
    assert r["transitions"] == 10 and r["streams"] == 4
    # view 0: pseudo [0, 1, 2, 1, 2] vs true [0, 1, 2, 0, 0]; view 1: [2, 2, 0, 0, 1] vs same.
    assert r["action_agreement_per_view"] == {"0": 0.6, "1": 0.2}
    assert r["action_agreement"] == 0.4
    assert r["action_counts"] == {"move_forward": 3, "turn_left": 3, "turn_right": 4}
    assert r["reward_rate"]["couch"] == 0.2 and r["terminal"]["couch"] == 2
    # Close at step 3 in both views; the detector saw it in view 0 only.
    assert r["precision"]["couch"] == 0.5 and r["recall"]["couch"] == 0.5
    # Per after-step (any view): steps 1 and 3 rewarded, step 3 close.
    assert r["step_precision"]["couch"] == 0.5 and r["step_recall"]["couch"] == 1.0
    assert r["precision"]["chair"] == 0.0 and r["recall"]["chair"] == 0.0
    # Toilet: the true reward arrives at step 2 in both views, the detector saw step 3.
    assert r["true_reward_rate"]["toilet"] == 0.2 and r["recall"]["toilet"] == 0.0
    assert r["step_precision"]["toilet"] == 0.0 and r["step_recall"]["toilet"] == 0.0
    assert r["precision"]["dining_table"] is None and r["recall"]["dining_table"] is None


def test_calibrate_thresholds_maximises_f1_over_the_best_view():
    n = 6
    det = np.zeros((n, 2, 5), np.float32)
    geodesic = np.full((n, 5), 5.0, np.float32)
    det[:, 1, BED] = [0.99, 0.97, 0.96, 0.5, 0.3, 0.0]  # view 1 is the best view
    det[:, 0, BED] = 0.1
    geodesic[:2, BED] = 0.5  # the two highest are close: cut between 0.97 and 0.96
    det[:, 0, CHAIR] = [0.9, 0.8, 0.7, 0.6, 0.5, 0.4]
    geodesic[[0, 1, 3], CHAIR] = 0.5  # F1 0.8 at > 0.75, 0.857 at > 0.55
    tours = FakeTours(np.r_[np.zeros(n - 1), -1].astype(np.int8), det, det, geodesic)
    thresholds = fit_reward_thresholds(tours)
    assert thresholds["bed"] == pytest.approx(0.965)
    assert thresholds["chair"] == pytest.approx(0.55)
    assert thresholds["toilet"] == DEFAULT_THRESHOLDS["toilet"]  # no close steps
    assert fit_reward_thresholds(tours, radius_m=0.1) == DEFAULT_THRESHOLDS
    LabelConfig(thresholds=thresholds)  # usable as a config


def test_mixing_two_transition_sets_repeats_the_smaller_side_to_the_share() -> None:
    from sim_runner.learning.labels.pseudo_labels import mix_index

    idx = mix_index(100, 10, 0.5)  # 10 video transitions against 100: cycled to 100
    assert len(idx) == 200 and (idx >= 100).sum() == 100
    assert set(idx[idx >= 100].tolist()) == set(range(100, 110))
    idx = mix_index(100, 10, 0.05)  # already over 5%: the first side grows instead
    assert (idx >= 100).sum() == 10 and abs((idx >= 100).mean() - 0.05) < 0.001
    with pytest.raises(ValueError, match="share"):
        mix_index(10, 10, 1.0)


def test_concatenated_transitions_index_one_table_and_keep_streams_apart() -> None:
    from sim_runner.learning.labels.pseudo_labels import Transitions, concat_transitions

    def part(m: int) -> Transitions:
        z = np.zeros((m, 5), np.float32)
        ar = np.arange(m, dtype=np.int64)
        return Transitions(ar, ar + 1, ar % 3, z, z, ar, z, ar // 2)

    both = concat_transitions([(part(4), 0), (part(3), 40)])
    assert both.before.tolist() == [0, 1, 2, 3, 40, 41, 42]
    assert both.stream.tolist() == [0, 0, 1, 1, 2, 2, 3]
