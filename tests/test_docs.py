"""The documents stand alone and stay true: every error code the server can answer is in the
HTTP contract, no document points outside the repository, and every relative link resolves."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from service.errors import _STATUS_CODES, ERROR_TYPE_CODES
from service.planning import ERROR_CODES as PLANNING_CODES
from service.policy.high_level import POLICY_INPUT_CODES

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
HTTP_API = DOCS / "http-api.md"
#: Calls whose first string argument (after an optional status) is an error code.
CODE_CALLS = {"RouteError", "error_response", "WireError", "PolicyInputError", "PlanningError"}
CODE = re.compile(r"^[A-Z][A-Z0-9_]{3,}$")


def codes_raised_in(path: Path) -> set[str]:
    """Error codes passed to the error constructors in one source file (by its syntax)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if not isinstance(node, ast.Call):
            continue
        name = getattr(node.func, "id", getattr(node.func, "attr", None))
        args = node.args
        if name == "_raw_error" and len(args) >= 3:
            args = args[2:]
        elif name not in CODE_CALLS:
            continue
        for arg in args[:2]:
            if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                if CODE.match(arg.value):
                    found.add(arg.value)
                break
    return found


def server_codes() -> set[str]:
    sources = [*(ROOT / "service").rglob("*.py"), ROOT / "client" / "wire.py"]
    raised = set().union(*(codes_raised_in(p) for p in sources))
    tables = {*_STATUS_CODES.values(), *ERROR_TYPE_CODES.values()}
    return raised | tables | set(PLANNING_CODES) | set(POLICY_INPUT_CODES)


def test_the_scan_finds_the_codes_it_should() -> None:
    codes = server_codes()
    # One of each kind of source: a route, the wire, the policy, the planner, the protocol.
    assert {"TOO_MANY_IMAGES", "INVALID_BASE64", "NODE_LIMIT", "NO_VALID_PATH"} <= codes
    assert {"HEADERS_TOO_LARGE", "SESSION_STORE_UNAVAILABLE", "DEADLINE_EXCEEDED"} <= codes


def test_every_error_code_is_in_the_http_contract() -> None:
    text = HTTP_API.read_text()
    documented = set(re.findall(r"`([A-Z][A-Z0-9_]{3,})`", text))
    # CLIENT_GONE is never seen by a client: it is the answer to one that has left.
    missing = server_codes() - documented - {"CLIENT_GONE"}
    assert not missing, f"error codes the server answers but {HTTP_API.name} omits: {missing}"


@pytest.mark.parametrize(
    "path",
    [ROOT / "README.md", *DOCS.glob("*.md")],
    ids=lambda p: p.name,
)
def test_relative_links_resolve(path: Path) -> None:
    text = path.read_text()
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    targets += re.findall(r'<img src="([^"]+)"', text)
    for target in targets:
        if re.match(r"^[a-z]+:", target):
            continue  # a URL
        assert (path.parent / target).exists(), f"{path.name} links to missing {target}"


def heading_anchors(path: Path) -> set[str]:
    """GitHub's anchors of a Markdown file's headings (lower case, punctuation dropped, spaces
    to hyphens), outside fenced blocks."""
    text = re.sub(r"```.*?```", "", path.read_text(), flags=re.S)
    headings = re.findall(r"^#{1,6} (.+?)\s*$", text, re.M)
    return {re.sub(r"[^\w\- ]", "", h.lower()).replace(" ", "-") for h in headings}


def test_the_anchor_rule_is_githubs() -> None:
    assert heading_anchors(DOCS / "evaluation.md") >= {
        "in-habitat---sim-habitat-on-an-objectnav-dataset",
        "the-harness-in-habitat-sims-own-environment",
    }


@pytest.mark.parametrize(
    "path",
    [ROOT / "README.md", *DOCS.glob("*.md")],
    ids=lambda p: p.name,
)
def test_links_to_headings_resolve(path: Path) -> None:
    """A link's #fragment names a heading of the document it points into (itself if none)."""
    broken = []
    for target, fragment in re.findall(r"\]\(([^)#\s]*)#([^)\s]+)\)", path.read_text()):
        if re.match(r"^[a-z]+:", target) or not (target == "" or target.endswith(".md")):
            continue  # a URL, or a fragment of a file that is not Markdown
        document = path if target == "" else path.parent / target
        if fragment not in heading_anchors(document):
            broken.append(f"{target}#{fragment}")
    assert not broken, f"{path.name} links to headings that do not exist: {broken}"


def test_nothing_points_outside_the_repository() -> None:
    outside = re.compile(r"\.\./shared|shared/(DESIGN|API|STYLE)|\b(DESIGN|API)\.md\b")
    files = [ROOT / "README.md", *DOCS.rglob("*.md")]
    for package in ("service", "client", "sim_runner"):
        files += [*(ROOT / package).rglob("*.py"), *(ROOT / package).rglob("*.md")]
    hits = [
        f"{p.relative_to(ROOT)}:{n}"
        for p in files
        for n, line in enumerate(p.read_text().splitlines(), 1)
        if outside.search(line)
    ]
    assert not hits, f"pointers to documents outside the repository: {hits}"


def test_the_index_lists_every_document() -> None:
    index = DOCS / "README.md"
    linked = set(re.findall(r"\]\(([\w.-]+\.md)(?:#[^)]*)?\)", index.read_text()))
    missing = sorted(p.name for p in DOCS.glob("*.md") if p != index and p.name not in linked)
    assert not missing, f"documents {index.relative_to(ROOT)} does not list: {missing}"
