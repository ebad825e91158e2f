"""Episode quotas and files."""

from __future__ import annotations

import gzip

import pytest

from sim_runner.episodes import (
    TEST_SET_COUNTS,
    Episode,
    class_quota,
    load_episodes,
    save_episodes,
)


def test_quota_reproduces_the_paper_test_set() -> None:
    assert class_quota(1075) == TEST_SET_COUNTS
    assert sum(TEST_SET_COUNTS.values()) == 1075


@pytest.mark.parametrize("count", [1, 5, 9, 50, 100, 333])
def test_quota_sums_to_count_and_follows_proportions(count: int) -> None:
    q = class_quota(count)
    assert sum(q.values()) == count
    for c, n in q.items():
        assert abs(n - count * TEST_SET_COUNTS[c] / 1075) < 1.0


def test_episode_file_round_trip(tmp_path) -> None:
    eps = [
        Episode("test-00000", "embedded/test/0001", "toilet", (1.0, 2.0, 0.5), 4.2, "medium"),
        Episode("test-00001", "embedded/test/0002", "bed", (-1.0, 0.0, -3.0), 2.5, "easy"),
    ]
    path = save_episodes(tmp_path / "e.json.gz", eps, {"split": "test", "seed": 3})
    back, meta = load_episodes(path)
    assert back == eps and meta == {"split": "test", "seed": 3}
    (tmp_path / "bad.json.gz").write_bytes(b"not gzip")
    with pytest.raises(gzip.BadGzipFile, match="Not a gzipped file"):
        load_episodes(tmp_path / "bad.json.gz")
