"""Pseudo-labels: the tours as Q-learning transitions (seed S2.4 items 2-3).

A transition of view v is the image pair (n, v) -> (n + 1, v) of consecutive steps of one tour:
its action is the inverse model's pseudo-action, its reward per class is the detector's verdict
on the AFTER frame (score above a per-class threshold), and terminal = reward. The Table S6
ablations swap one ingredient for the ground truth: true actions, noise-free detections, or
rewards from the success criterion (geodesic distance < 1 m).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from client.vocabulary import CATEGORIES, MOVE_ACTIONS, is_category_name
from sim_runner.learning.formats import config_from_dict, config_to_dict
from sim_runner.learning.labels.rewards import (
    DEFAULT_THRESHOLDS,
    DETECTOR_SCALE,
    area_rewards,
    class_threshold,
)
from sim_runner.learning.rows import ArrayRows

#: The success criterion's radius (the embedded simulator's): true rewards and the reports use it.
SUCCESS_RADIUS_M = 1.0


@dataclass(frozen=True)
class LabelConfig:
    """How transitions are labelled; the true_* switches are the Table S6 ablations.

    thresholds: per-class score thresholds (reward iff score > threshold), naming every class
    of the tours labelled (the five by default; ``class_thresholds`` for others); views: which views
    make transition streams; true_actions: the recorded action instead of the pseudo-action;
    true_detections: the noise-free score 1 - exp(-visible / detector_scale) instead of
    det_score; true_rewards: reward iff geodesic[n + 1, c] < true_reward_radius_m (every view);
    gamma: only for the Monte-Carlo returns.
    """

    thresholds: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_THRESHOLDS))
    views: tuple[int, ...] = (0, 1, 2, 3)
    true_actions: bool = False
    true_detections: bool = False
    true_rewards: bool = False
    true_reward_radius_m: float = SUCCESS_RADIUS_M
    detector_scale: float = DETECTOR_SCALE
    gamma: float = 0.99

    def __post_init__(self) -> None:
        bad = {
            c: t for c, t in self.thresholds.items() if not is_category_name(c) or not 0 <= t <= 1
        }
        if bad or not self.thresholds:
            raise ValueError(f"thresholds must be class names -> [0, 1], got {self.thresholds}")
        if not self.views or min(self.views) < 0 or len(set(self.views)) != len(self.views):
            raise ValueError(f"views must be distinct view indices, got {self.views}")
        if not 0.0 <= self.gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {self.gamma}")
        if self.detector_scale <= 0:
            raise ValueError(f"detector_scale must be > 0, got {self.detector_scale}")

    def threshold_array(self, classes: tuple[str, ...] = CATEGORIES) -> np.ndarray:
        """(C,) thresholds of classes, in their order; ValueError for a class without one."""
        missing = [c for c in classes if c not in self.thresholds]
        if missing:
            raise ValueError(f"thresholds name no {', '.join(missing)}: {self.thresholds}")
        return np.array([self.thresholds[c] for c in classes], dtype=np.float64)

    def to_dict(self) -> dict[str, Any]:
        return config_to_dict(self, ("views",))

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> LabelConfig:
        return config_from_dict(cls, d, ("views",))


@dataclass
class Transitions(ArrayRows):
    """M transitions, grouped by stream (one per tour and view), in time order within each;
    len: M; subset(mask): those where mask (M,) bool (or at an index array), the precomputed
    next_action and mc_return kept as they were on the full streams.

    before, after (M,) int64: flat frame indices n * V + v into the features seen as
    (N * V, C, fh, fw); action (M,) int64 (MOVE_ACTIONS order); reward, terminal (M, K) float32
    in {0, 1} (terminal = reward; K the tours' classes); next_action (M,) int64, the stream's
    next action, -1 at the stream's end; mc_return (M, K) float32, the discounted return to the
    class's first terminal (0 when none before the stream ends); stream (M,) int64.
    """

    before: np.ndarray
    after: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    terminal: np.ndarray
    next_action: np.ndarray
    mc_return: np.ndarray
    stream: np.ndarray


def frame_scores(tours: Any, config: LabelConfig) -> np.ndarray:
    """Detector scores (N, V, 5) the rewards threshold: det_score, or the noise-free
    1 - exp(-visible / detector_scale) with config.true_detections."""
    if config.true_detections:
        return 1.0 - np.exp(-np.asarray(tours.visible, dtype=np.float64) / config.detector_scale)
    return np.asarray(tours.det_score, dtype=np.float64)


def frame_rewards(tours: Any, config: LabelConfig) -> np.ndarray:
    """Reward (N, V, 5) float32 in {0, 1} of arriving at frame (n, v).

    A video dataset's rewards are its detections' (the reward rule its manifest records: the
    class's confident detections cover more than min_area of the view); it has no ground
    truth for the true_* switches.
    """
    if getattr(tours, "is_video", False):
        if config.true_detections or config.true_rewards:
            raise ValueError(
                f"{tours.root} was ingested from videos: it has no ground truth for "
                "true detections or true rewards"
            )
        return area_rewards(tours.det_area, tours.manifest["detections"]["min_area"])
    if config.true_rewards:
        close = np.asarray(tours.geodesic) < config.true_reward_radius_m  # (N, 5)
        views = np.asarray(tours.det_score).shape[1]
        return np.repeat(close[:, None, :], views, axis=1).astype(np.float32)
    classes = tuple(getattr(tours, "classes", CATEGORIES))
    return (frame_scores(tours, config) > config.threshold_array(classes)).astype(np.float32)


def _mc_returns(terminal: np.ndarray, stream: np.ndarray, gamma: float) -> np.ndarray:
    """(M, 5) G = r if terminal else r + gamma * G_next, 0 past the stream's end.

    With terminal = reward in {0, 1} the only reward collected is the first terminal's, so
    G[i] = gamma ** (j - i) for the first terminal j >= i of the stream, else 0.
    """
    m = len(stream)
    idx = np.arange(m)
    last = np.r_[stream[1:] != stream[:-1], True] if m else np.zeros(0, bool)
    stream_end = np.flatnonzero(last)[stream]  # (M,) index of each stream's last transition
    out = np.zeros(terminal.shape, dtype=np.float32)
    for c in range(terminal.shape[1]):
        at = np.where(terminal[:, c] > 0, idx, m)
        first = np.minimum.accumulate(at[::-1])[::-1]  # first terminal at or after i
        ok = first <= stream_end
        out[ok, c] = gamma ** (first[ok] - idx[ok])
    return out


def build_transitions(
    tours: Any, pseudo_actions: np.ndarray | None, config: LabelConfig
) -> Transitions:
    """Every (n, v) -> (n + 1, v) pair of consecutive steps of one tour, for v in config.views.

    tours: reads action (N,), det_score / visible (N, V, 5), geodesic (N, 5); pseudo_actions:
    (N, V) int8 from inverse_model.predict_actions (may be None with config.true_actions).
    Ordered by tour, then view, then time; steps after a class's first terminal still make
    transitions.
    """
    action = np.asarray(tours.action).astype(np.int64)
    count, nviews = np.asarray(tours.det_score).shape[:2]
    if len(action) != count:
        raise ValueError(f"tours.action has {len(action)} steps, det_score {count}")
    if count and action[-1] != -1:
        raise ValueError("the last step must end a tour (action -1)")
    if max(config.views) >= nviews:
        raise ValueError(f"views {config.views} out of range of {nviews} views")
    views = np.asarray(config.views, dtype=np.int64)
    steps = np.flatnonzero(action != -1)
    tour_index = np.cumsum(np.r_[True, action[:-1] == -1]) - 1  # (N,) which tour a step is in
    n = np.repeat(steps, len(views))
    slot = np.tile(np.arange(len(views)), len(steps))  # position of the view in config.views
    order = np.lexsort((n, slot, tour_index[n]))  # tour, then view, then time
    n, v = n[order], views[slot[order]]
    _, stream = np.unique(tour_index[n] * len(views) + slot[order], return_inverse=True)
    stream = stream.astype(np.int64)

    if config.true_actions:
        act = action[n]
        if len(act) and act.min() < 0:
            raise ValueError("these tours have no true actions (ingested from videos?)")
    else:
        if pseudo_actions is None:
            raise ValueError("pseudo_actions are needed unless config.true_actions")
        pseudo = np.asarray(pseudo_actions)
        if pseudo.shape != (count, nviews):
            raise ValueError(f"pseudo_actions must be ({count}, {nviews}), got {pseudo.shape}")
        act = pseudo[n, v].astype(np.int64)
        if len(act) and (act.min() < 0 or act.max() >= len(MOVE_ACTIONS)):
            raise ValueError(f"pseudo_actions lack an action for some pair of views {views}")

    reward = frame_rewards(tours, config)[n + 1, v]  # (M, 5) on the after-frame
    next_action = np.full(len(n), -1, dtype=np.int64)
    same = stream[1:] == stream[:-1]
    next_action[:-1][same] = act[1:][same]
    return Transitions(
        before=n * nviews + v,
        after=(n + 1) * nviews + v,
        action=act,
        reward=reward,
        terminal=reward.copy(),
        next_action=next_action,
        mc_return=_mc_returns(reward, stream, config.gamma),
        stream=stream,
    )


def _ratio(num: float, den: float) -> float | None:
    return float(num / den) if den else None


def label_report(
    transitions: Transitions, tours: Any, radius_m: float = SUCCESS_RADIUS_M
) -> dict[str, Any]:
    """How good the labels are, against the ground truth the tours carry (JSON-able).

    Pseudo-action agreement with the true actions per view and overall; per class the reward
    rate, the true reward rate (geodesic at the after-frame < radius_m), the rewards' precision
    and recall against it per transition and per after-step (rewarded in any view: a close
    object behind the agent is no miss of the thresholds), and how many transitions are
    terminal.
    """
    nviews = np.asarray(tours.det_score).shape[1]
    n, v = transitions.before // nviews, transitions.before % nviews
    true_action = np.asarray(tours.action)[n]
    if len(true_action) and true_action.min() < 0:  # videos: no true actions to agree with
        return _video_label_report(transitions, _classes(tours))
    agree = transitions.action == true_action
    geodesic = np.asarray(tours.geodesic)
    true = geodesic[transitions.after // nviews] < radius_m  # (M, 5)
    given = transitions.reward > 0
    steps, where = np.unique(transitions.after // nviews, return_inverse=True)
    step_given = np.zeros((len(steps), given.shape[1]), dtype=bool)
    np.logical_or.at(step_given, where, given)
    step_true = geodesic[steps] < radius_m  # (S, 5)
    report: dict[str, Any] = {
        "transitions": len(transitions),
        "streams": len(np.unique(transitions.stream)),
        "action_agreement": _ratio(agree.sum(), len(agree)),
        "action_agreement_per_view": {
            str(view): _ratio(agree[v == view].sum(), (v == view).sum())
            for view in np.unique(v).tolist()
        },
        "action_counts": dict(
            zip(MOVE_ACTIONS, np.bincount(transitions.action, minlength=3).tolist())
        ),
    }
    per_class = (
        "reward_rate",
        "true_reward_rate",
        "precision",
        "recall",
        "step_precision",
        "step_recall",
        "terminal",
    )
    report.update({key: {} for key in per_class})
    for c, name in enumerate(_classes(tours)):
        g, t = given[:, c], true[:, c]
        report["reward_rate"][name] = _ratio(g.sum(), len(g))
        report["true_reward_rate"][name] = _ratio(t.sum(), len(t))
        report["precision"][name] = _ratio((g & t).sum(), g.sum())
        report["recall"][name] = _ratio((g & t).sum(), t.sum())
        sg, st = step_given[:, c], step_true[:, c]
        report["step_precision"][name] = _ratio((sg & st).sum(), sg.sum())
        report["step_recall"][name] = _ratio((sg & st).sum(), st.sum())
        report["terminal"][name] = int((transitions.terminal[:, c] > 0).sum())
    return report


def _classes(tours: Any) -> tuple[str, ...]:
    return tuple(getattr(tours, "classes", CATEGORIES))


def _video_label_report(transitions: Transitions, classes: tuple[str, ...]) -> dict[str, Any]:
    """label_report of transitions without ground truth: sizes, actions, reward rates."""
    return {
        "transitions": len(transitions),
        "streams": len(np.unique(transitions.stream)),
        "action_counts": dict(
            zip(MOVE_ACTIONS, np.bincount(transitions.action, minlength=3).tolist())
        ),
        "reward_rate": {
            name: _ratio(transitions.reward[:, c].sum(), len(transitions))
            for c, name in enumerate(classes)
        },
        "terminal": {
            name: int((transitions.terminal[:, c] > 0).sum()) for c, name in enumerate(classes)
        },
    }


def concat_transitions(parts: list[tuple[Transitions, int]]) -> Transitions:
    """Transitions of several datasets over one input table: each part's before/after shifted
    by its offset (its first row in the table), streams renumbered to stay distinct."""
    out: dict[str, list[np.ndarray]] = {f.name: [] for f in fields(Transitions)}
    streams = 0
    for part, offset in parts:
        for f in fields(Transitions):
            value = getattr(part, f.name)
            if f.name in ("before", "after"):
                value = value + offset
            elif f.name == "stream":
                value = value + streams
            out[f.name].append(value)
        streams += int(part.stream.max()) + 1 if len(part) else 0
    return Transitions(**{k: np.concatenate(v) for k, v in out.items()})


def mix_index(first: int, second: int, second_share: float) -> np.ndarray:
    """Indices into the concatenation of two transition sets (first, then second) in which the
    second makes up second_share of the whole: the smaller side's indices repeated (cycled),
    none dropped. A uniform sample of the index is a batch with that share."""
    if not 0.0 < second_share < 1.0:
        raise ValueError(f"the share must be in (0, 1), got {second_share}")
    if first == 0 or second == 0:
        raise ValueError("mixing needs transitions on both sides")
    a, b = np.arange(first), first + np.arange(second)
    want_b = second_share / (1.0 - second_share) * first  # b's count for a kept whole
    if want_b >= second:
        b = np.resize(b, round(want_b))
    else:
        a = np.resize(a, round(second * (1.0 - second_share) / second_share))
    return np.concatenate([a, b])


def _best_f1_threshold(score: np.ndarray, positive: np.ndarray) -> float | None:
    """The threshold t maximising F1 of (score > t) against positive, midway between two
    distinct scores (the higher on ties); None without positives or distinct scores."""
    if not positive.any():
        return None
    order = np.argsort(-score, kind="stable")
    s, p = score[order], positive[order]
    cut = np.flatnonzero(s[:-1] > s[1:])  # predict the first i + 1 steps positive
    if len(cut) == 0:
        return None
    tp = np.cumsum(p)[cut]
    f1 = 2.0 * tp / (cut + 1 + p.sum())
    i = cut[int(np.argmax(f1))]
    return float(0.5 * (s[i] + s[i + 1]))


def fit_reward_thresholds(tours: Any, radius_m: float = SUCCESS_RADIUS_M) -> dict[str, float]:
    """Per-class thresholds on det_score (max over views) that best separate the steps with
    geodesic < radius_m from the rest, on a labelled split (e.g. E_train active frames).

    Maximises F1 rather than balanced accuracy: rewards are rare, and balanced accuracy, fed
    by the many easy far-away negatives, picks low thresholds that reward every glimpse. A
    class without close steps (or without distinct scores) keeps its DEFAULT_THRESHOLDS value.
    """
    score = np.asarray(tours.det_score, dtype=np.float64).max(axis=1)  # (N, C)
    close = np.asarray(tours.geodesic) < radius_m  # (N, C)
    out = {}
    for c, name in enumerate(_classes(tours)):
        t = _best_f1_threshold(score[:, c], close[:, c])
        out[name] = class_threshold(name) if t is None else t
    return out
