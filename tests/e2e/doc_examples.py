"""Running a document's Python example as a reader would: a fresh interpreter, the project on
its path, the example's server address pointed at the test's server."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
#: The address the documents' examples call.
DOC_URL = "http://127.0.0.1:8000"


def run_python_example(code: str, base_url: str, cwd: Path) -> subprocess.CompletedProcess:
    """code run with base_url for DOC_URL, in cwd, bounded to 300 s; its output captured."""
    return subprocess.run(
        [sys.executable, "-c", code.replace(DOC_URL, base_url)],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )
