"""The client's own distribution (client/pyproject.toml) and the project's agree.

The project's distribution ships the same ``client`` package from the same folder, so whatever
the client needs, the project must install too; and the client distribution must hold nothing
the robot does not need (no torch, no web framework).
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[2]


def names(requirements: list[str]) -> set[str]:
    """Distribution names of PEP 508 requirement strings, normalised (PEP 503)."""
    out = set()
    for requirement in requirements:
        name = re.match(r"[A-Za-z0-9._-]+", requirement.strip())
        assert name, requirement
        out.add(re.sub(r"[-_.]+", "-", name.group(0)).lower())
    return out


def test_the_project_installs_everything_the_client_needs() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    client = tomllib.loads((ROOT / "client" / "pyproject.toml").read_text())["project"]
    needed = names(client["dependencies"])
    for extra in client.get("optional-dependencies", {}).values():
        needed |= names(extra)
    assert needed == {"httpx", "numpy", "opencv-python-headless"}
    assert needed <= names(project["project"]["dependencies"])
    assert "client*" in project["tool"]["setuptools"]["packages"]["find"]["include"]


def test_the_client_distribution_is_only_the_client() -> None:
    client = tomllib.loads((ROOT / "client" / "pyproject.toml").read_text())
    assert client["project"]["name"] == "vlv-client"
    assert client["project"]["requires-python"] == ">=3.9"
    assert names(client["project"]["dependencies"]) == {"httpx", "numpy"}
    assert client["tool"]["setuptools"]["packages"] == ["client"]
    assert not names(client["project"]["dependencies"]) & {"torch", "fastapi", "uvicorn"}
