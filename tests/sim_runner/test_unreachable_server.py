"""A server URL that nothing answers at: one line on stderr, a non-zero exit, no run folder."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from sim_runner.launcher import free_port

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("command", ["eval", "calibrate"])
def test_an_unreachable_server_is_one_line_and_leaves_no_run_folder(
    command: str, tmp_path: Path
) -> None:
    url = f"http://127.0.0.1:{free_port()}"
    out = tmp_path / "run"
    done = subprocess.run(
        [sys.executable, "-m", "sim_runner", command, "--server", url, "--episodes", "1"]
        + ["--out", str(out)]
        + (["--write", str(tmp_path / "stop.json")] if command == "calibrate" else []),
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert done.returncode != 0
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith(f"error: the server at {url} cannot be reached")
    assert not out.exists()
