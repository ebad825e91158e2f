"""Which product modules the tests reach, and how: after a run with per-test contexts,

    python -m pytest --cov --cov-context=test --cov-report=
    python tests/coverage_modules.py            # or --json FILE

prints the total line coverage and, per module, its coverage and whether a direct test reaches
it (a test outside tests/e2e, in the test's own process), or only imports and end-to-end runs
(a test in tests/e2e, a server or command a test started), or nothing. Not a test itself: the
suite has no coverage floor to game; this says where the tests are thin.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import coverage

ROOT = Path(__file__).resolve().parents[1]


def classify(contexts: set[str]) -> str:
    """'direct', 'import or end to end' or 'not reached' from the contexts that ran a file's
    lines.

    A test's context is its node id with its phase, e.g. 'tests/client/test_wire.py::test_x|run'.
    Imports during collection, and the servers and commands the tests start, record the empty
    context: a module reached only so is run by no direct test (or holds definitions only).
    """
    tests = {c.split("|", 1)[0] for c in contexts if c}
    if any(not t.startswith("tests/e2e/") for t in tests):
        return "direct"
    if contexts:
        return "import or end to end"
    return "not reached"


def module_rows(data_file: Path) -> tuple[list[dict], float]:
    """Per-module rows (module, lines, covered, share, reached) and the total share."""
    cov = coverage.Coverage(data_file=str(data_file), config_file=str(ROOT / "pyproject.toml"))
    cov.load()
    data = cov.get_data()
    measured = {(ROOT / f).resolve(): f for f in data.measured_files()}
    rows, lines_all, covered_all = [], 0, 0
    for path in sorted(ROOT.glob("*/**/*.py")):
        rel = path.relative_to(ROOT).as_posix()
        if rel.split("/", 1)[0] not in ("service", "client", "sim_runner"):
            continue
        _, statements, _, missing, _ = cov.analysis2(str(path))
        if not statements:
            continue
        name = measured.get(path)
        contexts: set[str] = set()
        if name is not None:
            for ctxs in data.contexts_by_lineno(name).values():
                contexts.update(ctxs)
        covered = len(statements) - len(missing)
        lines_all += len(statements)
        covered_all += covered
        rows.append(
            {
                "module": rel,
                "lines": len(statements),
                "covered": covered,
                "share": covered / len(statements),
                "reached": classify(contexts) if covered else "not reached",
            }
        )
    return rows, covered_all / max(lines_all, 1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=ROOT / ".coverage", help="coverage data")
    parser.add_argument("--json", type=Path, help="also write the rows and total here")
    args = parser.parse_args(argv)
    if not args.data.is_file():
        print(f"no coverage data at {args.data}: run the tests with --cov first", file=sys.stderr)
        return 2
    rows, total = module_rows(args.data)
    for r in rows:
        print(f"{r['share']:6.1%}  {r['reached']:<16} {r['module']}")
    kinds = ("direct", "import or end to end", "not reached")
    counts = {k: sum(r["reached"] == k for r in rows) for k in kinds}
    lines = sum(r["lines"] for r in rows)
    print(
        f"total {total:.1%} of {lines} lines in {len(rows)} modules; reached by a direct test "
        f"{counts['direct']}, only by imports or end to end {counts['import or end to end']}, "
        f"not reached {counts['not reached']}"
    )
    if args.json:
        args.json.write_text(json.dumps({"total": total, "counts": counts, "modules": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
