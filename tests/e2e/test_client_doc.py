"""docs/client.md's robot loop, run as a reader would run it, against a real server; and the
document names every TransportError code the client has."""

from __future__ import annotations

import re
from pathlib import Path

from client.errors import TRANSPORT_CODES
from tests.e2e.doc_examples import run_python_example

ROOT = Path(__file__).resolve().parents[2]
DOC = (ROOT / "docs" / "client.md").read_text()
PYTHON = re.findall(r"```python\n(.*?)```", DOC, re.S)


def test_the_robot_loop_runs(base_url: str, tmp_path: Path) -> None:
    (code,) = PYTHON
    assert "except TransportError" in code and "except ApiError" in code
    done = run_python_example(code, base_url, tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    action, status = done.stdout.split()
    assert action in ("goal", "stop", "exhausted") and status


def test_every_transport_code_is_documented() -> None:
    documented = set(re.findall(r"^\| `([A-Z_]+)` \|", DOC, re.M))
    assert set(TRANSPORT_CODES) <= documented, set(TRANSPORT_CODES) - documented
