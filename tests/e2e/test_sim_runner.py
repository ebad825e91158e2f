"""`python -m sim_runner eval` end to end: real episodes through a real server."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from client import Client
from sim_runner.agent import AgentConfig, EpisodeRunner
from sim_runner.embedded import EmbeddedEnv
from sim_runner.episodes import generate_episodes
from sim_runner.metrics import EpisodeRecord

ROOT = Path(__file__).resolve().parents[2]
#: A step budget (eval --max-steps) that keeps these runs short; the runs compare each other.
BUDGET = 150


def run_eval(base_url: str, out: Path, *extra: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "sim_runner", "eval", "--server", base_url, "--out", str(out)]
    return subprocess.run(
        [*cmd, *extra], cwd=ROOT, capture_output=True, text=True, timeout=600, check=False
    )


def records(out: Path) -> list[EpisodeRecord]:
    lines = (out / "episodes.jsonl").read_text().splitlines()
    return [EpisodeRecord.from_dict(json.loads(line)) for line in lines]


@pytest.fixture(scope="module")
def two_methods(base_url: str, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("eval")
    done = run_eval(
        base_url,
        out,
        "--episodes",
        "4",
        "--method",
        "vlv",
        "--method",
        "topological_exploration",
        "--workers",
        "1",
        "--seed",
        "3",
        "--max-steps",
        str(BUDGET),
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return out


def test_run_folder_and_tables(two_methods: Path) -> None:
    for name in (
        "episodes.jsonl",
        "episodes.csv",
        "summary.json",
        "tables.md",
        "episodes.json.gz",
        "spl_by_difficulty.png",
        "trajectories.png",
    ):
        assert (two_methods / name).stat().st_size > 0, name
    summary = json.loads((two_methods / "summary.json").read_text())
    assert summary["config"]["methods"] == ["vlv", "topological_exploration"]
    assert summary["config"]["success"]["max_steps"] == BUDGET
    tables = (two_methods / "tables.md").read_text()
    assert "vlv" in tables and "topological_exploration" in tables and "±" in tables


def test_report_merges_run_folders_and_redraws_their_maps(
    two_methods: Path, tmp_path: Path
) -> None:
    out = tmp_path / "report"
    cmd = [sys.executable, "-m", "sim_runner", "report", str(two_methods), "--out", str(out)]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    merged = json.loads((out / "summary.json").read_text())
    alone = json.loads((two_methods / "summary.json").read_text())
    assert merged["counts"] == alone["counts"]
    assert merged["config"]["runs"][0]["run"] == str(two_methods)
    assert (out / "trajectories.png").stat().st_size > 0  # embedded scenes: maps redrawn
    assert "vlv" in done.stdout and "topological_exploration" in done.stdout


def test_records_are_consistent(two_methods: Path) -> None:
    recs = records(two_methods)
    assert len(recs) == 8 and {r.method for r in recs} == {"vlv", "topological_exploration"}
    for r in recs:
        assert len(r.path_xy) == r.steps + 1 == len(r.actions) + 1
        assert r.steps <= BUDGET
        assert (r.failure_cause is None) == r.success
        assert 0.0 <= r.spl <= 1.0
        assert r.reasoning and r.reasoning[0]["step"] == 12  # the first scan is 12 turns
        moved = np.linalg.norm(np.diff(np.asarray(r.path_xy), axis=0), axis=1)
        forward = np.array([a == "move_forward" for a in r.actions])
        assert (moved[~forward] < 1e-9).all()  # turns do not move
        assert (moved[forward] <= 0.25 + 1e-9).all()
        assert r.travelled_m == pytest.approx(moved.sum())
        if r.success:
            assert r.final_distance_m < 1.0


def test_the_agent_never_walks_through_a_wall(two_methods: Path) -> None:
    env = EmbeddedEnv()
    for r in records(two_methods):
        env.load(r.scene_id)
        grid = env.top_down_map()
        occupied = np.argwhere(grid.occupied())
        centres = np.stack([grid.cell_to_world(i, j) for i, j in occupied])
        for x, y in r.path_xy:
            d = np.hypot(centres[:, 0] - x, centres[:, 1] - y).min()
            # The body (radius 0.18 m) never overlaps an obstacle cell (half a cell of slack).
            assert d >= env.agent_radius_m - grid.resolution_m * math.sqrt(2) / 2, (
                r.scene_id,
                x,
                y,
            )


def test_one_or_two_workers_give_the_same_results(base_url: str, tmp_path: Path) -> None:
    outs = []
    for workers in ("1", "2"):
        out = tmp_path / f"w{workers}"
        args = ("--episodes", "3", "--workers", workers, "--seed", "5", "--max-steps", str(BUDGET))
        done = run_eval(base_url, out, *args)
        assert done.returncode == 0, done.stderr[-3000:]
        outs.append(records(out))
    for a, b in zip(*outs, strict=True):
        assert (a.episode_id, a.actions, a.path_xy, a.success, a.spl) == (
            b.episode_id,
            b.actions,
            b.path_xy,
            b.success,
            b.spl,
        )


class CountingClient(Client):
    """The real client, counting its /v1/plan calls."""

    plans = 0

    def plan(self, *args, **kwargs):
        self.plans += 1
        return super().plan(*args, **kwargs)


def test_the_agent_plans_only_when_it_must(base_url: str) -> None:
    """Between plans the agent follows the last plan's path: far fewer /v1/plan calls than
    driving actions; with replan_every=1 a plan follows every action, as before."""
    env = EmbeddedEnv()
    episodes = generate_episodes(env, "test", 2, seed=1)
    for every in (1, AgentConfig.replan_every):
        with CountingClient(base_url) as client:
            runner = EpisodeRunner(env, client, AgentConfig(max_steps=80, replan_every=every))
            recs = [runner.run(e, seed=1) for e in episodes]
            driving = sum(r.steps - 12 * len(r.reasoning) for r in recs)  # scans are 12 turns
            assert all(r.failure_cause is None or r.failure_cause == "step_budget" for r in recs)
            assert driving > 20
            if every == 1:
                assert client.plans >= driving
            else:
                assert client.plans <= driving / 2
