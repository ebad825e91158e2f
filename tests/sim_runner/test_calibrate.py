"""Policy Stop calibration: the replay of recorded reasoning steps and the choice of d_c."""

from __future__ import annotations

import pytest

from sim_runner.calibrate import calibrate, replay
from sim_runner.metrics import EpisodeRecord, spl


def record(category: str, reasoning: list[dict], shortest: float = 4.0, k: int = 0):
    return EpisodeRecord(
        episode_id=f"e{k}",
        scene_id="s",
        category=category,
        method="vlv",
        stop="none",
        start=(0.0, 0.0, 0.0),
        shortest_m=shortest,
        difficulty="medium",
        success=False,
        spl=0.0,
        travelled_m=10.0,
        steps=100,
        final_distance_m=3.0,
        outcome="failure",
        failure_cause="step_budget",
        actions=[],
        path_xy=[(0.0, 0.0)],
        reasoning=reasoning,
    )


def step(travelled: float, distance: float, *dets: tuple[float, float | None]) -> dict:
    return {"step": 12, "travelled_m": travelled, "distance_m": distance, "detections": list(dets)}


def test_replay_stops_at_the_first_qualifying_detection() -> None:
    r = record(
        "bed",
        [
            step(2.0, 3.5, (0.9, 2.8)),  # confident but far
            step(
                4.0, 0.8, (0.7, 0.5), (0.8, 1.2)
            ),  # 0.7 is below tau; 1.2 m qualifies for d_c > 1.2
            step(6.0, 0.4, (0.95, 0.6)),
        ],
    )
    assert replay(r, 1.0) == (True, spl(True, 4.0, 6.0))  # stops at the third step
    assert replay(r, 1.5) == (True, spl(True, 4.0, 4.0))  # already at the second
    assert replay(r, 3.0) == (False, 0.0)  # too eager: stops at the first, 3.5 m away
    assert replay(r, 0.5) == (False, 0.0)  # never stops
    assert replay(record("bed", [step(1.0, 0.5, (0.9, None))]), 9.0) == (False, 0.0)


def test_calibrate_picks_the_best_d_c_per_category() -> None:
    beds = [
        record("bed", [step(2.0, 3.0, (0.9, 2.6)), step(5.0, 0.6, (0.9, 1.4))], k=0),
        record("bed", [step(3.0, 0.7, (0.9, 1.6))], k=1),
    ]
    toilets = [record("toilet", [step(2.0, 1.5, (0.9, 1.2)), step(3.0, 0.5, (0.9, 0.6))], k=2)]
    out = calibrate(beds + toilets)
    # Beds: d_c in (1.6, 2.6] gets both; toilets: (0.6, 1.2] stops at the second step only.
    assert 1.6 < out["bed"]["d_c"] <= 2.6 and out["bed"]["success"] == 1.0
    assert 0.6 < out["toilet"]["d_c"] <= 1.2 and out["toilet"]["success"] == 1.0
    assert out["bed"]["n"] == 2
    assert out["bed"]["d_c"] == pytest.approx(1.65)  # the smallest of the best


def test_a_calibration_run_folder_can_be_written(tmp_path) -> None:
    from sim_runner.report import read_records, write_run

    recs = [record("bed", [step(2.0, 0.5, (0.9, 0.8))], k=k) for k in range(3)]
    write_run(tmp_path, recs, {"split": "train", "stop": "none"})
    md = (tmp_path / "tables.md").read_text()
    assert "## No stop (calibration runs): 1 method, 3 episodes each" in md
    assert "| vlv | 3 | — | 0.000 ± 0.000 | — | 0.000 ± 0.000 |" in md  # all medium, none stopped
    # The folder keeps the reasoning steps: calibrate replays the records read back from it.
    back = read_records(tmp_path)
    assert back == recs and back[0].reasoning == recs[0].reasoning
    assert calibrate(back) == calibrate(recs)
    assert calibrate(back)["bed"]["success"] == 1.0
