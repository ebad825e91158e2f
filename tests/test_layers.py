"""The layer rules and size limits of the code base, checked on the code itself.

- ``client`` is the robot's library: importing it loads no torch, fastapi, starlette, uvicorn,
  service or sim_runner code;
- the pure modules (the planner, the policy, the mapper) load no fastapi, torch or httpx;
- ``service`` never loads ``sim_runner`` (the server does not depend on its evaluation harness);
- no product file is over 600 lines, and no function over 80 unless its docstring says why it
  is one piece.
"""

from __future__ import annotations

import ast
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("client", "service", "sim_runner")
MAX_FILE_LINES = 600
MAX_FUNCTION_LINES = 80


def loaded_after(imports: str) -> set[str]:
    """Top-level packages in sys.modules after running ``imports`` in a fresh interpreter."""
    code = (
        f"import sys\n{imports}\nprint(','.join(sorted({{m.split('.')[0] for m in sys.modules}})))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
        cwd=ROOT,
    )
    return set(out.stdout.strip().split(","))


def test_client_loads_no_server_or_harness_code() -> None:
    loaded = loaded_after(
        "import client, client.mapping, client.wire, client.grid, client.detections"
    )
    assert not loaded & {"torch", "fastapi", "starlette", "uvicorn", "service", "sim_runner"}


@pytest.mark.parametrize(
    "module", ["service.planning", "service.policy", "client.vocabulary", "client.mapping"]
)
def test_pure_modules_load_no_web_torch_or_http(module: str) -> None:
    loaded = loaded_after(f"import {module}")
    assert not loaded & {"fastapi", "starlette", "torch", "httpx", "uvicorn"}, module


def test_the_http_client_loads_on_first_use() -> None:
    assert "httpx" not in loaded_after("import client")
    assert "httpx" in loaded_after("from client import Client")


def _modules(package: str) -> list[str]:
    path = ROOT / package
    names = [package]
    for info in pkgutil.walk_packages([str(path)], prefix=f"{package}."):
        if not info.name.endswith("__main__"):
            names.append(info.name)
    return names


def test_service_never_loads_sim_runner() -> None:
    modules = _modules("service")
    assert "service.app" in modules and len(modules) > 20
    loaded = loaded_after("\n".join(f"import {m}" for m in modules))
    assert "sim_runner" not in loaded


def _python_files() -> list[Path]:
    return sorted(p for package in PACKAGES for p in (ROOT / package).rglob("*.py"))


def test_product_files_are_at_most_600_lines() -> None:
    long = {
        str(p.relative_to(ROOT)): n
        for p in _python_files()
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_FILE_LINES
    }
    assert not long, f"over {MAX_FILE_LINES} lines: {long}"


def test_long_functions_say_why_they_are_one_piece() -> None:
    unexplained = []
    for path in _python_files():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            length = node.end_lineno - node.lineno + 1
            doc = ast.get_docstring(node) or ""
            if length > MAX_FUNCTION_LINES and "one piece" not in doc:
                unexplained.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({length})")
    assert not unexplained, "functions over 80 lines without a reason: " + ", ".join(unexplained)
