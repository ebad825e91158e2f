"""`sim_runner eval --sim habitat` end to end on an ObjectNav dataset, through a real server.

habitat-sim cannot be installed here (conda only): the episodes run in tests/fakes/habitat_sim,
a test double of its API over the JSON scenes of tests/data/objectnav/scenes, and the dataset is
the hand-written split of tests/data/objectnav in habitat-lab's real layout. The harness, the
dataset reader, the adapter and the server are the real ones.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sim_runner.metrics import EpisodeRecord

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data"
pytestmark = pytest.mark.e2e
#: A step budget below habitat-lab's 500 (eval --max-steps) keeps the run short.
BUDGET = 200


@pytest.fixture(scope="module")
def run(base_url: str, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("habitat-eval")
    cmd = [
        sys.executable, "-m", "sim_runner", "eval", "--sim", "habitat",
        "--server", base_url, "--out", str(out),
        "--episodes-file", str(DATA / "objectnav/val/val.json.gz"),
        "--scenes-dir", str(DATA / "objectnav/scenes"),
        "--category-table", str(DATA / "category_tables/hm3dsem_category_mappings.tsv"),
        "--method", "detection_seeker", "--workers", "1", "--resolution", "32",
        "--max-steps", str(BUDGET),
    ]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "tests/fakes"), str(ROOT)])}
    done = subprocess.run(
        cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=900, check=False
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return out


def records(out: Path) -> list[EpisodeRecord]:
    lines = (out / "episodes.jsonl").read_text().splitlines()
    return [EpisodeRecord.from_dict(json.loads(line)) for line in lines]


def test_the_datasets_episodes_run_in_file_order(run: Path) -> None:
    got = records(run)
    assert [r.episode_id for r in got] == ["sceneA-0", "sceneA-1", "sceneA-3", "sceneB-0"]
    assert [r.category for r in got] == ["chair", "couch", "toilet", "bed"]
    # info.geodesic_distance, to the view points: l of SPL and the bins' distance both.
    assert [r.shortest_m for r in got] == [2.5, 4.0, 7.5, 5.5]
    assert [r.goal_distance_m for r in got] == [2.5, 4.0, 7.5, 5.5]
    assert all(r.steps <= BUDGET for r in got)


def test_summary_states_habitats_success_and_the_skipped_classes(run: Path) -> None:
    config = json.loads((run / "summary.json").read_text())["config"]
    assert config["simulator"] == "habitat"
    assert config["success"] == {
        "success_distance_m": 0.1,
        "max_steps": BUDGET,
        "measured_to": "view_points",
        "spl_shortest_path": "to_view_points",
    }
    assert config["skipped_categories"] == {"plant": 1, "tv_monitor": 1}


def test_success_and_spl_follow_the_view_points(run: Path) -> None:
    for r in records(run):
        if r.success:
            assert r.final_distance_m < 0.1
            assert r.spl == pytest.approx(r.shortest_m / max(r.shortest_m, r.travelled_m))
        else:
            assert r.spl == 0.0 and r.final_distance_m >= 0.1
    bed = records(run)[-1]
    # The bed is upstairs: a start put on the lowest floor could never reach it.
    assert bed.final_distance_m < float("inf")
