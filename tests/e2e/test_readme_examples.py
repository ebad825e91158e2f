"""The README's API examples, run as a reader would run them, against a real server.

The Python snippets run in a fresh interpreter, and the curl blocks in bash with the real curl,
each with the README's address swapped for the test server's. Every command in them must
succeed, and the answers they print must be the ones the README shows. The install and
evaluation commands are left out: they are the CI script and the evaluation tests.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text()
BLOCKS = re.findall(r"```(\w+)\n(.*?)```", README, re.S)
PYTHON = [body for lang, body in BLOCKS if lang == "python"]
#: The curl blocks against an open server (the API-key one needs keys on: its own test).
CURL = [
    body
    for lang, body in BLOCKS
    if lang == "bash" and "curl -s localhost:8000" in body and "Authorization" not in body
]


def test_the_readme_has_the_examples_this_file_runs() -> None:
    assert len(PYTHON) == 2
    assert len(CURL) >= 3  # health, value, plan, sessions


@pytest.mark.parametrize("index", range(len(PYTHON)))
def test_python_example_runs(index: int, base_url: str, tmp_path: Path) -> None:
    code = PYTHON[index].replace("http://127.0.0.1:8000", base_url)
    done = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip()  # each prints what it got


def json_objects(text: str) -> list[dict]:
    """The JSON objects curl printed, one after another (curl adds no newlines)."""
    decoder, out, pos = json.JSONDecoder(), [], 0
    while (start := text.find("{", pos)) >= 0:
        obj, pos = decoder.raw_decode(text, start)
        out.append(obj)
    return out


def run_curl_block(block: str, base_url: str, cwd: Path) -> subprocess.CompletedProcess:
    host = base_url.removeprefix("http://")
    script = "set -euo pipefail\n" + block.replace("localhost:8000", host)
    script = script.replace("python -c", f"{sys.executable} -c")
    return subprocess.run(
        ["bash", "-c", script], cwd=cwd, capture_output=True, text=True, timeout=300, check=False
    )


@pytest.mark.skipif(shutil.which("curl") is None, reason="curl is not installed")
@pytest.mark.parametrize("index", range(len(CURL)))
def test_curl_example_runs(index: int, base_url: str, tmp_path: Path) -> None:
    done = run_curl_block(CURL[index], base_url, tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    answers = json_objects(done.stdout)
    assert answers, done.stdout
    for answer in answers:
        assert "error" not in answer, answer


@pytest.mark.skipif(shutil.which("curl") is None, reason="curl is not installed")
def test_the_worked_session_answer_is_the_one_shown(base_url: str, tmp_path: Path) -> None:
    """The sessions block's next_goal answer has the direction and score the README prints."""
    (block,) = [b for b in CURL if "next_goal" in b]
    shown = re.search(r'"direction":(\d+),"score":([\d.]+)', block)
    assert shown, "the README shows the answer's direction and score"
    done = run_curl_block(block, base_url, tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    first = next(a for a in json_objects(done.stdout) if "action" in a)
    assert first["action"] == "goal"
    assert first["direction"] == int(shown.group(1))
    assert first["score"] == pytest.approx(float(shown.group(2)), abs=1e-3)
