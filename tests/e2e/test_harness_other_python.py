"""The client and the harness in a Python of their own, against a server started from the
project's environment.

The client: a fresh Python 3.9 venv holding only the client distribution without its OpenCV
extra (httpx and numpy), as on a robot, drives a session and must get the answers this Python
gets for the same calls.

The harness: `sim_runner eval --server URL` from a fresh Python 3.9 venv holding only the client
distribution and the harness's few requirements (no torch, no fastapi).

This is how a habitat-sim user runs the evaluation: habitat-sim's builds are Python 3.9 up to
v0.3.3, and the server runs elsewhere. The venv gets the packages from the package index
(`sim_runner/requirements-harness.txt`), so the test skips when no Python 3.9 is found or the
index cannot be reached. The records must equal those of the same episodes run from this
Python: the harness is the same program on both.
"""

from __future__ import annotations

import glob
import json
import os
import re
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
HARNESS_PYTHON = "3.9"


def find_python(version: str) -> str | None:
    """An interpreter of that version that runs: one of pyenv's builds, or on PATH."""
    builds = sorted(glob.glob(os.path.expanduser(f"~/.pyenv/versions/{version}.*/bin/python")))
    for candidate in [*reversed(builds), shutil.which(f"python{version}")]:
        if candidate and subprocess.run([candidate, "-c", ""], check=False).returncode == 0:
            return candidate
    return None


#: What pip writes when it cannot reach the package index (a connection refused, no DNS, no
#: route, a proxy or TLS failure): the one case the test skips for. Anything else (a broken
#: pyproject, a requirement that does not exist, a build failure) fails it.
INDEX_UNREACHABLE = re.compile(
    r"connection broken by|Failed to establish a new connection|NewConnectionError|"
    r"Temporary failure in name resolution|Name or service not known|Network is unreachable|"
    r"ConnectTimeoutError|Read timed out|ProxyError|SSLError|Could not fetch URL"
)


def index_unreachable(stderr: str) -> bool:
    """Whether a failed pip install failed because the package index could not be reached."""
    return INDEX_UNREACHABLE.search(stderr) is not None


def pip_install(vpython: Path, cwd: Path, what: str, *args: str) -> None:
    """pip install into a test venv from the package index; skips the test when the index
    cannot be reached, fails it on any other pip failure."""
    # No byte-compiling and no version check: the venv lives for one test module.
    quiet = ("-q", "--no-compile", "--disable-pip-version-check")
    done = subprocess.run(
        [str(vpython), "-m", "pip", "install", *quiet, *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )
    if done.returncode != 0 and index_unreachable(done.stderr):
        pytest.skip(f"the package index cannot be reached to install {what}: {done.stderr[-800:]}")
    assert done.returncode == 0, f"could not install {what}: {done.stderr[-3000:]}"


def test_only_an_unreachable_index_is_a_reason_to_skip() -> None:
    offline = (
        "WARNING: Retrying (Retry(total=4, connect=None, read=None, redirect=None, status=None))"
        " after connection broken by 'NewConnectionError('<pip._vendor.urllib3.connection."
        "HTTPSConnection object at 0x7f3>: Failed to establish a new connection: [Errno -3]"
        " Temporary failure in name resolution')': /simple/httpx/\n"
        "ERROR: Could not find a version that satisfies the requirement httpx (from versions:"
        " none)\nERROR: No matching distribution found for httpx\n"
    )
    assert index_unreachable(offline)
    broken = [
        "ERROR: Could not find a version that satisfies the requirement httpxx (from versions:"
        " none)\nERROR: No matching distribution found for httpxx\n",
        "ERROR: Invalid requirement: 'numpy>=>1': Expected end or semicolon\n",
        "  error: subprocess-exited-with-error\n  × Getting requirements to build wheel did not"
        " run successfully.\n",
    ]
    assert not any(index_unreachable(text) for text in broken)


@pytest.fixture(scope="module")
def harness(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, Path]]:
    """(the venv's python, a folder holding the harness's code but not the client's)."""
    python = find_python(HARNESS_PYTHON)
    if python is None:
        pytest.skip(f"no Python {HARNESS_PYTHON} here (on PATH or under ~/.pyenv/versions)")
    base = tmp_path_factory.mktemp("py39")
    venv = base / "venv"
    subprocess.run([python, "-m", "venv", str(venv)], check=True, timeout=120)
    vpython = venv / "bin" / "python"
    # The code: sim_runner and the service modules it imports, not client/ (that one must
    # come from the installed distribution), copied so no build files land in the checkout.
    code = base / "code"
    for name in ("sim_runner", "service", "client"):
        shutil.copytree(ROOT / name, code / name, ignore=shutil.ignore_patterns("__pycache__"))
    requirements = (ROOT / "sim_runner" / "requirements-harness.txt").read_text()
    (code / "requirements-harness.txt").write_text(requirements)
    pip_install(vpython, code, "the harness's requirements", "-r", "requirements-harness.txt")
    shutil.rmtree(code / "client")  # from now on, `import client` is the installed one
    yield vpython, code


#: A robot's calls: values, a plan on a map, two steps of a session. Prints the answers as JSON
#: and the modules it loaded. Python 3.9 syntax.
ROBOT_SCRIPT = """
import json, sys
import numpy as np
from client import Client, OccupancyGrid

rng = np.random.default_rng(7)
images = [rng.integers(0, 256, (96, 96, 3), dtype=np.uint8) for _ in range(12)]
cells = np.zeros((60, 60), np.int8)
cells[:, 40] = 100
cells[50:, :] = -1
grid = OccupancyGrid(cells, 0.05, (-1.0, -1.0))
out = {}
with Client(sys.argv[1]) as c:
    out["values"] = c.value(images[:4]).values.round(5).tolist()
    plan = c.plan(grid, (0.0, 0.0, 0.0), (0.5, 0.5))
    out["plan"] = [round(plan.distance_m, 4), plan.next_action, len(plan.path_xy)]
    sid = c.create_session("bed", method="vlv")
    try:
        steps = []
        step = c.next_goal(sid, (0.0, 0.0, 0.0), images=images, grid=grid)
        steps.append([step.action, step.goals_xy.round(4).tolist(), round(step.score, 4)])
        step = c.next_goal(sid, (0.1, 0.0, 0.0), images=images[::-1], grid=grid)
        steps.append([step.action, step.goals_xy.round(4).tolist(), round(step.score, 4)])
        out["steps"] = steps
    finally:
        c.delete_session(sid)
out["modules"] = sorted(m for m in sys.modules if m.split(".")[0] in ("cv2", "torch", "fastapi"))
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def client_only(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh Python 3.9 venv's python with `pip install ./client` and nothing else."""
    python = find_python(HARNESS_PYTHON)
    if python is None:
        pytest.skip(f"no Python {HARNESS_PYTHON} here (on PATH or under ~/.pyenv/versions)")
    base = tmp_path_factory.mktemp("client-only")
    subprocess.run([python, "-m", "venv", str(base / "venv")], check=True, timeout=120)
    vpython = base / "venv" / "bin" / "python"
    shutil.copytree(ROOT / "client", base / "client", ignore=shutil.ignore_patterns("__pycache__"))
    pip_install(vpython, base, "the client distribution", "./client")
    shutil.rmtree(base / "client")
    return vpython


def robot_answers(python: Path | str, cwd: Path, url: str) -> dict:
    done = subprocess.run(
        [str(python), "-c", ROBOT_SCRIPT, url],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout)


def test_the_client_alone_on_python_3_9_gets_this_pythons_answers(
    client_only: Path, base_url: str, tmp_path: Path
) -> None:
    installed = subprocess.run(
        [str(client_only), "-m", "pip", "list", "--format", "json"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    names = {p["name"].lower() for p in json.loads(installed)}
    assert "vlv-client" in names
    assert not names & {"torch", "fastapi", "opencv-python-headless", "opencv-python"}
    there = robot_answers(client_only, tmp_path, base_url)
    assert there["modules"] == []  # no OpenCV: its PNGs came from the pure encoder
    here = robot_answers(sys.executable, ROOT, base_url)
    assert "cv2" in here["modules"]  # this Python encodes with OpenCV
    assert there["steps"][0][0] == "goal"
    for key in ("values", "plan", "steps"):
        assert there[key] == here[key], key  # the same pixels reach the server


def modules_of(vpython: Path, code: Path, statement: str) -> set[str]:
    probe = f"import sys; {statement}; print(' '.join(sorted(sys.modules)))"
    done = subprocess.run(
        [str(vpython), "-c", probe], cwd=code, capture_output=True, text=True, check=True
    )
    return set(done.stdout.split())


def run_eval(python: Path | str, cwd: Path, url: str, out: Path, *extra: str) -> str:
    cmd = [str(python), "-m", "sim_runner", "eval", "--server", url, "--out", str(out)]
    done = subprocess.run(
        [*cmd, *extra], cwd=cwd, capture_output=True, text=True, timeout=900, check=False
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stderr


def records(out: Path) -> list[dict]:
    lines = (out / "episodes.jsonl").read_text().splitlines()
    return [{k: v for k, v in json.loads(line).items() if k != "timings_s"} for line in lines]


def test_the_harness_needs_neither_torch_nor_fastapi(harness: tuple[Path, Path]) -> None:
    vpython, code = harness
    version = subprocess.run(
        [str(vpython), "-c", "import sys; print('%d.%d' % sys.version_info[:2])"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    assert version == HARNESS_PYTHON
    statement = "import sim_runner.__main__, sim_runner.runner, client"
    statement += "; from sim_runner.commands import build_parser; build_parser()"
    loaded = modules_of(vpython, code, statement)
    assert not {"torch", "fastapi", "starlette", "uvicorn", "pydantic"} & loaded
    client_file = subprocess.run(
        [str(vpython), "-c", "import client; print(client.__file__)"],
        cwd=code,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    assert "site-packages" in client_file  # the installed distribution, not a source copy


def test_eval_from_python_3_9_matches_this_python(
    harness: tuple[Path, Path], base_url: str, tmp_path: Path
) -> None:
    vpython, code = harness
    args = ("--episodes", "2", "--method", "vlv", "--max-steps", "150")
    old = tmp_path / "py39"
    notes = run_eval(vpython, code, base_url, old, *args, "--workers", "2")
    assert "matplotlib is not installed" in notes  # tables and records, no plots
    assert {"summary.json", "tables.md", "episodes.jsonl"} <= {p.name for p in old.iterdir()}
    assert not list(old.glob("*.png"))
    here = tmp_path / "here"
    episodes = str(old / "episodes.json.gz")
    run_eval(sys.executable, ROOT, base_url, here, *args, "--episodes-file", episodes)
    assert len(records(old)) == 2
    by_key = {(r["method"], r["episode_id"]): r for r in records(here)}
    for r in records(old):
        assert r == by_key[(r["method"], r["episode_id"])]


def test_the_learning_commands_say_what_they_need(harness: tuple[Path, Path]) -> None:
    vpython, code = harness
    done = subprocess.run(
        [str(vpython), "-m", "sim_runner", "train", "--help"],
        cwd=code,
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0  # --help of the stand-in parser
    for options in ([], ["--tours", "data/tours", "--out", "x"]):  # options change nothing
        done = subprocess.run(
            [str(vpython), "-m", "sim_runner", "train", *options],
            cwd=code,
            capture_output=True,
            text=True,
            check=False,
        )
        assert done.returncode == 2
        assert "needs the full project" in done.stderr and "pip install -e ." in done.stderr
