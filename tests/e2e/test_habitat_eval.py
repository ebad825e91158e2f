"""`sim_runner eval --sim habitat` end to end on an ObjectNav dataset, through a real server.

habitat-sim cannot be installed here (conda only): the episodes run in tests/fakes/habitat_sim,
a test double of its API over the JSON scenes of tests/data/objectnav/scenes, and the dataset is
the hand-written split of tests/data/objectnav in habitat-lab's real layout. The harness, the
dataset reader, the adapter and the server are the real ones.
"""

from __future__ import annotations

import gzip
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


def habitat_eval(base_url: str, out: Path, episodes_file: Path, *options: str) -> str:
    """`eval` on the habitat test double against the test server, detection_seeker on the
    test scenes with the HM3D category table; its stdout (a failed run fails the test)."""
    cmd = [
        sys.executable, "-m", "sim_runner", "eval", *options,
        "--server", base_url, "--out", str(out), "--episodes-file", str(episodes_file),
        "--scenes-dir", str(DATA / "objectnav/scenes"),
        "--category-table", str(DATA / "category_tables/hm3dsem_category_mappings.tsv"),
        "--method", "detection_seeker",
    ]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "tests/fakes"), str(ROOT)])}
    done = subprocess.run(
        cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=900, check=False
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout


@pytest.fixture(scope="module")
def run(base_url: str, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("habitat-eval")
    options = ("--sim", "habitat", "--workers", "1", "--resolution", "32")
    habitat_eval(base_url, out, DATA / "objectnav/val/val.json.gz", *options,
                 "--max-steps", str(BUDGET))  # fmt: skip
    return out


def records(out: Path) -> list[EpisodeRecord]:
    lines = (out / "episodes.jsonl").read_text().splitlines()
    return [EpisodeRecord.from_dict(json.loads(line)) for line in lines]


def test_the_datasets_episodes_run_in_file_order(run: Path) -> None:
    got = records(run)
    assert [r.episode_id for r in got] == ["sceneA-0", "sceneA-1", "sceneA-3", "sceneB-0"]
    assert [r.category for r in got] == ["chair", "couch", "toilet", "bed"]
    # l of SPL and the bins' distance both: the geodesic distance to the nearest view point
    # as the simulator measures it at reset (habitat-lab's DistanceToGoal), not the file's
    # hand-written info.geodesic_distance (2.5, 4.0, 7.5, 5.5). The chair's start (1, 2) has
    # two view points 1.5 m away in open floor.
    assert got[0].shortest_m == pytest.approx(1.5, abs=0.05)
    assert all(r.goal_distance_m == r.shortest_m for r in got)
    assert all(0 < r.shortest_m < float("inf") for r in got)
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


@pytest.fixture(scope="module")
def benchmark_run(base_url: str, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """--benchmark hm3d-objectnav on the test split, its camera made small from the command
    line (48 x 32: not square), with a short step budget."""
    out = tmp_path_factory.mktemp("habitat-benchmark")
    stdout = habitat_eval(
        base_url, out, DATA / "objectnav/val/val.json.gz", "--benchmark", "hm3d-objectnav",
        "--image-width", "48", "--image-height", "32", "--max-steps", "60",
    )  # fmt: skip
    return out, stdout


def test_a_benchmark_run_records_its_protocol_and_habitat_labs_metrics(benchmark_run) -> None:
    out, stdout = benchmark_run
    config = json.loads((out / "summary.json").read_text())["config"]
    bench = config["benchmark"]
    assert bench["name"] == "hm3d-objectnav"
    assert bench["from_command_line"] == [
        "episodes_file", "image_height", "image_width", "max_steps", "scenes_dir",
    ]  # fmt: skip
    assert bench["values"]["min_depth"] == 0.5 and bench["values"]["success_distance"] == 0.1
    assert config["camera"] == {"width": 48, "height": 32, "hfov_deg": 79.0, "height_m": 0.88}
    assert config["depth_range_m"] == [0.5, 5.0] and config["stop"] == "policy"
    assert config["detector"]["privileged"] is True
    metrics = config["habitat_metrics"]
    assert metrics["metrics"] == ["success", "spl", "soft_spl", "distance_to_goal"]
    (block,) = metrics["stops"]["policy"].values()
    # 4 episodes run, and plant's and tv_monitor's scored as failures.
    assert block["n"] == 6 and block["run"] == 4
    assert metrics["unknown_by_category"] == {"plant": 1, "tv_monitor": 1}
    tables = (out / "tables.md").read_text()
    for text in (" ".join(tables.split()), " ".join(stdout.split())):
        assert "habitat-lab's ObjectNav metrics (hm3d-objectnav)" in text
        assert "(privileged)" in text and "soft_spl" in text and "distance_to_goal" in text
        assert "2 of categories the model does not know (plant 1, tv_monitor 1)" in text


def test_episodes_with_goals_on_another_floor_are_counted(
    base_url: str, tmp_path: Path, run: Path
) -> None:
    """sceneB's split with one more bed episode, started on the lower floor: the bed is
    upstairs and the double has no stairs, so its goal is out of reach by design."""
    split = tmp_path / "val"
    (split / "content").mkdir(parents=True)
    (split / "val.json.gz").write_bytes((DATA / "objectnav/val/val.json.gz").read_bytes())
    content = json.loads(
        gzip.decompress((DATA / "objectnav/val/content/sceneB.json.gz").read_bytes())
    )
    (upstairs,) = [e for e in content["episodes"] if e["object_category"] == "bed"]
    content["episodes"].append({**upstairs, "episode_id": "2", "start_position": [1.0, 0.1, 1.0]})
    (split / "content/sceneB.json.gz").write_bytes(gzip.compress(json.dumps(content).encode()))
    out = tmp_path / "out"
    options = ("--sim", "habitat", "--workers", "1", "--resolution", "32", "--max-steps", "30")
    stdout = habitat_eval(base_url, out, split / "val.json.gz", *options)
    config = json.loads((out / "summary.json").read_text())["config"]
    (other,) = config["other_floor_episodes"]
    assert other["category"] == "bed" and other["start_floor_m"] == pytest.approx(0.1)
    assert other["goal_floors_m"] == [pytest.approx(3.1)]
    assert config["habitat_metrics"]["other_floor_by_category"] == {"bed": 1}
    assert "1 run with goals only on another floor than the start (bed 1)" in " ".join(
        stdout.split()
    )
    # The shipped split's bed episode starts upstairs, beside its goal: not counted.
    assert json.loads((run / "summary.json").read_text())["config"]["other_floor_episodes"] == []
