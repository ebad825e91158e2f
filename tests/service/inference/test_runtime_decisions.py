"""The decision check (the shipped situations replayed with a runtime's values and fp32's), the
navigation records auto reads, and the CPU kind they are kept by."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from client.detections import Detection
from service.inference.runtimes.cpu import CpuInfo
from service.inference.runtimes.decisions import (
    DEFAULT_SITUATIONS,
    RELATIVE_TOLERANCE,
    Call,
    RecordedEpisode,
    Situations,
    SituationsFileError,
    decision_agreement,
    load_situations,
    save_situations,
)
from service.inference.runtimes.navigation import (
    MAX_LOSS,
    NavigationFileError,
    NavigationRecord,
    load_records,
    save_records,
    verdict,
)
from service.policy.high_level import SessionConfig, SessionState

CLASSES = ("bed", "chair", "couch", "dining_table", "toilet")


@pytest.fixture(scope="module")
def shipped() -> Situations:
    return load_situations()


def _random_values(situations: Situations, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(0.0, 1.0, (len(situations.panoramas), 12, len(CLASSES)))


def test_the_shipped_situations_are_whole_sessions_of_val_episodes(shipped):
    assert DEFAULT_SITUATIONS.is_file() and shipped.source["split"] == "val"
    assert shipped.panoramas.dtype == np.uint8 and shipped.panoramas.shape[1:] == (12, 128, 128, 3)
    assert shipped.count >= 60 and len(shipped.episodes) >= 10
    used = [c.panorama for e in shipped.episodes for c in e.calls if c.panorama >= 0]
    assert sorted(used) == list(range(len(shipped.panoramas)))  # each panorama once
    for episode in shipped.episodes:
        assert episode.config.category in CLASSES and not episode.config.policy_stop
        assert episode.calls[0].panorama >= 0 and episode.calls[0].grid is not None
        assert all(len(c.detections or [[]] * 12) == 12 for c in episode.calls)


def test_identical_values_agree_everywhere_and_an_offset_keeps_every_decision(shipped):
    ref = _random_values(shipped)
    same = decision_agreement(shipped, CLASSES, ref, ref.copy())
    assert (same.situations, same.same_decision, same.ranking) == (shipped.count, 1.0, 1.0)
    # Every value raised by the same amount: no heap reorders, but the relative change is the
    # offset over each panorama's spread.
    shifted = decision_agreement(shipped, CLASSES, ref, ref + 0.05)
    assert shifted.same_decision == 1.0 and shifted.passes()
    spread = ref.max(axis=1) - ref.min(axis=1)
    assert shifted.relative_change_p95 == pytest.approx(np.percentile(0.05 / spread, 95))


def test_values_that_reorder_the_heap_change_decisions_and_fail(shipped):
    ref = _random_values(shipped)
    # Each panorama mirrored about its mid-value: its best direction is now its worst, and the
    # largest change (at the best and the worst) is exactly its spread.
    high, low = ref.max(axis=1, keepdims=True), ref.min(axis=1, keepdims=True)
    reversed_values = high + low - ref
    result = decision_agreement(shipped, CLASSES, ref, reversed_values)
    assert result.same_decision < 0.5 and result.ranking == 0.0 and not result.passes()
    assert result.relative_change_p95 == pytest.approx(1.0, abs=1e-9)


def test_the_replay_gives_the_runtime_every_nodes_values_not_only_the_new_panoramas(shipped):
    # Each session's first panorama mirrored (best and worst swapped), every other panorama as
    # fp32 scored it. A replay that gave the runtime only the new panorama's values could differ
    # at the first call alone; later calls pop the first node's directions too, so with every
    # node's values the runtime's they differ after the first call as well.
    ref = _random_values(shipped, seed=3)
    flipped = ref.copy()
    firsts = [e.calls[0].panorama for e in shipped.episodes]
    high, low = ref[firsts].max(axis=1, keepdims=True), ref[firsts].min(axis=1, keepdims=True)
    flipped[firsts] = high + low - ref[firsts]
    result = decision_agreement(shipped, CLASSES, ref, flipped)
    differing = round((1 - result.same_decision) * result.situations)
    assert differing > len(shipped.episodes) + 5, differing
    assert result.situations == shipped.count  # one situation per call, fp32's history


def test_ranking_counts_pairs_whose_change_stays_within_the_tolerance(shipped):
    ref = _random_values(shipped)
    spread = ref.max(axis=1) - ref.min(axis=1)  # (M, C)
    moved = ref.copy()
    # Pair (0, 0): direction 0 moves by twice the tolerance of its spread; pair (1, 2) by half.
    moved[0, 0, 0] += 2 * RELATIVE_TOLERANCE * spread[0, 0]
    moved[1, 0, 2] += 0.5 * RELATIVE_TOLERANCE * spread[1, 2]
    result = decision_agreement(shipped, CLASSES, ref, moved)
    assert result.ranking == pytest.approx(1 - 1 / spread.size)
    with pytest.raises(ValueError, match="values of shape"):
        decision_agreement(shipped, CLASSES, ref, ref[:, :6])


def test_situations_round_trip_through_their_file(tmp_path, shipped):
    episode = shipped.episodes[0]
    small = Situations(shipped.panoramas[:2], (_renumbered(episode, 2),), {"split": "val"})
    path = tmp_path / "s.npz"
    save_situations(path, small)
    back = load_situations(path)
    assert np.array_equal(back.panoramas, small.panoramas) and back.source == {"split": "val"}
    (a,), (b,) = small.episodes, back.episodes
    assert a.config == b.config and len(a.calls) == len(b.calls)
    for x, y in zip(a.calls, b.calls, strict=True):
        assert (x.pose, x.panorama, x.feedback, x.detections) == (
            y.pose,
            y.panorama,
            y.feedback,
            y.detections,
        )
        assert (x.grid is None) == (y.grid is None)
        if x.grid is not None:
            assert np.array_equal(x.grid.data, y.grid.data) and x.grid.origin_xy == y.grid.origin_xy


def _renumbered(episode: RecordedEpisode, panoramas: int) -> RecordedEpisode:
    calls = []
    for c in episode.calls:
        if c.panorama >= 0 and len([k for k in calls if k.panorama >= 0]) >= panoramas:
            break
        index = len([k for k in calls if k.panorama >= 0]) if c.panorama >= 0 else -1
        calls.append(replace(c, panorama=index))
    return replace(episode, calls=tuple(calls))


def test_a_file_that_is_not_situations_is_refused(tmp_path, shipped):
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(SituationsFileError, match="not a decision situations file"):
        load_situations(tmp_path / "junk.npz")
    with pytest.raises(SituationsFileError, match="not a decision situations file"):
        load_situations(tmp_path / "absent.npz")
    np.savez(tmp_path / "other.npz", panoramas=shipped.panoramas[:1], manifest=json.dumps({}))
    with pytest.raises(SituationsFileError, match="format None"):
        load_situations(tmp_path / "other.npz")
    config = SessionConfig("bed", policy_stop=False)
    beyond = Situations(
        shipped.panoramas[:1], (RecordedEpisode(config, (Call((0, 0, 0), 5),)),), {}
    )
    save_situations(tmp_path / "beyond.npz", beyond)
    with pytest.raises(SituationsFileError, match="names panorama 5 of 1"):
        load_situations(tmp_path / "beyond.npz")


def test_a_call_with_detections_and_no_panorama_replays(shipped):
    # After an infeasible goal the robot asks again with no panorama: the heap's next entry.
    config = SessionConfig("bed", policy_stop=False, seed=1)
    detections = tuple((Detection("bed", 0.9, 4.0),) if i == 3 else () for i in range(12))
    calls = (
        Call((0.0, 0.0, 0.0), 0, detections),
        Call((0.0, 0.0, 0.0), -1, None, None, "infeasible"),
    )
    situations = Situations(shipped.panoramas[:1], (RecordedEpisode(config, calls),), {})
    ref = _random_values(situations)
    result = decision_agreement(situations, CLASSES, ref, ref)
    assert result.situations == 2 and result.same_decision == 1.0
    state = SessionState(config)
    first = state.step((0.0, 0.0, 0.0), panorama_values=ref[0, :, 0], detections=detections)
    second = state.step((0.0, 0.0, 0.0), feedback="infeasible")
    assert first.action == second.action == "goal" and first.direction != second.direction


def test_cpu_kinds_name_the_units_the_runtimes_use():
    def kind(flags: str) -> str:
        return CpuInfo("cpu", frozenset(flags.split())).kind

    assert kind("avx2 avx512f avx512_vnni amx_bf16 avx512_bf16") == "amx"
    assert kind("avx2 avx512f avx512_vnni avx512_bf16") == "avx512-vnni-bf16"
    assert kind("avx2 avx512f avx512_vnni") == "avx512-vnni"
    assert kind("avx2 avx512f") == "avx512"
    assert kind("avx2 fma") == "avx2" and kind("sse2") == "other"


def test_navigation_records_fail_on_a_loss_or_an_interval_below_zero(tmp_path):
    def record(runtime: str, diff: float, lo: float, hi: float, kind: str = "avx2"):
        return NavigationRecord(runtime, kind, "EPYC", 200, diff, (lo, hi), "eval ...")

    assert not record("int8", 0.028, -0.003, 0.058).failed
    assert record("int8", -MAX_LOSS - 0.001, -0.05, 0.03).failed  # mean below -0.01
    assert record("int8", -0.005, -0.02, -0.001).failed  # the whole interval below zero
    assert not record("int8", -MAX_LOSS, -0.04, 0.02).failed  # exactly the bar passes
    records = [record("int8", 0.028, -0.003, 0.058), record("bf16", -0.03, -0.06, -0.01, "amx")]
    save_records(tmp_path / "nav.json", records)
    back = load_records(tmp_path / "nav.json")
    assert sorted(back, key=lambda r: r.runtime) == sorted(records, key=lambda r: r.runtime)
    assert verdict(back, "int8", "avx2") == ("passed", records[0])
    assert verdict(back, "bf16", "amx") == ("failed", records[1])
    assert verdict(back, "bf16", "avx2") == ("not validated", None)
    assert load_records(tmp_path / "absent.json") == []


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[]", "not a navigation records file"),
        ('{"format": "x", "records": []}', "format 'x'"),
        ('{"format": "vlv-runtime-navigation", "records": [{"runtime": "int8"}]}', "records file"),
        (
            '{"format": "vlv-runtime-navigation", "records": [{"runtime": "int8", "cpu_kind": '
            '"avx2", "episodes": 2, "spl_difference": NaN, "interval": [0, 1]}]}',
            "not finite",
        ),
    ],
)
def test_a_bad_navigation_file_is_refused(tmp_path: Path, text: str, match: str):
    path = tmp_path / "nav.json"
    path.write_text(text)
    with pytest.raises(NavigationFileError, match=match):
        load_records(path)
