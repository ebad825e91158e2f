"""The README is a front door, and what it says holds.

- It is short, and its table of contents reaches every section.
- Its two commands are the ones the CI runs, with the torch pin the CI and the image use.
- It links every document in docs/.
- Every ``python -m sim_runner`` command in it and in docs/ parses with the real parser.
- Every figure of its results table is the one in the record the row links.
- CITATION.cff is Citation File Format 1.2.0 and agrees with pyproject.toml; LICENSE is the
  licence pyproject names.

The API examples (curl and Python) run against a real server in
tests/e2e/test_readme_examples.py; the links and headings are checked in tests/test_docs.py.
"""

from __future__ import annotations

import json
import re
import shlex
import sys
from pathlib import Path

import pytest

from sim_runner.commands import build_parser

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
#: About 250 lines: a front door, not the manual.
MAX_README_LINES = 260
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def fenced(text: str, languages: tuple[str, ...] = ("bash",)) -> list[str]:
    """The bodies of the fenced blocks in the given languages."""
    return [
        body for lang, body in re.findall(r"```(\w*)\n(.*?)```", text, re.S) if lang in languages
    ]


def section(text: str, heading: str) -> str:
    """The text under a ``## heading``, up to the next ``## ``."""
    match = re.search(rf"^## {re.escape(heading)}\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    assert match, f"no section {heading!r}"
    return match.group(1)


def anchor(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


# ---- the front door ----------------------------------------------------------------------------


def test_the_readme_is_short_and_its_contents_reach_every_section() -> None:
    text = README.read_text()
    assert len(text.splitlines()) <= MAX_README_LINES
    headings = re.findall(r"^## (.+)$", text, re.M)
    contents = section(text, "Contents")
    linked = set(re.findall(r"\]\(#([^)]+)\)", contents))
    missing = [h for h in headings if h != "Contents" and anchor(h) not in linked]
    assert not missing, f"sections the table of contents omits: {missing}"


def test_the_two_commands_are_the_ones_the_ci_runs() -> None:
    setups = [b.strip() for b in fenced(README.read_text()) if b.startswith("python3 -m venv")]
    assert len(setups) == 2, setups
    main_job, tests = (s.split(" && ") for s in setups)
    first = ["python3 -m venv .venv", ". .venv/bin/activate", "pip install torch==2.13.0"]
    assert main_job == [*first, "pip install -e .", "python -m sim_runner eval --quick"]
    assert tests == [*first, "pip install -e '.[dev]'", "python -m pytest"]
    ci = (ROOT / ".ci" / "run").read_text()
    for step in ("python3 -m venv .venv", "pip install --quiet torch==2.13.0"):
        assert step in ci, step
    assert "pip install --quiet -e '.[dev]'" in ci
    assert re.search(r"^python -m pytest -q$", ci, re.M), "the CI runs the README's tests"


def test_the_cpu_torch_line_is_the_images() -> None:
    """The README's sentence for an ordinary machine names the pin and the index the image
    installs from."""
    dockerfile = (ROOT / "docker" / "Dockerfile").read_text()
    version = re.search(r"ARG TORCH_VERSION=(\S+)", dockerfile).group(1)
    index = re.search(r"--index-url (\S+)", dockerfile).group(1)
    flat = " ".join(README.read_text().split())
    assert f"pip install torch=={version} --index-url {index}" in flat


def test_the_readme_links_every_document() -> None:
    text = README.read_text()
    linked = {Path(t).name for t in re.findall(r"\]\(docs/([^)#]+)", text)}
    missing = sorted(p.name for p in DOCS.glob("*.md") if p.name not in linked)
    assert not missing, f"documents in docs/ the README does not link: {missing}"


# ---- the commands ------------------------------------------------------------------------------


def sim_runner_commands() -> list[tuple[str, str]]:
    """(document, command line) for every ``python -m sim_runner`` line of a fenced block in
    the README and docs/, continuation lines joined and comments dropped. A line with a bare
    ``...`` argument is a fragment and left out."""
    found = []
    for path in [README, *sorted(DOCS.glob("*.md"))]:
        for body in fenced(path.read_text(), ("bash", "sh")):
            for line in re.sub(r"\\\n\s*", " ", body).splitlines():
                line = re.sub(r"\s+#.*$", "", line.strip())
                if line.startswith("python -m sim_runner ") and "..." not in line.split():
                    found.append((path.relative_to(ROOT).as_posix(), line))
    return found


COMMANDS = sim_runner_commands()


@pytest.fixture(scope="module")
def parser() -> object:
    return build_parser()


def test_the_documents_have_commands_to_check() -> None:
    where = {document for document, _ in COMMANDS}
    assert len(COMMANDS) > 30
    assert {"README.md", "docs/evaluation.md", "docs/results.md", "docs/learning.md"} <= where


@pytest.mark.parametrize(
    ("document", "line"), COMMANDS, ids=[f"{d}:{i}" for i, (d, _) in enumerate(COMMANDS)]
)
def test_every_sim_runner_command_parses(
    document: str, line: str, parser: object, capsys: pytest.CaptureFixture[str]
) -> None:
    try:
        parser.parse_args(shlex.split(line)[3:])  # type: ignore[attr-defined]
    except SystemExit:
        pytest.fail(f"{document}: `{line}` does not parse: {capsys.readouterr().err[-500:]}")


# ---- the results table -------------------------------------------------------------------------

#: A row's method, by the start of its label (longest first).
METHODS = {
    "Topological Exploration": "topological_exploration",
    "Detection Seeker": "detection_seeker",
    "Strong Supervision": "strong_supervision",
    "VLV": "vlv",
}


def results_rows(text: str) -> list[list[str]]:
    """The body rows of the first table under the README's "Results", as cells."""
    table = [line for line in section(text, "Results").splitlines() if line.startswith("|")]
    assert len(table) > 2, "the results section has a table"
    return [[c.strip() for c in row.strip("|").split("|")] for row in table[2:]]


def vlv_minus(paired: dict, method: str) -> tuple[float, float, float]:
    """VLV minus the method, SPL, with its interval, from a paired.json of the two."""
    a, b = paired["methods"]
    spl = paired["groups"]["all"]["spl"]
    low, high = spl["interval"]
    if (a, b) == (method, "vlv"):
        return spl["b_minus_a"], low, high
    assert (a, b) == ("vlv", method), f"{paired['methods']} do not pair vlv with {method}"
    return -spl["b_minus_a"], -high, -low


def row_mismatches(cells: list[str]) -> list[str]:
    """How one row of the results table differs from the records it links (empty: none)."""
    label, episodes, spl, success, difference, records = cells
    plain = label.replace("*", "")
    method = next((m for name, m in METHODS.items() if plain.startswith(name)), None)
    if method is None:
        return [f"{label}: no known method"]
    stop = "policy" if "Policy Stop" in plain else "oracle"
    links = dict(re.findall(r"\[(\w+)\]\(([^)]+)\)", records))
    summary = json.loads((ROOT / links["summary"]).read_text())
    entry = summary["stops"][stop][method]
    shown = {
        "episodes": (episodes, str(entry["n"])),
        "SPL": (spl.replace("*", ""), "{mean:.3f} ± {se:.3f}".format(**entry["spl"]["overall"])),
        "success": (success, "{mean:.3f} ± {se:.3f}".format(**entry["success"]["overall"])),
    }
    if "paired" in links:
        paired = json.loads((ROOT / links["paired"]).with_name("paired.json").read_text())
        shown["paired difference"] = (
            difference,
            "{:+.3f} [{:+.3f}, {:+.3f}]".format(*vlv_minus(paired, method)),
        )
        shown["paired episodes"] = (episodes, str(paired["episodes"]))
    else:
        shown["paired difference"] = (difference, "")
    return [
        f"{label}: {what} {got!r}, the record says {want!r}"
        for what, (got, want) in shown.items()
        if got != want
    ]


def test_the_results_table_is_its_records() -> None:
    rows = results_rows(README.read_text())
    assert len(rows) >= 3
    assert {"vlv", "detection_seeker", "topological_exploration"} <= {
        next((m for name, m in METHODS.items() if r[0].replace("*", "").startswith(name)), "")
        for r in rows
    }
    mismatches = [m for row in rows for m in row_mismatches(row)]
    assert not mismatches, mismatches


def test_the_results_check_sees_a_wrong_figure() -> None:
    row = next(r for r in results_rows(README.read_text()) if "[paired]" in r[5])
    assert row_mismatches(row) == []
    for column, wrong in (
        (1, "999"),
        (2, "0.999 ± 0.001"),
        (3, "0.001 ± 0.001"),
        (4, "+0.999 [+0.998, +1.000]"),
    ):
        changed = [*row[:column], wrong, *row[column + 1 :]]
        assert row_mismatches(changed), f"a wrong column {column} went unseen"


# ---- citing and licence ------------------------------------------------------------------------


def test_the_citation_file_is_cff_and_agrees_with_pyproject() -> None:
    yaml = pytest.importorskip("yaml")  # PyYAML comes with the dev extra (schemathesis, ray)
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    project = PYPROJECT["project"]
    assert cff["cff-version"] == "1.2.0"
    assert {"cff-version", "message", "title", "authors"} <= set(cff)
    assert cff["type"] == "software"
    assert str(cff["version"]) == project["version"]
    assert cff["license"] == project["license"]
    assert all(isinstance(a, dict) and ("name" in a or "family-names" in a) for a in cff["authors"])
    (paper,) = [r for r in cff["references"] if "YouTube" in r["title"]]
    assert {"type", "title", "authors"} <= set(paper)
    assert [a["family-names"] for a in paper["authors"]] == ["Chang", "Gupta", "Gupta"]
    assert paper["year"] == 2020
    assert "2006.10034" in paper["url"]


def test_the_licence_is_the_one_pyproject_names() -> None:
    text = (ROOT / "LICENSE").read_text()
    assert PYPROJECT["project"]["license"] == "MIT"
    assert text.startswith("MIT License\n")
    holder = re.search(r"^Copyright \(c\) \d{4} (.+)$", text, re.M)
    assert holder, "LICENSE names its copyright holder"
    authors = PYPROJECT["project"].get("authors")
    expected = ", ".join(a["name"] for a in authors) if authors else "The vlv-nav authors"
    assert holder.group(1) == expected
