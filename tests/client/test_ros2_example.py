"""The example ROS 2 node (examples/ros2/vlv_nav_node.py) and its document agree.

ROS 2 is not installed where these tests run, so the node is read, not run: it parses as
Python 3.10 (ROS 2 Humble's), every name it imports from the client exists, and docs/ros2.md
names each of its parameters and each ROS package it imports.
"""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
NODE = ROOT / "examples" / "ros2" / "vlv_nav_node.py"
DOC = ROOT / "docs" / "ros2.md"


def tree() -> ast.Module:
    return ast.parse(NODE.read_text(encoding="utf-8"), str(NODE), feature_version=(3, 10))


def imports() -> list[tuple[str, list[str]]]:
    """(module, names) of every from-import in the node, at any depth."""
    return [
        (node.module, [alias.name for alias in node.names])
        for node in ast.walk(tree())
        if isinstance(node, ast.ImportFrom) and node.module
    ]


def parameters() -> dict[str, object]:
    for node in tree().body:
        if isinstance(node, ast.AnnAssign) and getattr(node.target, "id", "") == "PARAMETERS":
            return ast.literal_eval(node.value)
    raise AssertionError("no PARAMETERS in the node")


def test_every_client_name_the_node_imports_exists() -> None:
    used = [(m, names) for m, names in imports() if m.split(".")[0] == "client"]
    assert {m for m, _ in used} >= {"client", "client.ros2"}
    for module, names in used:
        loaded = importlib.import_module(module)
        missing = [n for n in names if not hasattr(loaded, n)]
        assert not missing, f"{module} has no {missing}"


def test_the_document_names_every_parameter_with_its_default() -> None:
    text = DOC.read_text(encoding="utf-8")
    rows = dict(re.findall(r"^\| `(\w+)` \| `([^`]*)` \|", text, re.MULTILINE))
    params = parameters()
    assert len(params) > 10
    assert set(rows) == set(params), "parameters and the document's table differ"
    for name, default in params.items():
        assert rows[name] == (str(default) if default != "" else '""'), name


def test_the_document_names_every_ros_package_the_node_imports() -> None:
    text = DOC.read_text(encoding="utf-8")
    packages = {m.split(".")[0] for m, _ in imports()} | {
        alias.name.split(".")[0]
        for node in ast.walk(tree())
        if isinstance(node, ast.Import)
        for alias in node.names
    }
    ros = packages - {"__future__", "client", "contextlib", "math", "threading", "time"}
    ros -= {"typing", "numpy"}
    assert {"rclpy", "nav2_msgs", "tf2_ros", "vision_msgs"} <= ros
    missing = sorted(p for p in ros if p not in text)
    assert not missing, f"docs/ros2.md does not name {missing}"


def test_the_node_catches_the_clients_errors_not_httpxs() -> None:
    """The client raises TransportError (never httpx's exceptions) when no answer comes: a node
    that caught httpx's would never retry an unreachable server, and would crash instead."""
    names = {n for m, ns in imports() if m == "client" for n in ns}
    assert {"ApiError", "TransportError"} <= names
    handled = {
        ast.unparse(node.type)
        for node in ast.walk(tree())
        if isinstance(node, ast.ExceptHandler) and node.type is not None
    }
    assert "TransportError" in handled
    assert not any("httpx" in h for h in handled), handled
    source = NODE.read_text(encoding="utf-8")
    assert "import httpx" not in source
