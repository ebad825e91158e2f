"""ObjectGoal metrics: SPL, success, difficulty bins, episode records and their summary.

Pure numpy (no plotting, no HTTP). Distances are metres; SPL and success are fractions in
[0, 1]. The protocol (docs/evaluation.md, "An episode, and how it is scored"): success within
1 m (geodesic) of an instance of the target category; SPL = S * l / max(l, p) (habitat-lab),
l the start's geodesic distance to the success region; difficulty by the start's geodesic
distance to the goal itself: easy <= 3 m, medium 3-5 m, hard 5-15 m.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from client.vocabulary import CATEGORIES, is_category_name

DIFFICULTIES: tuple[str, ...] = ("easy", "medium", "hard")
#: Upper bounds (inclusive, metres) of the easy and medium bins; hard is everything above.
EASY_MAX_M = 3.0
MEDIUM_MAX_M = 5.0
#: "none": the agent never stops (calibration runs: the whole trajectory is recorded).
STOP_MODES: tuple[str, ...] = ("oracle", "policy", "none")
OUTCOMES: tuple[str, ...] = ("success", "failure")
METRICS: tuple[str, ...] = ("spl", "success")
#: An SPL stored in a record must match spl() of its own fields to this tolerance.
_SPL_ATOL = 1e-6


def difficulty(distance_m: float) -> str:
    """Difficulty bin of an episode from its start's geodesic distance to the goal (metres).

    easy: d <= 3, medium: 3 < d <= 5, hard: d > 5 (the episode sampler keeps d <= 15).
    """
    if not math.isfinite(distance_m) or distance_m < 0:
        raise ValueError(f"distance must be finite and >= 0 m, got {distance_m}")
    if distance_m <= EASY_MAX_M:
        return "easy"
    if distance_m <= MEDIUM_MAX_M:
        return "medium"
    return "hard"


def path_length(positions_xy: np.ndarray) -> float:
    """Metres travelled along a trajectory: the sum of its step lengths.

    positions_xy: (T, 2) world positions in metres, start first; T <= 1 gives 0.
    """
    pts = np.asarray(positions_xy, dtype=np.float64)
    if pts.size == 0:
        return 0.0
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"positions must have shape (T, 2), got {pts.shape}")
    if not np.isfinite(pts).all():
        raise ValueError("positions must be finite")
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


def spl(success: bool, shortest_m: float, travelled_m: float) -> float:
    """Success weighted by path length, S * l / max(l, p), in [0, 1] (habitat-lab).

    shortest_m: l, the start's geodesic distance to the success region; travelled_m: p, metres
    moved. max(l, p) caps SPL at 1 (a path can come out a little shorter than the grid's
    geodesic). A success with l == p == 0 (started in the success region and stopped) is a
    perfect episode: 1.
    """
    for name, value in (("shortest_m", shortest_m), ("travelled_m", travelled_m)):
        if not math.isfinite(value) or value < 0:
            raise ValueError(f"{name} must be finite and >= 0, got {value}")
    if not success:
        return 0.0
    denom = max(shortest_m, travelled_m)
    return 1.0 if denom == 0.0 else shortest_m / denom


def _pairs(points: Iterable[Sequence[float]], name: str) -> list[tuple[float, float]]:
    """Normalise an iterable of (x, y) to a list of float pairs (lists, tuples or an array)."""
    out = []
    for p in points:
        if len(p) != 2:
            raise ValueError(f"{name} entries must be (x, y), got {p!r}")
        out.append((float(p[0]), float(p[1])))
    return out


@dataclass(frozen=True)
class EpisodeRecord:
    """One episode's outcome for one method, JSON-serialisable (to_dict / from_dict).

    start: (x, y, heading_rad) in the world frame; shortest_m: l of SPL, the start's geodesic
    metres to the success region; goal_distance_m: the start's geodesic metres to the goal
    itself, which the difficulty bins use; travelled_m: p, metres moved; final_distance_m:
    geodesic metres to the nearest goal instance at the end; path_xy: positions after each step,
    start first, metres; goals_xy: short-term goals pursued, metres; timings_s: seconds spent
    per stage (render, mapping, http, ...). Fields are normalised to plain Python types on
    construction (numpy scalars and arrays are accepted), and checked for consistency
    (difficulty from goal_distance_m, SPL from spl()).

    A record written before goal_distance_m existed measured l to the goal itself: it loads with
    goal_distance_m None and its own l for both (``legacy_l``).
    """

    episode_id: str
    scene_id: str
    category: str
    method: str
    stop: str
    start: tuple[float, float, float]
    shortest_m: float
    difficulty: str
    success: bool
    spl: float
    travelled_m: float
    steps: int
    final_distance_m: float
    outcome: str
    failure_cause: str | None
    actions: list[str]
    path_xy: list[tuple[float, float]]
    goals_xy: list[tuple[float, float]] = field(default_factory=list)
    timings_s: dict[str, float] = field(default_factory=dict)
    # One entry per semantic-reasoning step: {"step", "travelled_m", "distance_m", "detections":
    # [[score, distance_m or None], ...] of the target category}; what `calibrate` replays.
    reasoning: list[dict[str, Any]] = field(default_factory=list)
    goal_distance_m: float | None = None

    def __post_init__(self) -> None:
        # Normalise first so equality, hashing of the key and json.dumps see plain types.
        norm: dict[str, Any] = {
            "episode_id": str(self.episode_id),
            "scene_id": str(self.scene_id),
            "start": tuple(float(v) for v in self.start),
            "shortest_m": float(self.shortest_m),
            "success": bool(self.success),
            "spl": float(self.spl),
            "travelled_m": float(self.travelled_m),
            "steps": int(self.steps),
            "final_distance_m": float(self.final_distance_m),
            "actions": [str(a) for a in self.actions],
            "path_xy": _pairs(self.path_xy, "path_xy"),
            "goals_xy": _pairs(self.goals_xy, "goals_xy"),
            "timings_s": {str(k): float(v) for k, v in self.timings_s.items()},
            "reasoning": [_reasoning_step(r) for r in self.reasoning],
            "goal_distance_m": None
            if self.goal_distance_m is None
            else float(self.goal_distance_m),
        }
        for name, value in norm.items():
            object.__setattr__(self, name, value)
        self._validate()

    def _validate(self) -> None:
        ctx = f"episode {self.scene_id}/{self.episode_id} ({self.method})"
        for name in ("episode_id", "scene_id"):
            if "\x00" in getattr(self, name):
                # Python 3.10's csv module can neither write nor read one.
                raise ValueError(f"{ctx!r}: {name} holds a NUL character, which no CSV keeps")
        if len(self.start) != 3:
            raise ValueError(f"{ctx}: start must be (x, y, heading_rad), got {self.start}")
        if not is_category_name(self.category):
            raise ValueError(f"{ctx}: category {self.category!r} is not a class name")
        if self.stop not in STOP_MODES:
            raise ValueError(f"{ctx}: stop {self.stop!r} not in {STOP_MODES}")
        if self.goal_distance_m is not None and not (
            self.goal_distance_m >= self.shortest_m - 1e-9
        ):
            raise ValueError(
                f"{ctx}: goal_distance_m {self.goal_distance_m} is shorter than l = shortest_m "
                f"{self.shortest_m} (the success region surrounds the goal)"
            )
        binned = self.binned_distance_m
        if self.difficulty != difficulty(binned):
            raise ValueError(
                f"{ctx}: difficulty {self.difficulty!r} disagrees with the goal distance "
                f"{binned} ({difficulty(binned)!r})"
            )
        if self.outcome != ("success" if self.success else "failure"):
            raise ValueError(f"{ctx}: outcome {self.outcome!r} disagrees with success")
        if self.success and self.failure_cause is not None:
            raise ValueError(f"{ctx}: a success has no failure_cause")
        if not self.success and not self.failure_cause:
            raise ValueError(f"{ctx}: a failure needs a failure_cause")
        expected = spl(self.success, self.shortest_m, self.travelled_m)
        if abs(self.spl - expected) > _SPL_ATOL:
            raise ValueError(f"{ctx}: spl {self.spl} != S * l / max(l, p) = {expected}")
        if self.steps < 0:
            raise ValueError(f"{ctx}: steps must be >= 0, got {self.steps}")
        # inf is allowed: the agent can end where no instance is reachable.
        if math.isnan(self.final_distance_m) or self.final_distance_m < 0:
            raise ValueError(f"{ctx}: final_distance_m must be >= 0, got {self.final_distance_m}")

    @property
    def legacy_l(self) -> bool:
        """True for a record of the earlier protocol: l measured to the goal, not the region."""
        return self.goal_distance_m is None

    @property
    def binned_distance_m(self) -> float:
        """The start's geodesic distance to the goal: what the difficulty bins use."""
        return self.shortest_m if self.goal_distance_m is None else self.goal_distance_m

    @property
    def key(self) -> tuple[str, str, str, str]:
        """(stop, method, scene_id, episode_id): unique within a run."""
        return (self.stop, self.method, self.scene_id, self.episode_id)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of JSON types (tuples become lists once dumped)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EpisodeRecord:
        """Inverse of to_dict (also accepts the lists json.loads gives for tuples)."""
        names = {f.name for f in fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise ValueError(f"unknown EpisodeRecord fields: {sorted(unknown)}")
        return cls(**dict(data))


@dataclass(frozen=True)
class MeanSE:
    """Mean and standard error of the mean over n values; nan for both when n == 0.

    se = std(ddof=1) / sqrt(n), 0 for n < 2. str() gives "0.452 ± 0.021" ("0.452 ± —" when
    n == 1, where the mean says nothing of its error; "—" when n == 0).
    """

    mean: float
    se: float
    n: int

    @classmethod
    def of(cls, values: Sequence[float] | np.ndarray) -> MeanSE:
        """MeanSE of a 1-D set of values (booleans count as 0/1)."""
        v = np.asarray(values, dtype=np.float64).ravel()
        n = int(v.size)
        if n == 0:
            return cls(math.nan, math.nan, 0)
        se = float(v.std(ddof=1) / math.sqrt(n)) if n >= 2 else 0.0
        return cls(float(v.mean()), se, n)

    def format(self, digits: int = 3) -> str:
        """The cell text: mean ± se with `digits` decimals; a dash for the se of one value,
        "—" for an empty group."""
        if self.n == 0:
            return "—"
        se = "—" if self.n == 1 else f"{self.se:.{digits}f}"
        return f"{self.mean:.{digits}f} ± {se}"

    def __str__(self) -> str:
        return self.format()

    def to_dict(self) -> dict[str, Any]:
        """{"mean", "se", "n"}; None instead of nan so the result is strict JSON."""
        if self.n == 0:
            return {"mean": None, "se": None, "n": 0}
        return {"mean": self.mean, "se": self.se, "n": self.n}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> MeanSE:
        """Inverse of to_dict."""
        mean, se = data.get("mean"), data.get("se")
        return cls(
            math.nan if mean is None else float(mean),
            math.nan if se is None else float(se),
            int(data["n"]),
        )


def run_categories(
    records: Iterable[EpisodeRecord], classes: Sequence[str] | None = None
) -> tuple[str, ...]:
    """The classes a run's tables list: classes (its model's, as its configuration records
    them) where given, else the five CATEGORIES; then any other class its records hold, in
    first-seen order."""
    base = tuple(classes) if classes else CATEGORIES
    return (*base, *dict.fromkeys(r.category for r in records if r.category not in base))


def _metric_block(
    group: Sequence[EpisodeRecord], metric: str, categories: Sequence[str]
) -> dict[str, Any]:
    """One metric's MeanSE dicts overall, by difficulty and by class for a group of records."""

    def stat(rs: Iterable[EpisodeRecord]) -> dict[str, Any]:
        return MeanSE.of([float(getattr(r, metric)) for r in rs]).to_dict()

    return {
        "overall": stat(group),
        "by_difficulty": {d: stat(r for r in group if r.difficulty == d) for d in DIFFICULTIES},
        "by_class": {c: stat(r for r in group if r.category == c) for c in categories},
    }


def summarise(
    records: Sequence[EpisodeRecord], classes: Sequence[str] | None = None
) -> dict[str, Any]:
    """SPL and success (mean ± se) per stop mode and method: overall, by difficulty, by class
    (the classes of run_categories: the model's, else the five, and any others recorded).

    Returns a JSON-able dict:
      {"n_episodes": int, "legacy_l_records": int, "difficulties": [...], "categories": [...],
       "metrics": ["spl", "success"],
       "stops": {stop: {method: {"n": int,
                                 "spl" | "success": {"overall": MS,
                                                     "by_difficulty": {easy|medium|hard: MS},
                                                     "by_class": {category: MS}},
                                 "failure_causes": {cause: count},
                                 "mean_steps": float, "mean_travelled_m": float,
                                 "mean_timings_s": {stage: seconds per episode}}}}}
    with MS = {"mean", "se", "n"} (mean and se None where n == 0). Stop modes are grouped
    apart because Oracle and Policy Stop are different tables (S2/S3 vs S4/S5); stops and
    methods keep their order of first appearance in records.
    """
    categories = run_categories(records, classes)
    seen: set[tuple[str, str, str, str]] = set()
    groups: dict[str, dict[str, list[EpisodeRecord]]] = {}
    for r in records:
        if r.key in seen:
            raise ValueError(f"duplicate episode record {r.key}")
        seen.add(r.key)
        groups.setdefault(r.stop, {}).setdefault(r.method, []).append(r)
    # Oracle first, like the paper's table order, whatever order the run produced.
    stop_order = sorted(groups, key=STOP_MODES.index)

    stops: dict[str, Any] = {}
    for stop in stop_order:
        stops[stop] = {}
        for method, group in groups[stop].items():
            stage_names = sorted({k for r in group for k in r.timings_s})
            stops[stop][method] = {
                "n": len(group),
                **{m: _metric_block(group, m, categories) for m in METRICS},
                "failure_causes": dict(
                    sorted(Counter(r.failure_cause for r in group if r.failure_cause).items())
                ),
                "mean_steps": float(np.mean([r.steps for r in group])),
                "mean_travelled_m": float(np.mean([r.travelled_m for r in group])),
                # Missing stages count as 0 s: not every method has every stage (no model...).
                "mean_timings_s": {
                    k: float(np.mean([r.timings_s.get(k, 0.0) for r in group])) for k in stage_names
                },
            }
    return {
        "n_episodes": len(records),
        # Records of the earlier protocol (l to the goal, not the success region).
        "legacy_l_records": sum(r.legacy_l for r in records),
        "difficulties": list(DIFFICULTIES),
        "categories": list(categories),
        "metrics": list(METRICS),
        "stops": stops,
    }


def _reasoning_step(r: dict[str, Any]) -> dict[str, Any]:
    return {
        "step": int(r["step"]),
        "travelled_m": float(r["travelled_m"]),
        "distance_m": float(r["distance_m"]),
        "detections": [
            [float(score), None if dist is None else float(dist)] for score, dist in r["detections"]
        ],
    }
