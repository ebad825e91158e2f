"""The benchmarks stay runnable and their results stay indexed.

Scripts: every script in benchmarks/ imports (from its path, with the repository root and
benchmarks/ on sys.path, as ``python benchmarks/X.py`` has them), runs nothing at import, has a
callable ``main`` and answers ``--help``. ``--help`` is asked of every script in this process,
after the import (so each parser is built and formatted); as a subprocess, the way a user runs
it, only of a few representative scripts: a run of each script would import torch afresh, and
all of them take longer than this test may on a loaded 2-core machine. The few cover a
stdlib-only script, the two that import a sibling script, and one that loads torch and the
model runtimes.

Results: benchmarks/results/README.md names every file and folder under benchmarks/results
(itself or a folder holding it), every path it links exists, and so does every results path
that the documents cite.
"""

from __future__ import annotations

import ast
import importlib.util
import os
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = ROOT / "benchmarks"
RESULTS = BENCHMARKS / "results"
INDEX = RESULTS / "README.md"
SCRIPTS = sorted(BENCHMARKS.glob("*.py"))
#: Run as subprocesses: stdlib only; sibling imports (two); torch and the model runtimes.
SUBPROCESS_HELP = (
    "bench_episodes.py",
    "ablation_table.py",
    "bench_sessions.py",
    "bench_runtimes.py",
)
HELP_TIMEOUT_S = 60.0
HELP_TOTAL_S = 150.0


# ---- the scripts -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def import_path() -> Iterator[None]:
    """The repository root and benchmarks/ first on sys.path while this module's tests run."""
    saved = list(sys.path)
    sys.path[:0] = [str(ROOT), str(BENCHMARKS)]
    try:
        yield
    finally:
        sys.path[:] = saved


def load_script(path: Path) -> ModuleType:
    """Import a benchmark script from its path, under its own name, as its siblings import it."""
    name = path.stem
    loaded = sys.modules.get(name)
    if loaded is not None and Path(getattr(loaded, "__file__", "")).resolve() == path.resolve():
        return loaded
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None, path
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses and sibling imports look the module up there
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
    return module


def top_level_work(path: Path) -> list[str]:
    """Statements at a script's top level that do something when it is imported.

    Allowed: the docstring, imports, definitions, assignments and the ``__main__`` guard.
    """
    allowed = (
        ast.Import,
        ast.ImportFrom,
        ast.FunctionDef,
        ast.AsyncFunctionDef,
        ast.ClassDef,
        ast.Assign,
        ast.AnnAssign,
    )
    found = []
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, allowed):
            continue
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant):
            continue  # a docstring
        if isinstance(node, ast.If) and "__main__" in ast.unparse(node.test):
            continue
        found.append(f"line {node.lineno}: {ast.unparse(node).splitlines()[0]}")
    return found


def test_there_are_scripts_to_check() -> None:
    assert len(SCRIPTS) >= 10, SCRIPTS
    assert all((BENCHMARKS / name).is_file() for name in SUBPROCESS_HELP)


def test_the_work_scan_finds_work(tmp_path: Path) -> None:
    path = tmp_path / "probe.py"
    path.write_text('"""Doc."""\nimport sys\nX = f(1)\nmain()\nfor i in range(2):\n    pass\n')
    assert [w.split(":")[0] for w in top_level_work(path)] == ["line 4", "line 5"]


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.stem)
def test_script_imports_without_running(
    path: Path, import_path: None, capsys: pytest.CaptureFixture[str]
) -> None:
    assert not top_level_work(path), f"{path.name} does work at import"
    module = load_script(path)
    assert callable(getattr(module, "main", None)), f"{path.name} has no callable main()"
    assert capsys.readouterr().out == "", f"{path.name} printed at import"


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.stem)
def test_script_help_in_process(
    path: Path,
    import_path: None,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    module = load_script(path)
    monkeypatch.setattr(sys, "argv", [str(path), "--help"])
    with pytest.raises(SystemExit) as stopped:
        module.main()
    assert stopped.value.code in (0, None)
    out = capsys.readouterr().out
    assert out.startswith(f"usage: {path.name}"), out[:200]
    assert "--help" in out


def test_representative_scripts_help_as_subprocesses() -> None:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    env.setdefault("OMP_NUM_THREADS", "1")
    deadline = time.monotonic() + HELP_TOTAL_S
    for name in SUBPROCESS_HELP:
        left = deadline - time.monotonic()
        assert left > 1, f"--help of {SUBPROCESS_HELP} took over {HELP_TOTAL_S:.0f} s together"
        done = subprocess.run(
            [sys.executable, str(BENCHMARKS / name), "--help"],
            cwd=ROOT,
            env=env,
            capture_output=True,
            text=True,
            timeout=min(HELP_TIMEOUT_S, left),
        )
        assert done.returncode == 0, f"{name} --help: {done.stderr[-2000:]}"
        assert done.stdout.startswith(f"usage: {name}"), done.stdout[:200]


# ---- the results index -------------------------------------------------------------------------

LINK = re.compile(r"\]\(([^)\s]+)\)")
#: A results path as the documents cite it: benchmarks/results/... or results/... (globs allowed).
CITED = re.compile(r"(?<![\w/.-])((?:benchmarks/)?results/[\w.*+/-]*)")


def index_links() -> list[str]:
    return [t.split("#")[0] for t in LINK.findall(INDEX.read_text()) if not re.match("^[a-z]+:", t)]


def indexed_paths() -> set[Path]:
    """The paths under benchmarks/results that the index links."""
    resolved = {(RESULTS / target).resolve() for target in index_links() if target}
    return {p for p in resolved if RESULTS.resolve() in p.parents}


def test_every_path_the_index_links_exists() -> None:
    links = index_links()
    assert len(links) > 40, "the index links fewer paths than expected"
    missing = [t for t in links if not (RESULTS / t).exists()]
    assert not missing, f"{INDEX.name} links paths that do not exist: {missing}"


def unlisted(root: Path, named: set[Path]) -> list[str]:
    """What under root the index misses: a path is listed when it, or a folder above it, is
    named; a folder that is not named is listed when everything in it is. Each missing folder
    is reported once, not with every file inside it; the index itself is left out."""
    root = root.resolve()

    def missing_in(folder: Path) -> tuple[list[str], bool]:
        """The missing paths in folder, and whether nothing in it is listed at all."""
        found, none_listed = [], True
        for path in sorted(folder.iterdir()):
            if path in named or (path.name == INDEX.name and folder == root):
                none_listed = False
                continue
            relative = path.relative_to(root).as_posix()
            inside, whole = missing_in(path) if path.is_dir() else ([relative], True)
            found += [relative] if path.is_dir() and whole else inside
            none_listed = none_listed and whole
        return found, none_listed

    return missing_in(root)[0]


def test_every_result_is_in_the_index() -> None:
    missing = unlisted(RESULTS, indexed_paths())
    assert not missing, f"results missing from {INDEX.relative_to(ROOT)}: {missing}"


def test_the_coverage_check_sees_what_is_unlisted(tmp_path: Path) -> None:
    names = ("README.md", "a.json", "run/summary.json", "run/paired/p.md", "new/x.json")
    for name in (*names, "deep/part/listed.md", "deep/part/not.md", "deep/gone/x.md"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text("{}")
    (tmp_path / "half").mkdir()
    (tmp_path / "half" / "listed.md").write_text("")
    (tmp_path / "half" / "not.md").write_text("")
    named = {(tmp_path / n).resolve() for n in ("run", "half/listed.md", "deep/part/listed.md")}
    assert unlisted(tmp_path, named) == [
        "a.json",
        "deep/gone",
        "deep/part/not.md",
        "half/not.md",
        "new",
    ]
    named |= {(tmp_path / n).resolve() for n in ("a.json", "half/not.md", "new/x.json")}
    named |= {(tmp_path / n).resolve() for n in ("deep/gone", "deep/part/not.md")}
    assert unlisted(tmp_path, named) == []


def cited_results() -> list[tuple[str, str]]:
    """(document, path) for every results path cited in the README, docs and benchmarks/README."""
    documents = [ROOT / "README.md", *(ROOT / "docs").glob("*.md"), BENCHMARKS / "README.md"]
    cited = []
    for document in documents:
        for token in CITED.findall(document.read_text()):
            cited.append((document.relative_to(ROOT).as_posix(), token.rstrip(".")))
    return cited


def test_the_results_the_documents_cite_exist() -> None:
    cited = cited_results()
    assert len(cited) > 30, cited
    missing = []
    for document, token in cited:
        base = ROOT if token.startswith("benchmarks/") else BENCHMARKS
        if not list(base.glob(token.rstrip("/"))):
            missing.append(f"{document}: {token}")
    assert not missing, f"cited results that do not exist: {missing}"
