"""The layer rules and size limits of the code base, checked on the code itself.

- ``client`` is the robot's library: importing it loads no torch, fastapi, starlette, uvicorn,
  service or sim_runner code;
- the pure modules (the planner, the policy, the mapper) load no fastapi, torch or httpx;
- ``service`` never loads ``sim_runner`` (the server does not depend on its evaluation harness);
- the harness imports only the server modules listed here (``HARNESS_MAY_IMPORT``), and those
  load no web framework, pydantic or torch, so the evaluation runs on Python 3.9 beside a
  habitat-sim build; the learning pipeline, which needs the full project, may also import the
  network's modules (``LEARNING_MAY_ALSO_IMPORT``);
- no import circle between product modules, counting imports at any depth (an import inside a
  function does not hide a circle);
- no product file is over 500 lines, and no function over 80.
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
MAX_FILE_LINES = 500
MAX_FUNCTION_LINES = 80


#: Server modules (and their submodules) the harness may import: the planner, which runs in the
#: agent's loop and in the embedded simulator, and the runtimes' names (a spawned server's
#: ``--runtime``).
HARNESS_MAY_IMPORT = ("service.planning", "service.inference.runtimes.names")
#: What the learning pipeline (sim_runner.learning, the commands that train) may import besides:
#: the network, and the runtimes that score with it.
LEARNING_MAY_ALSO_IMPORT = ("service.model", "service.inference")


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
        "import client, client.mapping, client.wire, client.grid, client.detections, client.ros2"
    )
    assert not loaded & {"torch", "fastapi", "starlette", "uvicorn", "service", "sim_runner"}


#: ROS 2's Python packages: client.ros2 works on their messages without importing any.
ROS_PACKAGES = {
    "rclpy",
    "rosidl_runtime_py",
    "builtin_interfaces",
    "std_msgs",
    "geometry_msgs",
    "nav_msgs",
    "sensor_msgs",
    "vision_msgs",
    "nav2_msgs",
    "tf2_ros",
    "cv_bridge",
}


def test_the_ros_helpers_import_no_ros_module() -> None:
    """Not at import time, and nowhere in the file either (the message classes are passed in)."""
    path = ROOT / "client" / "ros2.py"
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module.split(".")[0])
    assert "numpy" in names and not names & ROS_PACKAGES
    assert not loaded_after("import client.ros2") & ROS_PACKAGES


@pytest.mark.parametrize(
    "module",
    ["service.planning", "service.policy", "client.vocabulary", "client.mapping", "client.ros2"],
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


def test_product_files_are_at_most_500_lines() -> None:
    long = {
        str(p.relative_to(ROOT)): n
        for p in _python_files()
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_FILE_LINES
    }
    assert not long, f"over {MAX_FILE_LINES} lines: {long}"


def test_no_function_is_over_80_lines() -> None:
    long = []
    for path in _python_files():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            length = node.end_lineno - node.lineno + 1
            if length > MAX_FUNCTION_LINES:
                long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({length})")
    assert not long, "functions over 80 lines: " + ", ".join(long)


def _module_files() -> dict[str, Path]:
    """Dotted name -> file of every product module (a package is its ``__init__``)."""
    files = {}
    for path in _python_files():
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        files[".".join(parts)] = path
    return files


def _imports(name: str, path: Path, known: dict[str, Path]) -> set[str]:
    """Product modules that ``name`` imports, at any depth of its code (functions included).

    ``from a.b import c`` counts as an import of ``a.b.c`` when that is a module, else of
    ``a.b``; a name that is not a product module resolves to its nearest product parent.
    """

    def nearest(dotted: str) -> str | None:
        while dotted and dotted not in known:
            dotted = dotted.rpartition(".")[0]
        return dotted or None

    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str | None] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(nearest(alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parts, *([node.module] if node.module else [])])
            for alias in node.names:
                full = f"{base}.{alias.name}"
                found.add(full if full in known else nearest(base))
    return {m for m in found if m and m != name}


def import_graph() -> dict[str, set[str]]:
    known = _module_files()
    return {name: _imports(name, path, known) for name, path in known.items()}


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    circles.append(sorted(component))
    return circles


def test_the_circle_finder_sees_a_circle_through_a_function_level_import(tmp_path: Path) -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _circles(graph) == [["a", "b", "c"]]
    known = {"pkg": tmp_path / "__init__.py", "pkg.x": tmp_path / "x.py"}
    known["pkg.x"].write_text("def f():\n    from pkg import y\n", encoding="utf-8")
    known["pkg"].write_text("from pkg.x import f\n", encoding="utf-8")
    assert _imports("pkg.x", known["pkg.x"], known) == {"pkg"}
    assert _imports("pkg", known["pkg"], known) == {"pkg.x"}


def test_no_import_circle_between_product_modules() -> None:
    graph = import_graph()
    assert len(graph) > 100 and graph["service.app"], "the graph was not read"
    assert _circles(graph) == []


def test_the_harness_imports_only_the_listed_server_modules() -> None:
    def allowed(importer: str, imported: str) -> bool:
        listed = HARNESS_MAY_IMPORT
        if importer.startswith("sim_runner.learning") or importer.startswith("sim_runner.commands"):
            listed = listed + LEARNING_MAY_ALSO_IMPORT
        return any(imported == m or imported.startswith(m + ".") for m in listed)

    graph = import_graph()
    unlisted = sorted(
        f"{importer} -> {imported}"
        for importer, imports in graph.items()
        if importer.startswith("sim_runner")
        for imported in imports
        if imported.split(".")[0] == "service" and not allowed(importer, imported)
    )
    assert not unlisted, "harness imports of unlisted server modules: " + ", ".join(unlisted)


@pytest.mark.parametrize("module", HARNESS_MAY_IMPORT)
def test_the_server_modules_the_harness_imports_load_no_pydantic_web_or_torch(
    module: str,
) -> None:
    loaded = loaded_after(f"import {module}")
    assert not loaded & {"pydantic", "pydantic_settings", "fastapi", "starlette", "torch"}, module


def test_the_harness_and_client_parse_as_python_3_9() -> None:
    """Their files must be Python 3.9 (habitat-sim's builds): parsed with 3.9's grammar."""
    files = [p for p in _python_files() if p.relative_to(ROOT).parts[0] in ("client", "sim_runner")]
    for module in HARNESS_MAY_IMPORT:
        parts = module.split(".")
        path = ROOT.joinpath(*parts)
        files += sorted(path.rglob("*.py")) if path.is_dir() else [path.with_suffix(".py")]
        # The packages above it run on import too.
        files += [ROOT.joinpath(*parts[:i], "__init__.py") for i in range(1, len(parts))]
    assert len(files) > 50 and all(p.is_file() for p in files)
    for path in files:
        ast.parse(path.read_text(encoding="utf-8"), filename=str(path), feature_version=(3, 9))
