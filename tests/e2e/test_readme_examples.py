"""The API examples of the README and of docs/, run as a reader would run them, against a
real server.

The Python snippets run in a fresh interpreter, and the curl blocks in bash with the real curl,
each with the document's address swapped for the test server's. Every command in them must
succeed, and the answers they print must be the ones the document shows. The API-key example
runs against a server with those keys on. The install commands are the CI script's (and
tests/test_readme.py checks they are the same); every ``python -m sim_runner`` command in the
documents is parsed by tests/test_readme.py, and the evaluation tests run the commands.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from sim_runner.launcher import ServerProcess, spawn_server
from tests.e2e.doc_examples import run_python_example

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[2]
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def blocks(path: Path) -> list[tuple[str, str]]:
    """(language, body) of every fenced block of a document."""
    return re.findall(r"```(\w+)\n(.*?)```", path.read_text(), re.S)


def python_blocks(path: Path) -> list[str]:
    """The Python examples that call a server (not signatures shown for reference)."""
    return [body for lang, body in blocks(path) if lang == "python" and ":8000" in body]


def curl_blocks(path: Path, keyed: bool = False) -> list[str]:
    """The curl blocks against a server, with or without an API key."""
    return [
        body
        for lang, body in blocks(path)
        if lang == "bash"
        and re.search(r"curl .*(localhost|127\.0\.0\.1):8000", body)
        and ("Authorization" in body) == keyed
        and "docker" not in body
    ]


#: (document, snippet): every Python example, and every curl block for an open server.
PYTHON = [(p.relative_to(ROOT).as_posix(), b) for p in DOCUMENTS for b in python_blocks(p)]
CURL = [(p.relative_to(ROOT).as_posix(), b) for p in DOCUMENTS for b in curl_blocks(p)]
KEYED_CURL = [(p.relative_to(ROOT).as_posix(), b) for p in DOCUMENTS for b in curl_blocks(p, True)]
#: The keys of the API-key example.
EXAMPLE_KEYS = "k1,k2"


def test_the_documents_have_the_examples_this_file_runs() -> None:
    in_readme = [b for d, b in CURL if d == "README.md"]
    assert len([b for d, b in PYTHON if d == "README.md"]) == 2
    assert len(in_readme) >= 3  # health and value, plan, sessions
    assert any("next_goal" in b for b in in_readme)
    assert [d for d, _ in KEYED_CURL] == ["docs/deployment.md"]


def ids(examples: list[tuple[str, str]]) -> list[str]:
    return [f"{document}:{i}" for i, (document, _) in enumerate(examples)]


@pytest.mark.parametrize(("document", "snippet"), PYTHON, ids=ids(PYTHON))
def test_python_example_runs(document: str, snippet: str, base_url: str, tmp_path: Path) -> None:
    done = run_python_example(snippet, base_url, tmp_path)
    assert done.returncode == 0, f"{document}: {done.stderr[-3000:]}"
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
    script = "set -euo pipefail\n" + re.sub(r"(localhost|127\.0\.0\.1):8000", host, block)
    script = script.replace("python -c", f"{sys.executable} -c")
    return subprocess.run(
        ["bash", "-c", script], cwd=cwd, capture_output=True, text=True, timeout=300, check=False
    )


@pytest.mark.skipif(shutil.which("curl") is None, reason="curl is not installed")
@pytest.mark.parametrize(("document", "block"), CURL, ids=ids(CURL))
def test_curl_example_runs(document: str, block: str, base_url: str, tmp_path: Path) -> None:
    done = run_curl_block(block, base_url, tmp_path)
    assert done.returncode == 0, f"{document}: {done.stderr[-3000:]}"
    answers = json_objects(done.stdout)
    assert answers, done.stdout
    for answer in answers:
        assert "error" not in answer, answer


@pytest.mark.skipif(shutil.which("curl") is None, reason="curl is not installed")
def test_the_worked_session_answer_is_the_one_shown(base_url: str, tmp_path: Path) -> None:
    """The sessions block's next_goal answer has the direction and score the README prints."""
    (block,) = [b for d, b in CURL if d == "README.md" and "next_goal" in b]
    shown = re.search(r'"direction":(\d+),"score":([\d.]+)', block)
    assert shown, "the README shows the answer's direction and score"
    done = run_curl_block(block, base_url, tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    first = next(a for a in json_objects(done.stdout) if "action" in a)
    assert first["action"] == "goal"
    assert first["direction"] == int(shown.group(1))
    assert first["score"] == pytest.approx(float(shown.group(2)), abs=1e-3)


@pytest.fixture(scope="module")
def keyed_url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A server with the example's keys on (an untrained model on torch: no runtime choice)."""
    env = {
        "VLV_API_KEYS": EXAMPLE_KEYS,
        "VLV_UNTRAINED": "true",
        "VLV_RUNTIME": "torch",
        "VLV_TORCH_THREADS": "1",
        "VLV_LOG_LEVEL": "warning",
    }
    server: ServerProcess
    with spawn_server(tmp_path_factory.mktemp("keyed"), env) as server:
        yield server.url


@pytest.mark.skipif(shutil.which("curl") is None, reason="curl is not installed")
@pytest.mark.parametrize(("document", "block"), KEYED_CURL, ids=ids(KEYED_CURL))
def test_api_key_example_runs(document: str, block: str, keyed_url: str, tmp_path: Path) -> None:
    """The API-key example makes a session with its key; the same request without it is 401."""
    done = run_curl_block(block, keyed_url, tmp_path)
    assert done.returncode == 0, f"{document}: {done.stderr[-3000:]}"
    (answer,) = json_objects(done.stdout)
    assert "session_id" in answer, answer
    without = run_curl_block(re.sub(r'-H "Authorization: [^"]*" ', "", block), keyed_url, tmp_path)
    (refused,) = json_objects(without.stdout)
    assert refused["error"]["code"] == "UNAUTHORIZED", refused
