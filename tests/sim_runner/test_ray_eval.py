"""`python -m sim_runner eval --ray`: episodes as Ray tasks give the local run's results."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from service.launcher import spawn_server
from sim_runner.__main__ import build_parser
from sim_runner.runner import RAY_MISSING, ray_session

ROOT = Path(__file__).resolve().parents[2]
EVAL = ["--method", "topological_exploration", "--episodes", "4", "--seed", "0", "--workers", "2"]
EVAL += ["--max-steps", "150"]  # short episodes: the two runs are compared with each other


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        ([], None),
        (["--ray"], "local"),
        (["--ray", "--episodes", "3"], "local"),  # a following option is not taken as ADDRESS
        (["--ray", "auto"], "auto"),
        (["--ray", "ray://head:10001", "--episodes", "3"], "ray://head:10001"),
        (["--ray=127.0.0.1:6379"], "127.0.0.1:6379"),
    ],
)
@pytest.mark.parametrize("command", ["eval", "calibrate"])
def test_ray_option_parses_with_and_without_an_address(
    command: str, argv: list[str], expected: str | None
) -> None:
    args = build_parser().parse_args([command, *argv])
    assert args.ray == expected
    assert args.episodes == (3 if "--episodes" in argv else None)


def test_without_ray_installed_the_error_says_how_to_install_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")  # restored after (ray_session sets it)
    with pytest.raises(SystemExit, match=r"pip install 'vlv-nav\[ray\]'") as raised, ray_session():
        pass
    assert str(raised.value) == RAY_MISSING


@pytest.fixture(scope="module")
def server_url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    env = {"VLV_LOG_LEVEL": "warning", "VLV_TORCH_THREADS": "1"}
    with spawn_server(tmp_path_factory.mktemp("server"), env) as server:
        yield server.url


def run_eval(url: str, out: Path, *extra: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "sim_runner", "eval", "--server", url, "--out", str(out)]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "RAY_USAGE_STATS_ENABLED": "0"}
    done = subprocess.run(
        [*cmd, *EVAL, *extra], cwd=ROOT, env=env, capture_output=True, text=True, timeout=150
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return done


def records_without_timings(out: Path) -> list[dict]:
    """The run's episode records, less timings_s (wall-clock seconds, never reproducible)."""
    lines = (out / "episodes.jsonl").read_text().splitlines()
    return [{k: v for k, v in json.loads(line).items() if k != "timings_s"} for line in lines]


def summary_without_timings(out: Path) -> dict:
    summary = json.loads((out / "summary.json").read_text())
    summary.pop("config")
    for methods in summary["stops"].values():
        for block in methods.values():
            block.pop("mean_timings_s")
    return summary


def tables_without_timings(out: Path) -> list[str]:
    """tables.md with only the Steps and Travelled columns of its last (per-episode) table."""
    lines = (out / "tables.md").read_text().splitlines()
    last = lines.index("### Mean per episode")
    return lines[:last] + ["|".join(line.split("|")[:4]) for line in lines[last:] if "|" in line]


@pytest.mark.e2e
def test_ray_run_equals_the_local_run(server_url: str, tmp_path: Path) -> None:
    pytest.importorskip("ray", reason="ray not installed (the optional extra: vlv-nav[ray])")
    run_eval(server_url, tmp_path / "local")
    on_ray = run_eval(server_url, tmp_path / "ray", "--ray")
    assert "ray: local, 2 CPUs" in on_ray.stderr
    assert "2 workers on Ray" in on_ray.stderr

    local, ray = (records_without_timings(tmp_path / name) for name in ("local", "ray"))
    assert [r["episode_id"] for r in ray] == [f"test-{i:05d}" for i in range(4)]
    assert sum(r["steps"] for r in ray) > 0
    assert ray == local
    assert summary_without_timings(tmp_path / "ray") == summary_without_timings(tmp_path / "local")
    assert tables_without_timings(tmp_path / "ray") == tables_without_timings(tmp_path / "local")
    config = json.loads((tmp_path / "ray" / "summary.json").read_text())["config"]
    assert (config["ray"], config["workers"]) == ("local", 2)
