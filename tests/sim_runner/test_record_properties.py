"""Property tests of the episode records and SPL: records through episodes.jsonl and
episodes.csv, and SPL against its definition. Each property counts how many examples reach
the branch it is about and asserts that share at the end."""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from fractions import Fraction
from pathlib import Path

from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from sim_runner.metrics import (
    CATEGORIES,
    STOP_MODES,
    EpisodeRecord,
    difficulty,
    spl,
)
from sim_runner.report import ACTION_CODES, read_csv, read_jsonl, write_csv, write_jsonl

SETTINGS = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
metres = st.floats(0.0, 15.0, allow_nan=False)
coordinate = st.floats(-100.0, 100.0, allow_nan=False)
# Ids a CSV must quote or keep: commas, quotes, newlines, non-ASCII.
# NUL is refused (a record holding one raises: test_metrics.test_record_refuses_a_nul_in_its_ids).
ids = st.text(
    st.characters(codec="utf-8", exclude_categories=["Cs"], exclude_characters="\x00"),
    min_size=1,
    max_size=12,
)


@st.composite
def records(draw: st.DrawFn, k: int) -> EpisodeRecord:
    """A consistent record (difficulty from the goal distance, SPL from spl()), the k-th of a
    list (its key is unique)."""
    shortest = draw(metres)
    legacy = draw(st.booleans())
    goal = None if legacy else shortest + draw(st.floats(0.0, 2.0))
    success = draw(st.booleans())
    travelled = draw(st.floats(0.0, 60.0))
    actions = draw(st.lists(st.sampled_from(sorted(ACTION_CODES)), max_size=30))
    return EpisodeRecord(
        episode_id=f"{k}:{draw(ids)}",
        scene_id=draw(ids),
        category=draw(st.sampled_from(CATEGORIES)),
        method=draw(st.sampled_from(["vlv", "detection_seeker", "vlv+shuffled"])),
        stop=draw(st.sampled_from(STOP_MODES)),
        start=(draw(coordinate), draw(coordinate), draw(st.floats(-math.pi, math.pi))),
        shortest_m=shortest,
        difficulty=difficulty(shortest if goal is None else goal),
        success=success,
        spl=spl(success, shortest, travelled),
        travelled_m=travelled,
        steps=len(actions),
        final_distance_m=draw(st.one_of(metres, st.just(math.inf))),
        outcome="success" if success else "failure",
        failure_cause=None if success else draw(st.sampled_from(["step_budget", "exhausted"])),
        actions=actions,
        path_xy=draw(st.lists(st.tuples(coordinate, coordinate), max_size=5)),
        goals_xy=draw(st.lists(st.tuples(coordinate, coordinate), max_size=3)),
        timings_s=draw(st.dictionaries(st.sampled_from(["render", "http"]), metres)),
        goal_distance_m=goal,
    )


@st.composite
def record_lists(draw: st.DrawFn) -> list[EpisodeRecord]:
    return [draw(records(k)) for k in range(draw(st.integers(1, 4)))]


def test_records_round_trip_through_jsonl_and_csv(tmp_path_factory) -> None:
    """read_jsonl(write_jsonl(rs)) == rs, and read_csv(write_csv(rs)) == rs less the fields
    the CSV does not keep (path, goals' positions, reasoning): every float exactly, inf
    distances, legacy records, and ids a CSV must quote."""
    seen: Counter[str] = Counter()
    folder: Path = tmp_path_factory.mktemp("records")

    @SETTINGS
    @given(rs=record_lists())
    def round_trip(rs: list[EpisodeRecord]) -> None:
        assert read_jsonl(write_jsonl(folder / "episodes.jsonl", rs)) == rs
        flat = [dataclasses.replace(r, path_xy=[], goals_xy=[], reasoning=[]) for r in rs]
        assert read_csv(write_csv(folder / "episodes.csv", rs)) == flat
        quoted = any(set(r.episode_id + r.scene_id) & set(',"\n\r') for r in rs)
        seen["ids the CSV must quote"] += quoted
        seen["unreachable final distance"] += any(math.isinf(r.final_distance_m) for r in rs)
        seen["legacy and current records together"] += len({r.legacy_l for r in rs}) == 2
        event("quoted ids" if quoted else "plain ids")

    round_trip()
    print(f"record round trip: {dict(seen)}")
    assert min(seen.values()) >= 8 and len(seen) == 3, seen


def test_spl_is_in_the_unit_interval_and_equals_its_definition() -> None:
    """SPL = S * l / max(l, p) (1 for a success with l == p == 0), computed here exactly with
    fractions: in [0, 1], 0 for a failure, 1 when the path is no longer than l."""
    seen: Counter[str] = Counter()

    @settings(max_examples=300, deadline=None)
    @given(
        success=st.booleans(),
        shortest=st.one_of(st.just(0.0), metres, st.floats(0.0, 1e6)),
        travelled=st.one_of(st.just(0.0), metres, st.floats(0.0, 1e6)),
    )
    def definition(success: bool, shortest: float, travelled: float) -> None:
        value = spl(success, shortest, travelled)
        assert 0.0 <= value <= 1.0
        short, path = Fraction(shortest), Fraction(travelled)
        longest = max(short, path)
        expected = 0 if not success else (1 if longest == 0 else short / longest)
        assert value == float(expected)  # one rounding of the exact quotient
        if success and path <= short:
            assert value == 1.0
            branch = "success, path no longer than l: capped at 1"
        elif success:
            branch = "success, longer path"
        else:
            branch = "failure"
        seen[branch] += 1
        event(branch)

    definition()
    print(f"SPL: {dict(seen)}")
    assert len(seen) == 3 and min(seen.values()) >= 30, seen
