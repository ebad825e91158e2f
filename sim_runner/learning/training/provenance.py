"""Where a trained model came from: the command that made it and the commit of the code."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def command_line() -> str:
    """This process's command, as a user would type it (``python -m sim_runner ...``)."""
    if sys.argv and sys.argv[0].endswith(("__main__.py", "sim_runner")):
        return " ".join(["python -m sim_runner", *sys.argv[1:]])
    return " ".join(sys.argv)


def git_commit() -> str | None:
    """The working tree's commit (with -dirty), or None outside a git checkout."""
    try:
        root = Path(__file__).resolve().parents[2]
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--abbrev=12"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None
