"""`python -m sim_runner eval` end to end: real episodes through a real server."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from client import Client
from sim_runner.agent import AgentConfig
from sim_runner.embedded import EmbeddedEnv
from sim_runner.episodes import generate_episodes
from sim_runner.metrics import EpisodeRecord, difficulty
from sim_runner.nav_env import AgentState
from sim_runner.runner import EpisodeRunner

ROOT = Path(__file__).resolve().parents[2]
#: A step budget (eval --max-steps) that keeps these runs short; the runs compare each other.
BUDGET = 150


def run_eval(
    base_url: str, out: Path, *extra: str, ray: bool = False
) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "sim_runner", "eval", "--server", base_url, "--out", str(out)]
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"} if ray else None
    return subprocess.run(
        [*cmd, *extra], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600, check=False
    )


def videos_export(*args: str) -> subprocess.CompletedProcess:
    """`python -m sim_runner videos export ARGS` from the repository root."""
    cmd = [sys.executable, "-m", "sim_runner", "videos", "export", *args]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300, check=False)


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
        "3",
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
        "--view",
    )
    assert done.returncode == 0, done.stderr[-3000:]
    (out / "eval.stderr").write_text(done.stderr)
    (out / "eval.stdout").write_text(done.stdout)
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


def test_eval_closes_with_a_line_per_method_and_one_progress_bar(two_methods: Path) -> None:
    summary = json.loads((two_methods / "summary.json").read_text())
    *_, vlv, topological, folder, plots, tally = (
        (two_methods / "eval.stdout").read_text().splitlines()
    )
    for line, method in ((vlv, "vlv"), (topological, "topological_exploration")):
        block = summary["stops"]["oracle"][method]
        spl = block["spl"]["overall"]
        assert line.split()[0] == method
        assert f"SPL {spl['mean']:.3f} ± {spl['se']:.3f}, " in line
        assert f", {block['n']} episodes, " in line
    assert set(summary["config"]["method_wall_s"]) == {"vlv", "topological_exploration"}
    assert folder == f"run folder: {two_methods}"
    assert plots.startswith("  plots: spl_by_difficulty.png, ")
    assert re.fullmatch(r"  6 episode records in \d+(\.\d)? (s|min)", tally), tally
    # One bar over both methods' episodes (tqdm redraws it in place: each state has the total).
    stderr = (two_methods / "eval.stderr").read_text()
    totals = set(re.findall(r"\| *\d+/(\d+) \[[^]]*ep/s", stderr))
    assert totals == {"6"}, totals


def test_view_prints_the_first_episodes_live_view_for_each_method(
    two_methods: Path, base_url: str
) -> None:
    stderr = (two_methods / "eval.stderr").read_text()
    first = records(two_methods)[0].episode_id
    pattern = rf"watch episode {re.escape(first)}: {re.escape(base_url)}/v1/sessions/([\w-]+)/view"
    sessions = re.findall(pattern + "#follow", stderr)
    assert len(sessions) == 2 and len(set(sessions)) == 2  # vlv's and topological_exploration's
    assert stderr.count("watch episode") == 2  # the first episode only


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
    assert len(recs) == 6 and {r.method for r in recs} == {"vlv", "topological_exploration"}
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
        # SPL's l is to the success region (1 m short of the goal); the bins use the goal.
        assert r.goal_distance_m is not None and r.goal_distance_m > 1.0
        assert r.shortest_m == pytest.approx(r.goal_distance_m - 1.0)
        assert r.difficulty == difficulty(r.goal_distance_m)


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


@pytest.fixture(scope="module")
def two_workers(two_methods: Path, base_url: str, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The one-worker run's first topological_exploration episodes again, in two workers."""
    out = tmp_path_factory.mktemp("two-workers")
    done = run_eval(base_url, out, *rerun_args(two_methods))
    assert done.returncode == 0, done.stderr[-3000:]
    return out


#: The reruns take the first episodes of the one-worker run (two keep both workers busy).
RERUN = 2


def rerun_args(two_methods: Path) -> tuple[str, ...]:
    episodes = str(two_methods / "episodes.json.gz")
    return ("--episodes-file", episodes, "--episodes", str(RERUN), "--method",
            "topological_exploration", "--workers", "2", "--seed", "3", "--max-steps",
            str(BUDGET))  # fmt: skip


def without_timings(out: Path) -> tuple[list[dict], dict, list[str]]:
    """A run's records, summary and tables, less what wall-clock time decides: the records'
    timings_s, the summary's config and mean timings, the tables' time columns."""
    lines = (out / "episodes.jsonl").read_text().splitlines()
    recs = [{k: v for k, v in json.loads(line).items() if k != "timings_s"} for line in lines]
    summary = json.loads((out / "summary.json").read_text())
    summary.pop("config")
    for methods in summary["stops"].values():
        for block in methods.values():
            block.pop("mean_timings_s")
    tables = (out / "tables.md").read_text().splitlines()
    last = tables.index("### Mean per episode")  # keep its Steps and Travelled columns only
    tables = tables[:last] + ["|".join(t.split("|")[:4]) for t in tables[last:] if "|" in t]
    return recs, summary, tables


def test_one_or_two_workers_give_the_same_results(two_methods: Path, two_workers: Path) -> None:
    method = "topological_exploration"
    one = [r for r in records(two_methods) if r.method == method][:RERUN]
    two = records(two_workers)
    assert len(two) == len(one) == RERUN
    for a, b in zip(one, two, strict=True):
        assert (a.episode_id, a.actions, a.path_xy, a.success, a.spl) == (
            b.episode_id,
            b.actions,
            b.path_xy,
            b.success,
            b.spl,
        )


def test_a_ray_run_equals_the_local_run(
    two_methods: Path, two_workers: Path, base_url: str, tmp_path: Path
) -> None:
    pytest.importorskip("ray", reason="ray not installed (the optional extra: vlv-nav[ray])")
    done = run_eval(base_url, tmp_path, *rerun_args(two_methods), "--ray", ray=True)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "ray: local, 2 CPUs" in done.stderr and "2 workers on Ray" in done.stderr
    on_ray, local = without_timings(tmp_path), without_timings(two_workers)
    assert sum(r["steps"] for r in on_ray[0]) > 0
    assert on_ray == local  # records, summary and tables
    config = json.loads((tmp_path / "summary.json").read_text())["config"]
    assert (config["ray"], config["workers"]) == ("local", 2)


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


def test_an_episode_exported_as_video_shows_what_the_robot_saw(
    two_methods: Path, tmp_path: Path
) -> None:
    """videos export of an eval run folder: the episode's actions replayed, one frame per
    pose (substeps 1, lossless), each the robot's own view, with its ideal detections."""
    av = pytest.importorskip("av", reason="the videos extra (PyAV) is not installed")
    record = next(r for r in records(two_methods) if r.method == "vlv")
    out = tmp_path / "clips"
    pick = ["--episodes", record.episode_id, "--methods", "vlv", "--substeps", "1"]
    done = videos_export(str(two_methods), *pick, "--out", str(out))
    assert done.returncode == 0, done.stderr[-3000:]
    manifest = json.loads((out / "export.json").read_text())
    (entry,) = manifest["videos"]
    assert entry["episode_id"] == record.episode_id and entry["method"] == "vlv"
    assert entry["success"] == record.success and entry["frames"] == len(record.actions) + 1
    with av.open(str(out / entry["video"])) as c:
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    assert len(frames) == len(record.actions) + 1
    env = EmbeddedEnv()
    env.load(record.scene_id)
    seen = [env.reset(AgentState(*record.start)).rgb]
    seen += [env.step(a).observation.rgb for a in record.actions]
    worst = max(
        int(np.abs(a.astype(int) - b.astype(int)).max()) for a, b in zip(frames, seen, strict=True)
    )
    assert worst <= 2, worst
    detections = json.loads((out / entry["detections"]).read_text())
    assert {d["image_id"] for d in detections} <= set(range(len(frames)))

    # A run's record that its replay does not follow is refused, naming the episode.
    tampered = tmp_path / "tampered"
    tampered.mkdir()
    (tampered / "summary.json").write_text((two_methods / "summary.json").read_text())
    row = record.to_dict()
    row["path_xy"] = [[x + 0.5, y] for x, y in row["path_xy"]]
    (tampered / "episodes.jsonl").write_text(json.dumps(row) + "\n")
    bad = videos_export(str(tampered), "--out", str(tmp_path / "none"))
    assert bad.returncode == 2 and record.episode_id in bad.stderr, bad.stderr[-2000:]
    assert not (tmp_path / "none").exists()


def test_values_from_v1_value_give_the_same_decisions_as_the_images(base_url: str) -> None:
    """The right-head control (the agent scores each panorama with /v1/value and sends the
    12 values) decides exactly as sending the images: the controls differ only in values."""
    env = EmbeddedEnv()
    episodes = generate_episodes(env, "val", 2, seed=4)
    with Client(base_url) as client:
        images = EpisodeRunner(env, client, AgentConfig(max_steps=80))
        values = EpisodeRunner(
            env,
            client,
            AgentConfig(max_steps=80, method="vlv+right-head", value_control="right-head"),
        )
        for episode in episodes:
            a, b = images.run(episode, seed=2), values.run(episode, seed=2)
            assert a.failure_cause in (None, "step_budget") and len(a.reasoning) >= 1
            assert b.method == "vlv+right-head" and b.timings_s["http_value"] > 0
            # The server's share of next_goal, by phase, inside the client's round trip.
            t = a.timings_s
            assert t["server_decode"] > 0 and t["server_policy"] > 0 and t["model"] > 0
            assert t["server_decode"] + t["model"] + t["server_policy"] < t["http_next_goal"]
            assert a.actions == b.actions and a.path_xy == b.path_xy
            assert a.goals_xy == b.goals_xy and a.success == b.success


def test_eval_runs_value_controls_beside_the_method(base_url: str, tmp_path: Path) -> None:
    """eval --value-control: the control's records under its own label, the untrained
    control's values from a second spawned server, the controls in the run's config."""
    out = tmp_path / "controls"
    done = run_eval(
        base_url,
        out,
        "--episodes",
        "1",
        "--split",
        "val",
        "--max-steps",
        "40",
        "--value-control",
        "untrained",
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert [r.method for r in records(out)] == ["vlv+untrained"]
    config = json.loads((out / "summary.json").read_text())["config"]
    assert config["value_controls"] == ["untrained"]
    # The main server is the test's; the one spawned served the untrained network.
    assert len(list(out.glob("server-*.log"))) == 1 and "(spawned" in done.stderr


def test_eval_runs_under_a_world_control(base_url: str, tmp_path: Path) -> None:
    """eval --world-control: the records under METHOD@CONTROL, the control in the run's config,
    and a method that never looks at colour acting as in the plain houses."""
    runs = {}
    for name, extra in (("plain", ()), ("paint", ("--world-control", "paint-swap"))):
        out = tmp_path / name
        args = ("--episodes", "1", "--split", "val", "--max-steps", "40")
        done = run_eval(base_url, out, *args, "--method", "detection_seeker", *extra)
        assert done.returncode == 0, done.stderr[-3000:]
        runs[name] = (records(out), json.loads((out / "summary.json").read_text())["config"])
    (plain,), config = runs["plain"]
    (paint,), paint_config = runs["paint"]
    assert paint.method == "detection_seeker@paint-swap" and plain.method == "detection_seeker"
    assert paint_config["world_control"] == "paint-swap" and config["world_control"] is None
    assert paint_config["methods"] == ["detection_seeker@paint-swap"]
    assert paint.actions == plain.actions and paint.episode_id == plain.episode_id
