"""Paired comparisons: pairing, the house-clustered interval, and `report --paired`."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from sim_runner.commands import main
from sim_runner.paired import (
    cluster_interval,
    pair_records,
    paired_comparison,
    paired_comparison_of_means,
)
from sim_runner.report import write_jsonl
from tests.sim_runner.test_metrics import record


def _runs(
    successes_a: list[bool], successes_b: list[bool], houses: list[str], method_b: str = "dts"
) -> tuple[list, list]:
    a, b = [], []
    for k, (sa, sb, h) in enumerate(zip(successes_a, successes_b, houses, strict=True)):
        cat = ("bed", "chair")[k % 2]
        a.append(record(episode_id=f"e{k}", success=sa, scene_id=h, category=cat))
        b.append(record(episode_id=f"e{k}", success=sb, scene_id=h, category=cat, method=method_b))
    return a, b


def test_a_constant_difference_has_a_point_interval() -> None:
    diff = np.full(40, 0.25)
    clusters = np.repeat(np.arange(8), 5)
    assert cluster_interval(diff, clusters) == pytest.approx((0.25, 0.25))


def test_resampling_houses_widens_the_interval_when_houses_differ() -> None:
    # 10 houses x 15 episodes; each house's difference is its own (+1 or -1, plus noise):
    # episodes of a house are not independent draws, and the interval must say so.
    rng = np.random.default_rng(1)
    house_effect = np.repeat(rng.choice([-1.0, 1.0], 10), 15)
    diff = house_effect + 0.1 * rng.standard_normal(150)
    clusters = np.repeat(np.arange(10), 15)
    lo_h, hi_h = cluster_interval(diff, clusters)
    lo_e, hi_e = cluster_interval(diff, np.arange(150))
    assert lo_h <= diff.mean() <= hi_h
    assert (hi_h - lo_h) > 2.5 * (hi_e - lo_e)


def test_paired_comparison_means_groups_and_rows() -> None:
    houses = [f"h{k // 3}" for k in range(24)]
    a, b = _runs([k % 2 == 0 for k in range(24)], [True] * 24, houses)
    result = paired_comparison(a, b, resamples=500)
    assert result["episodes"] == 24 and result["houses"] == 8
    assert result["methods"] == ["vlv", "dts"]
    overall = result["groups"]["all"]["success"]
    assert overall["a"] == pytest.approx(0.5) and overall["b"] == pytest.approx(1.0)
    assert overall["b_minus_a"] == pytest.approx(0.5)
    lo, hi = overall["interval"]
    assert lo <= 0.5 <= hi
    # Beds are the even episodes, all successes for A: no difference there.
    assert result["groups"]["bed"]["success"]["b_minus_a"] == pytest.approx(0.0)
    assert result["groups"]["chair"]["success"]["b_minus_a"] == pytest.approx(1.0)
    assert len(result["rows"]) == 24 and "warning" not in result
    few = paired_comparison(a[:6], b[:6], resamples=100)
    assert "only 2 houses" in few["warning"]


def test_pairing_refuses_different_episodes_under_one_id() -> None:
    a, b = _runs([True, False], [True, True], ["h0", "h1"])
    b[1] = record(episode_id="e1", scene_id="h9", method="dts")
    with pytest.raises(ValueError, match="not the same episode"):
        pair_records(a, b)
    with pytest.raises(ValueError, match="share no episode"):
        pair_records(a, [record(episode_id="other")])


def _run_folder(path: Path, records: list) -> Path:
    path.mkdir(parents=True)
    write_jsonl(path / "episodes.jsonl", records)
    (path / "summary.json").write_text(json.dumps({"config": {}}))
    return path


def _report(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """`python -m sim_runner report ARGS` in this process: (exit status, stdout, stderr)."""
    code = main(["report", *args])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_report_paired_prints_and_writes_the_comparison(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    houses = [f"h{k // 2}" for k in range(20)]
    a, b = _runs([False] * 20, [k % 4 != 0 for k in range(20)], houses)
    run_a = _run_folder(tmp_path / "a", a)
    run_b = _run_folder(tmp_path / "b", b)
    code, out, err = _report(
        capsys, "--paired", str(run_a), str(run_b), "--out", str(tmp_path / "cmp")
    )
    assert code == 0, err
    assert "| all | 20 | success | 0.000 | 0.750 | +0.750 |" in out
    summary = json.loads((tmp_path / "cmp" / "paired.json").read_text())
    assert summary["houses"] == 10 and summary["a"] == "a:vlv" and summary["b"] == "b:dts"
    rows = (tmp_path / "cmp" / "paired.csv").read_text().splitlines()
    assert len(rows) == 21
    assert (tmp_path / "cmp" / "paired.png").stat().st_size > 0

    # One run folder holding both methods: --methods says which is A and which B.
    both = _run_folder(tmp_path / "both", a + b)
    code, out, err = _report(capsys, "--paired", str(both), str(both))
    assert code == 2 and "--methods" in err
    code, out, err = _report(capsys, "--paired", str(both), str(both), "--methods", "vlv", "dts")
    assert code == 0 and "+0.750" in out, err
    code, out, err = _report(capsys, "--paired", str(both), str(both), "--methods", "vlv", "nope")
    assert code == 2 and "nope" in err
    code, out, err = _report(capsys, "--paired", str(run_a))
    assert code == 2 and "two run folders" in err
    code, out, err = _report(capsys, "--paired", str(run_a), str(tmp_path / "missing"))
    assert code == 2 and "missing" in err


def test_pairing_refuses_runs_that_measure_l_differently() -> None:
    a = [record(episode_id="e0", shortest_m=2.0, goal_distance_m=3.0)]
    b = [record(episode_id="e0", shortest_m=3.0, goal_distance_m=None, method="dts")]
    with pytest.raises(ValueError, match="cannot be paired"):
        pair_records(a, b)


def test_report_paired_reads_shipped_results_that_keep_only_the_csv(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Shipped results keep episodes.csv.gz alone; a fresh run pairs against them."""
    import gzip

    from sim_runner.report import EPISODES_CSV, write_csv

    houses = [f"h{k // 2}" for k in range(20)]
    a, b = _runs([False] * 20, [k % 4 != 0 for k in range(20)], houses)
    shipped = tmp_path / "shipped"
    shipped.mkdir()
    csv_path = write_csv(shipped / EPISODES_CSV, a)
    (shipped / (EPISODES_CSV + ".gz")).write_bytes(gzip.compress(csv_path.read_bytes()))
    csv_path.unlink()
    run_b = _run_folder(tmp_path / "b", b)
    code, out, err = _report(capsys, "--paired", str(shipped), str(run_b))
    assert code == 0, err
    assert "| all | 20 | success | 0.000 | 0.750 | +0.750 |" in out
    # A report merges it with a fresh run.
    code, out, err = _report(capsys, str(shipped), str(run_b), "--out", str(tmp_path / "rep"))
    assert code == 0, err
    assert "40 records from 2 runs" in out


def test_report_merges_a_test_set_run_in_parts_and_keeps_only_the_methods_asked(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A long test set run in two parts merges into one run that pairs like a whole one;
    a part that repeats an episode of a method is refused (it would count twice)."""
    houses = [f"h{k // 2}" for k in range(20)]
    a, b = _runs([False] * 20, [k % 4 != 0 for k in range(20)], houses)
    controls = [
        record(episode_id=f"e{k}", scene_id=houses[k], method="vlv+shuffled") for k in range(8)
    ]
    first = _run_folder(tmp_path / "first", a[:8] + b[:8] + controls)
    rest = _run_folder(tmp_path / "rest", a[8:] + b[8:])
    merged = tmp_path / "merged"
    code, out, err = _report(
        capsys, str(first), str(rest), "--only", "vlv", "--only", "dts", "--out", str(merged)
    )
    assert code == 0, err
    assert "40 records from 2 runs" in out and "vlv+shuffled" not in out
    code, out, err = _report(
        capsys, "--paired", str(merged), str(merged), "--methods", "vlv", "dts"
    )
    assert code == 0, err
    assert "| all | 20 | success | 0.000 | 0.750 | +0.750 |" in out

    code, out, err = _report(capsys, str(first), str(first), "--out", str(tmp_path / "twice"))
    assert code == 2 and "count it twice" in err and "e0" in err
    assert not (tmp_path / "twice").exists()
    # The same episodes under another stop are other records: they merge.
    policy = _run_folder(tmp_path / "policy", [dataclasses.replace(r, stop="policy") for r in a])
    code, out, err = _report(capsys, str(rest), str(policy), "--out", str(tmp_path / "stops"))
    assert code == 0, err
    assert "44 records from 2 runs" in out
    code, out, err = _report(capsys, str(rest), "--only", "nope", "--out", str(tmp_path / "x"))
    assert code == 2 and "no records of method nope" in err


def test_a_side_of_several_runs_is_their_per_episode_mean(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Two seeds of one recipe against two of another: each episode's value on a side is the
    mean over its runs, on the episodes every run holds; `report --paired A1,A2 B1,B2`."""
    houses = [f"h{k // 2}" for k in range(20)]
    a1, b1 = _runs([False] * 20, [True] * 20, houses)
    a2, b2 = _runs([k % 2 == 0 for k in range(20)], [k % 4 != 0 for k in range(20)], houses)
    result = paired_comparison_of_means([a1, a2], [b1, b2[:16]], resamples=200)
    assert result["runs"] == [2, 2] and result["episodes"] == 16  # b2 holds e0..e15 only
    overall = result["groups"]["all"]["success"]
    assert overall["a"] == pytest.approx(np.mean([k % 2 == 0 for k in range(16)]) / 2)
    assert overall["b"] == pytest.approx((1.0 + 0.75) / 2)
    row = next(r for r in result["rows"] if r["episode_id"] == "e0")
    assert row["success_a"] == pytest.approx(0.5) and row["success_b"] == pytest.approx(0.5)
    # A run averaged with itself is that run: the plain comparison.
    plain = paired_comparison(a2, b2, resamples=200)
    assert plain["runs"] == [1, 1]
    assert (
        plain["groups"] == paired_comparison_of_means([a2, a2], [b2, b2], resamples=200)["groups"]
    )

    folders = [_run_folder(tmp_path / n, r) for n, r in zip("pqrs", (a1, a2, b1, b2), strict=True)]
    p, q, r, s = (str(f) for f in folders)
    code, out, err = _report(
        capsys, "--paired", f"{p},{q}", f"{r},{s}", "--out", str(tmp_path / "m")
    )
    assert code == 0, err
    assert "mean over that side's runs (A: 2, B: 2)" in out
    assert "| all | 20 | success | 0.250 | 0.875 | +0.625 |" in out
    summary = json.loads((tmp_path / "m" / "paired.json").read_text())
    assert summary["a"] == "p+q:vlv" and summary["runs"] == [2, 2]
    code, out, err = _report(capsys, "--paired", f"{p},{r}", s)
    assert code == 2 and "different methods" in err
    code, out, err = _report(capsys, "--paired", ",", s)
    assert code == 2 and "names no run folder" in err
