"""SPL, difficulty bins, MeanSE and summarise() on hand-made trajectories and records."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sim_runner.metrics import (
    CATEGORIES,
    DIFFICULTIES,
    EpisodeRecord,
    MeanSE,
    difficulty,
    path_length,
    spl,
    summarise,
)


def straight(length_m: float, step_m: float = 0.25) -> np.ndarray:
    """(T, 2) positions along +x from the origin in forward steps."""
    n = round(length_m / step_m)
    return np.stack([np.arange(n + 1) * step_m, np.zeros(n + 1)], axis=1)


def record(
    method: str = "vlv",
    category: str = "bed",
    shortest_m: float = 2.0,
    success: bool = True,
    travelled_m: float | None = None,
    episode_id: str = "ep0",
    stop: str = "oracle",
    goal_distance_m: float | str | None = "same",
    **extra: object,
) -> EpisodeRecord:
    """A consistent record; travelled defaults to the shortest path (SPL 1 on success).

    goal_distance_m defaults to shortest_m (habitat-lab's case, l to view points); None makes a
    record of the earlier protocol.
    """
    p = shortest_m if travelled_m is None else travelled_m
    goal = shortest_m if goal_distance_m == "same" else goal_distance_m
    fields = dict(
        episode_id=episode_id,
        scene_id="house0",
        category=category,
        method=method,
        stop=stop,
        start=(0.0, 0.0, 0.0),
        shortest_m=shortest_m,
        goal_distance_m=goal,
        difficulty=difficulty(shortest_m if goal is None else goal),
        success=success,
        spl=spl(success, shortest_m, p),
        travelled_m=p,
        steps=int(p / 0.25) + 1,
        final_distance_m=0.5 if success else 4.0,
        outcome="success" if success else "failure",
        failure_cause=None if success else "step_budget",
        actions=["move_forward"] * int(p / 0.25) + ["stop"],
        path_xy=[(float(x), float(y)) for x, y in straight(p)],
    )
    fields.update(extra)
    return EpisodeRecord(**fields)  # type: ignore[arg-type]


# ------------------------------------------------------------------------ SPL and paths


def test_straight_path_of_the_shortest_length_scores_one() -> None:
    path = straight(3.0)
    assert path_length(path) == pytest.approx(3.0)
    assert spl(True, 3.0, path_length(path)) == pytest.approx(1.0)


def test_detour_twice_as_long_scores_half() -> None:
    assert spl(True, 3.0, path_length(straight(6.0))) == pytest.approx(0.5)


def test_failure_scores_zero_whatever_the_path() -> None:
    assert spl(False, 3.0, 3.0) == 0.0
    assert spl(False, 3.0, 0.5) == 0.0


def test_path_shorter_than_the_geodesic_is_capped_at_one() -> None:
    # l is measured to the instance's navigable surround; stopping within 1 m of it is a
    # success after fewer metres than l.
    assert spl(True, 4.0, 3.25) == 1.0


def test_success_at_the_start_with_no_motion_is_one_not_nan() -> None:
    assert spl(True, 0.0, 0.0) == 1.0
    assert spl(True, 0.0, 1.0) == 0.0


@pytest.mark.parametrize(
    ("shortest", "travelled", "name"),
    [
        (-1.0, 1.0, "shortest_m"),
        (1.0, -0.1, "travelled_m"),
        (math.nan, 1.0, "shortest_m"),
        (1.0, math.inf, "travelled_m"),
    ],
)
def test_spl_rejects_invalid_distances(shortest: float, travelled: float, name: str) -> None:
    with pytest.raises(ValueError, match=f"^{name} must be finite and >= 0"):
        spl(True, shortest, travelled)


def test_path_length_of_a_zig_zag() -> None:
    # 3-4-5 triangles: two 5 m legs, a turn in place (no length) and a 1 m leg back.
    zig = np.array([[0.0, 0.0], [3.0, 4.0], [6.0, 0.0], [6.0, 0.0], [5.0, 0.0]])
    assert path_length(zig) == pytest.approx(11.0)
    assert path_length(zig.tolist()) == pytest.approx(11.0)


def test_path_length_of_degenerate_paths_is_zero() -> None:
    assert path_length(np.zeros((0, 2))) == 0.0
    assert path_length(np.array([[1.0, 2.0]])) == 0.0


@pytest.mark.parametrize(
    ("bad", "why"),
    [
        (np.zeros((3, 3)), r"shape \(T, 2\), got \(3, 3\)"),
        (np.zeros(4), r"shape \(T, 2\), got \(4,\)"),
        (np.array([[0.0, 0.0], [np.nan, 1]]), "must be finite"),
    ],
)
def test_path_length_rejects_bad_shapes_and_values(bad: np.ndarray, why: str) -> None:
    with pytest.raises(ValueError, match=why):
        path_length(bad)


# ------------------------------------------------------------------------ difficulty


@pytest.mark.parametrize(
    ("distance", "expected"),
    [
        (0.0, "easy"),
        (3.0, "easy"),
        (3.0001, "medium"),
        (5.0, "medium"),
        (5.0001, "hard"),
        (15.0, "hard"),
    ],
)
def test_difficulty_boundaries(distance: float, expected: str) -> None:
    assert difficulty(distance) == expected


@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf])
def test_difficulty_rejects_invalid_distances(bad: float) -> None:
    with pytest.raises(ValueError, match="distance must be finite and >= 0 m"):
        difficulty(bad)


# ------------------------------------------------------------------------ MeanSE


def test_mean_se_against_a_hand_computation() -> None:
    ms = MeanSE.of([1.0, 2.0, 3.0, 4.0])
    # mean 2.5; sample variance (2.25 + 0.25 + 0.25 + 2.25) / 3 = 5/3; se = sqrt(5/3) / 2.
    assert ms.n == 4
    assert ms.mean == pytest.approx(2.5)
    assert ms.se == pytest.approx(math.sqrt(5.0 / 3.0) / 2.0)
    assert str(ms) == "2.500 ± 0.645"
    assert ms.format(2) == "2.50 ± 0.65"


def test_mean_se_of_a_success_rate() -> None:
    # 3 successes of 4: p = 0.75, se = sqrt(p (1 - p) / (n - 1)) for 0/1 data with ddof=1.
    ms = MeanSE.of([True, True, False, True])
    assert ms.mean == pytest.approx(0.75)
    assert ms.se == pytest.approx(math.sqrt(0.75 * 0.25 / 3.0))


def test_mean_se_of_one_and_of_no_values() -> None:
    one = MeanSE.of([0.4])
    assert (one.mean, one.se, one.n) == (0.4, 0.0, 1)
    empty = MeanSE.of([])
    assert empty.n == 0 and math.isnan(empty.mean)
    assert str(empty) == "—"
    assert empty.to_dict() == {"mean": None, "se": None, "n": 0}
    assert MeanSE.from_dict(empty.to_dict()).n == 0
    assert MeanSE.from_dict(one.to_dict()) == one


# ------------------------------------------------------------------------ EpisodeRecord


def test_record_round_trips_through_json() -> None:
    r = record(goals_xy=[(1.0, 0.0)], timings_s={"render": 0.25, "http": 0.5})
    back = EpisodeRecord.from_dict(json.loads(json.dumps(r.to_dict())))
    assert back == r
    assert isinstance(back.start, tuple) and isinstance(back.path_xy[0], tuple)


def test_record_normalises_numpy_inputs() -> None:
    path = straight(2.0)
    r = record(
        path_xy=path,
        start=np.array([0.0, 0.0, 1.5]),
        spl=np.float32(1.0),
        success=np.bool_(True),
        steps=np.int64(9),
    )
    assert r.path_xy == [(float(x), float(y)) for x, y in path]
    assert type(r.success) is bool and type(r.steps) is int and type(r.spl) is float
    json.dumps(r.to_dict())  # plain types only


def test_record_allows_an_unreachable_final_distance() -> None:
    r = record(success=False, final_distance_m=math.inf)
    assert EpisodeRecord.from_dict(json.loads(json.dumps(r.to_dict()))) == r


@pytest.mark.parametrize(
    ("change", "why"),
    [
        ({"difficulty": "hard"}, r"difficulty 'hard' disagrees with the goal distance 2\.0"),
        ({"spl": 0.5}, r"spl 0\.5 != S \* l / max\(l, p\) = 1\.0"),
        ({"outcome": "failure"}, "outcome 'failure' disagrees with success"),
        ({"failure_cause": "stopped_too_far"}, "a success has no failure_cause"),
        ({"category": "sofa bed"}, "category 'sofa bed' is not a class name"),
        ({"stop": "auto"}, "stop 'auto' not in"),
        ({"start": (0.0, 0.0)}, r"start must be \(x, y, heading_rad\)"),
        ({"steps": -1}, "steps must be >= 0, got -1"),
    ],
)
def test_record_rejects_inconsistent_fields(change: dict, why: str) -> None:
    with pytest.raises(ValueError, match=r"^episode house0/ep0 \(vlv\): " + why):
        record(**change)


def test_a_record_takes_any_class_name_and_the_summary_lists_the_models() -> None:
    """Records and summaries take a model's classes (tv_monitor), not only the five: given the
    model's classes they are the summary's columns; without, the five and any others met."""
    hm3d = ("chair", "bed", "plant", "toilet", "tv_monitor", "sofa")
    tv = record(category="tv_monitor", episode_id="ep1")
    s = summarise([record(category="chair"), tv], hm3d)
    assert s["categories"] == list(hm3d)
    by_class = s["stops"]["oracle"]["vlv"]["spl"]["by_class"]
    assert list(by_class) == list(hm3d) and by_class["tv_monitor"]["n"] == 1
    assert summarise([record(), tv])["categories"] == [*CATEGORIES, "tv_monitor"]
    assert summarise([record()])["categories"] == list(CATEGORIES)  # the five, as they were
    for bad in ("", "x" * 65, "a/b"):
        with pytest.raises(ValueError, match="is not a class name"):
            record(category=bad)


def test_record_refuses_a_nul_in_its_ids() -> None:
    """No CSV keeps a NUL on Python 3.10 (its csv module neither writes nor reads one), so a
    record whose episode or scene id holds one is refused when it is made, not when written."""
    record(episode_id="a-b", scene_id="house-b")  # the same record without the NUL is made
    for name in ("episode_id", "scene_id"):
        with pytest.raises(ValueError, match=f"{name} holds a NUL character"):
            record(**{name: "a\x00b"})


def test_record_failure_needs_a_cause() -> None:
    with pytest.raises(ValueError, match="failure_cause"):
        record(success=False, failure_cause=None)


def test_record_from_dict_rejects_unknown_fields() -> None:
    with pytest.raises(ValueError, match="unknown"):
        EpisodeRecord.from_dict({**record().to_dict(), "colour": "red"})


# ------------------------------------------------------------------------ summarise


@pytest.fixture
def two_methods() -> list[EpisodeRecord]:
    """vlv: bed easy SPL 1, bed medium SPL 0.5, chair hard failure; seeker: two easy toilets."""
    return [
        record("vlv", "bed", 2.0, True, 2.0, "e1"),
        record("vlv", "bed", 4.0, True, 8.0, "e2"),
        record("vlv", "chair", 8.0, False, 10.0, "e3"),
        record("seeker", "toilet", 2.0, False, 3.0, "e4"),
        record("seeker", "toilet", 2.5, True, 3.125, "e5"),  # SPL 0.8
    ]


def test_summarise_by_hand(two_methods: list[EpisodeRecord]) -> None:
    s = summarise(two_methods)
    assert s["n_episodes"] == 5
    assert list(s["stops"]) == ["oracle"]
    assert list(s["stops"]["oracle"]) == ["vlv", "seeker"]  # first-appearance order
    vlv = s["stops"]["oracle"]["vlv"]
    assert vlv["n"] == 3

    overall = vlv["spl"]["overall"]
    assert overall["n"] == 3
    assert overall["mean"] == pytest.approx(0.5)
    assert overall["se"] == pytest.approx(0.5 / math.sqrt(3.0))  # std([1, .5, 0]) = 0.5
    assert vlv["success"]["overall"]["mean"] == pytest.approx(2.0 / 3.0)
    assert vlv["success"]["overall"]["se"] == pytest.approx(math.sqrt(1.0 / 3.0) / math.sqrt(3.0))

    by_d = vlv["spl"]["by_difficulty"]
    assert by_d["easy"] == {"mean": 1.0, "se": 0.0, "n": 1}
    assert by_d["medium"] == {"mean": 0.5, "se": 0.0, "n": 1}
    assert by_d["hard"] == {"mean": 0.0, "se": 0.0, "n": 1}

    bed = vlv["spl"]["by_class"]["bed"]
    assert bed["mean"] == pytest.approx(0.75)
    assert bed["se"] == pytest.approx(0.25)  # std([1, .5]) = sqrt(.125); / sqrt(2)
    assert vlv["success"]["by_class"]["chair"] == {"mean": 0.0, "se": 0.0, "n": 1}
    for empty in ("couch", "dining_table", "toilet"):
        assert vlv["spl"]["by_class"][empty] == {"mean": None, "se": None, "n": 0}
    assert vlv["failure_causes"] == {"step_budget": 1}

    seeker = s["stops"]["oracle"]["seeker"]
    assert seeker["spl"]["by_difficulty"]["easy"]["mean"] == pytest.approx(0.4)  # (0 + .8) / 2
    assert seeker["spl"]["by_difficulty"]["easy"]["se"] == pytest.approx(0.4)  # std .5657 / 1.414
    assert seeker["spl"]["by_difficulty"]["medium"]["n"] == 0
    assert seeker["spl"]["by_difficulty"]["hard"]["n"] == 0
    assert seeker["success"]["by_class"]["toilet"]["mean"] == pytest.approx(0.5)
    assert seeker["success"]["by_class"]["bed"]["n"] == 0

    assert set(vlv["spl"]["by_class"]) == set(CATEGORIES)
    assert set(vlv["spl"]["by_difficulty"]) == set(DIFFICULTIES)
    json.dumps(s, allow_nan=False)  # strict JSON: empty groups are None, not nan


def test_summarise_keeps_stop_modes_apart_oracle_first(two_methods: list[EpisodeRecord]) -> None:
    policy = [record("vlv", "couch", 6.0, False, 6.0, "e1", stop="policy")]
    s = summarise(policy + two_methods)
    assert list(s["stops"]) == ["oracle", "policy"]
    assert s["stops"]["policy"]["vlv"]["n"] == 1
    assert s["stops"]["oracle"]["vlv"]["n"] == 3  # e1 under policy stop is another record


def test_summarise_mean_timings_count_missing_stages_as_zero() -> None:
    rs = [
        record(episode_id="a", timings_s={"render": 1.0, "model": 2.0}),
        record(episode_id="b", timings_s={"render": 3.0}),
    ]
    group = summarise(rs)["stops"]["oracle"]["vlv"]
    assert group["mean_timings_s"] == {"model": 1.0, "render": 2.0}
    assert group["mean_steps"] == pytest.approx(9.0)


def test_summarise_rejects_duplicate_records() -> None:
    with pytest.raises(ValueError, match="duplicate"):
        summarise([record(), record()])


def test_summarise_of_nothing() -> None:
    s = summarise([])
    assert s["n_episodes"] == 0 and s["stops"] == {}


# ------------------------------------------------------------ l to the success region


def test_l_is_the_distance_to_the_success_region() -> None:
    from sim_runner.habitat_env import OBJECTNAV_SUCCESS
    from sim_runner.nav_env import SuccessCriterion

    embedded = SuccessCriterion()  # 1 m of an instance's navigable surround
    assert embedded.shortest_path_m(4.25) == pytest.approx(3.25)
    assert embedded.shortest_path_m(0.4) == 0.0  # a start already inside the region
    # habitat-lab's view points are the region: its datasets' distance is l unchanged.
    assert OBJECTNAV_SUCCESS.shortest_path_m(4.25) == pytest.approx(4.25)
    assert embedded.to_dict()["spl_shortest_path"] == "to_success_region"
    assert OBJECTNAV_SUCCESS.to_dict()["spl_shortest_path"] == "to_view_points"
    with pytest.raises(ValueError, match=">= 0"):
        embedded.shortest_path_m(float("nan"))


def test_difficulty_follows_the_goal_distance_and_spl_the_region() -> None:
    # 3.5 m from the goal is medium even though l = 2.5 m would be easy.
    r = record(shortest_m=2.5, goal_distance_m=3.5, travelled_m=5.0)
    assert r.difficulty == "medium" and r.spl == pytest.approx(0.5) and not r.legacy_l
    assert EpisodeRecord.from_dict(json.loads(json.dumps(r.to_dict()))) == r
    with pytest.raises(ValueError, match="disagrees with the goal distance"):
        record(shortest_m=2.5, goal_distance_m=3.5, difficulty="easy")
    with pytest.raises(ValueError, match="shorter than l"):
        record(shortest_m=2.5, goal_distance_m=2.0)


def test_a_record_of_the_earlier_protocol_loads_and_is_flagged() -> None:
    new = record(shortest_m=2.5, goal_distance_m=3.5)
    old = new.to_dict()
    del old["goal_distance_m"]
    old["shortest_m"], old["difficulty"] = 3.5, "medium"
    old["spl"] = spl(True, 3.5, new.travelled_m)
    legacy = EpisodeRecord.from_dict(old)
    assert legacy.legacy_l and legacy.binned_distance_m == 3.5
    assert summarise([legacy, record(episode_id="ep1")])["legacy_l_records"] == 1


def test_tables_warn_only_when_records_of_the_earlier_measure_are_mixed_in() -> None:
    from sim_runner.report import LEGACY_L_NOTE, format_markdown, format_tables

    new = record(shortest_m=2.5, goal_distance_m=3.5)
    legacy = record(episode_id="ep1", goal_distance_m=None)
    for fmt in (format_markdown, format_tables):  # the terminal's lines wrap at 100 columns
        assert LEGACY_L_NOTE not in " ".join(fmt(summarise([new])).split())
        assert LEGACY_L_NOTE in " ".join(fmt(summarise([new, legacy])).split())


def test_one_value_has_a_mean_and_a_dash_for_its_error() -> None:
    assert MeanSE.of([0.5]).format() == "0.500 ± —"
    assert MeanSE.of([]).format() == "—"
    assert MeanSE.of([0.5, 0.5]).format() == "0.500 ± 0.000"  # two equal values: truly 0
