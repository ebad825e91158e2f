"""Static checks of docker/Dockerfile, docker/compose.yaml and .dockerignore (no Docker engine).

The files are not built here (no Docker daemon on these machines), so these tests read them:
stages, user, health check, ports, that everything the Dockerfile copies is in the build
context (the repository root, filtered by .dockerignore with Docker's own matching rules), that
the shipped default model travels with it, that compose wires two servers to its Redis and
publishes them on 127.0.0.1 unless told otherwise, and that docker/README.md agrees with the
files (the install line, the published addresses, the routes open without a key).
"""

from __future__ import annotations

import fnmatch
import json
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlparse

import pytest

from service.policy.calibration import CALIBRATION_FILE
from service.security import OPEN_PATHS

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10
    import tomli as tomllib

from service.config import Settings

ROOT = Path(__file__).resolve().parents[1]
DOCKERFILE = ROOT / "docker" / "Dockerfile"
COMPOSE = ROOT / "docker" / "compose.yaml"
DOCKER_README = ROOT / "docker" / "README.md"
DOCKERIGNORE = ROOT / ".dockerignore"
DEFAULT_MODEL = "service/model/default/vlv-qnet.pt"


# ---- a small Dockerfile reader ---------------------------------------------------------------


@dataclass(frozen=True)
class Instruction:
    """One Dockerfile instruction: its keyword (upper case) and the rest of its line."""

    keyword: str
    args: str


def read_dockerfile(path: Path) -> list[list[Instruction]]:
    """The instructions of each stage (a stage starts at FROM; ARGs before it are dropped)."""
    logical: list[str] = []
    pending = ""
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not pending and (not line or line.startswith("#")):
            continue  # comments and parser directives (# syntax=...)
        if pending and line.startswith("#"):
            continue  # a comment inside a continued instruction
        if line.endswith("\\"):
            pending += line[:-1] + " "
            continue
        logical.append(pending + line)
        pending = ""
    assert not pending, "the Dockerfile ends inside a continued line"
    stages: list[list[Instruction]] = []
    for line in logical:
        keyword, _, args = line.partition(" ")
        instruction = Instruction(keyword.upper(), args.strip())
        if instruction.keyword == "FROM":
            stages.append([])
        if stages:
            stages[-1].append(instruction)
    return stages


def exec_form(args: str) -> list[str] | None:
    """The JSON array of an exec-form instruction, or None for the shell form."""
    try:
        value = json.loads(args)
    except ValueError:
        return None
    return value if isinstance(value, list) else None


def copy_sources(args: str) -> tuple[list[str], str | None]:
    """(sources, --from stage) of a COPY or ADD line; the last word is the destination."""
    words = exec_form(args) or args.split()
    options = [w for w in words if w.startswith("--")]
    rest = [w for w in words if not w.startswith("--")]
    stage = next((o.split("=", 1)[1] for o in options if o.startswith("--from=")), None)
    return rest[:-1], stage


# ---- .dockerignore, as Docker matches it (moby/patternmatcher) -------------------------------


def _pattern_regex(pattern: str) -> re.Pattern[str]:
    """moby patternmatcher's translation: ** any depth, * and ? within one path segment."""
    out, i = "^", 0
    while i < len(pattern):
        ch = pattern[i]
        if pattern.startswith("**", i):
            i += 2
            if pattern.startswith("/", i):
                i += 1
            out += ".*" if i >= len(pattern) else "(.*/)?"
            continue
        if ch == "*":
            out += "[^/]*"
        elif ch == "?":
            out += "[^/]"
        elif ch == "[":
            end = pattern.index("]", i)
            out += pattern[i : end + 1]
            i = end
        elif ch == "\\" and i + 1 < len(pattern):
            i += 1
            out += re.escape(pattern[i])
        else:
            out += re.escape(ch)
        i += 1
    return re.compile(out + "$")


def read_dockerignore(text: str) -> list[tuple[bool, re.Pattern[str]]]:
    """(is an exception, regex) per pattern line, in order."""
    rules = []
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        exception = line.startswith("!")
        pattern = line[1:].strip() if exception else line
        pattern = re.sub(r"/+", "/", pattern).strip("/")  # filepath.Clean, leading "/" dropped
        if pattern in ("", "."):
            continue
        rules.append((exception, _pattern_regex(pattern)))
    return rules


def excluded(path: str, rules: list[tuple[bool, re.Pattern[str]]]) -> bool:
    """Whether Docker leaves ``path`` (relative, with /) out of the build context: the last
    pattern matching the path or one of its parent folders decides."""
    parts = path.split("/")
    candidates = ["/".join(parts[: k + 1]) for k in range(len(parts))]
    matched = False
    for exception, regex in rules:
        if exception != matched:
            continue  # an exception only matters once excluded, a pattern only before
        if any(regex.match(c) for c in candidates):
            matched = not exception
    return matched


@pytest.fixture(scope="module")
def stages() -> list[list[Instruction]]:
    return read_dockerfile(DOCKERFILE)


@pytest.fixture(scope="module")
def ignore_rules() -> list[tuple[bool, re.Pattern[str]]]:
    return read_dockerignore(DOCKERIGNORE.read_text())


def env_of(stage: list[Instruction]) -> dict[str, str]:
    """KEY=VALUE pairs of the stage's ENV lines (the form this Dockerfile uses)."""
    env = {}
    for ins in stage:
        if ins.keyword == "ENV":
            for word in ins.args.split():
                key, sep, value = word.partition("=")
                assert sep, f"ENV {ins.args!r}: use the KEY=VALUE form"
                env[key] = value.strip("\"'")
    return env


# ---- the matcher itself ------------------------------------------------------------------


def test_dockerignore_matcher_follows_dockers_rules() -> None:
    rules = read_dockerignore("*\n!service/\n**/__pycache__\n*.md\n!README.md\n")
    assert excluded("data/tours/a.npz", rules)
    assert excluded(".venv", rules)
    assert not excluded("service/model/default/vlv-qnet.pt", rules)
    assert excluded("service/model/__pycache__/x.pyc", rules)
    assert excluded("CHANGES.md", rules)
    assert not excluded("README.md", rules)
    assert excluded("docs/README.md", read_dockerignore("docs\n"))
    assert not excluded("a/b.py", read_dockerignore("a/*.txt\n"))
    assert excluded("a/b/c.txt", read_dockerignore("a/**/*.txt\n"))
    assert excluded("a/c.txt", read_dockerignore("a/**/*.txt\n"))


# ---- Dockerfile ----------------------------------------------------------------------------


def test_multi_stage_build_on_python_3_11_slim(stages: list[list[Instruction]]) -> None:
    assert len(stages) >= 2
    text = DOCKERFILE.read_text()
    assert "python:3.11-slim" in text
    final = stages[-1]
    # The runtime stage takes the venv from an earlier stage, not from the context.
    from_stage = [copy_sources(i.args)[1] for i in final if i.keyword == "COPY"]
    assert any(from_stage), "the final stage copies nothing from a build stage"


def test_torch_is_the_cpu_build(stages: list[list[Instruction]]) -> None:
    runs = " ".join(i.args for stage in stages for i in stage if i.keyword == "RUN")
    assert "download.pytorch.org/whl/cpu" in runs
    assert re.search(r"""pip install ["']?\.\[[^\]]*redis[^\]]*\]""", runs), "extra redis"
    assert "onnxruntime" in runs, "the build checks that ONNX Runtime imports"
    assert "pip install -e" not in runs, "an editable install leaves the model outside the venv"


def test_final_stage_runs_as_a_non_root_user(stages: list[list[Instruction]]) -> None:
    users = [i.args for i in stages[-1] if i.keyword == "USER"]
    assert users, "no USER in the final stage: the server would run as root"
    user = users[-1].split(":")[0]
    assert user not in ("root", "0"), users[-1]


def test_healthcheck_hits_healthz_on_the_exposed_port(stages: list[list[Instruction]]) -> None:
    final = stages[-1]
    checks = [i.args for i in final if i.keyword == "HEALTHCHECK"]
    assert checks and "CMD" in checks[-1] and "/healthz" in checks[-1]
    assert not checks[-1].upper().startswith("NONE")
    assert "curl" not in checks[-1] and "wget" not in checks[-1], "not in python:3.11-slim"
    exposed = [p.split("/")[0] for i in final if i.keyword == "EXPOSE" for p in i.args.split()]
    env = env_of(final)
    assert exposed == [env["VLV_PORT"]]
    assert "'8000'" in checks[-1] and env["VLV_PORT"] == "8000"  # the check's fallback port
    assert env["VLV_HOST"] == "0.0.0.0"
    assert Settings.model_fields["port"].default == 8000


def test_runs_the_server_module(stages: list[list[Instruction]]) -> None:
    cmds = [exec_form(i.args) for i in stages[-1] if i.keyword == "CMD"]
    assert cmds[-1] == ["python", "-m", "service"]


def test_env_names_are_settings_the_server_reads(stages: list[list[Instruction]]) -> None:
    fields = set(Settings.model_fields)
    for key in env_of(stages[-1]):
        if key.startswith("VLV_"):
            assert key[4:].lower() in fields, key


def test_every_copied_path_is_in_the_build_context(
    stages: list[list[Instruction]], ignore_rules: list[tuple[bool, re.Pattern[str]]]
) -> None:
    sources = [
        src
        for stage in stages
        for i in stage
        if i.keyword in ("COPY", "ADD")
        for src in copy_sources(i.args)[0]
        if copy_sources(i.args)[1] is None
    ]
    assert sources
    for src in sources:
        rel = src.removeprefix("./").rstrip("/")
        path = ROOT / rel
        assert path.exists(), f"COPY {src}: not in the repository"
        assert not excluded(rel, ignore_rules), f"COPY {src}: excluded by .dockerignore"
        if path.is_dir():
            for f in path.rglob("*.py"):
                if "__pycache__" not in f.parts:
                    r = f.relative_to(ROOT).as_posix()
                    assert not excluded(r, ignore_rules), f"{r}: excluded by .dockerignore"
    # Every package setuptools installs, and the files the build reads, are copied.
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    copied = {s.removeprefix("./").rstrip("/") for s in sources}
    assert {"pyproject.toml", pyproject["project"]["readme"]} <= copied
    for include in pyproject["tool"]["setuptools"]["packages"]["find"]["include"]:
        assert include.rstrip("*") in copied, include


def test_default_model_is_in_the_context_and_installed_as_package_data(
    ignore_rules: list[tuple[bool, re.Pattern[str]]],
) -> None:
    assert (ROOT / DEFAULT_MODEL).is_file()
    assert (ROOT / DEFAULT_MODEL).stat().st_size > 1_000_000
    assert not excluded(DEFAULT_MODEL, ignore_rules)
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    patterns = pyproject["tool"]["setuptools"]["package-data"]["service.model"]
    # The checkpoint, and what the server reads beside it: a non-editable install has all three.
    beside = Path(DEFAULT_MODEL).parent
    for path in (DEFAULT_MODEL, beside / CALIBRATION_FILE, beside / "MODEL_CARD.md"):
        assert (ROOT / path).is_file(), path
        inside = str(path).removeprefix("service/model/")
        assert any(fnmatch.fnmatch(inside, p) for p in patterns), (inside, patterns)


def test_the_live_views_pages_are_installed_as_package_data() -> None:
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    patterns = pyproject["tool"]["setuptools"]["package-data"]["service.api"]
    pages = sorted((ROOT / "service" / "api" / "view").iterdir())
    assert {p.suffix for p in pages} == {".html", ".js", ".css"}
    for page in pages:
        inside = str(page.relative_to(ROOT / "service" / "api"))
        assert any(fnmatch.fnmatch(inside, p) for p in patterns), (inside, patterns)


@pytest.mark.parametrize(
    "path",
    [
        "data/tours/x.npz",
        "runs/eval/summary.json",
        ".venv/bin/python",
        ".git/HEAD",
        ".pytest_cache/v/cache/lastfailed",
        ".ruff_cache/CACHEDIR.TAG",
        "service/__pycache__/app.cpython-311.pyc",
        "vlv_nav.egg-info/PKG-INFO",
        "benchmarks/results/load/load.json",
    ],
)
def test_dockerignore_keeps_bulky_paths_out(
    path: str, ignore_rules: list[tuple[bool, re.Pattern[str]]]
) -> None:
    assert excluded(path, ignore_rules)


# ---- compose -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def compose() -> dict:
    yaml = pytest.importorskip("yaml")
    return yaml.safe_load(COMPOSE.read_text())


def _env(service: dict) -> dict[str, str | None]:
    env = service.get("environment") or {}
    if isinstance(env, list):
        env = dict(e.split("=", 1) if "=" in e else (e, None) for e in env)
    return env


def test_compose_has_redis_with_a_healthcheck(compose: dict) -> None:
    redis = compose["services"]["redis"]
    assert redis["image"].startswith("redis:7")
    assert "redis-cli" in " ".join(redis["healthcheck"]["test"])
    assert "ports" not in redis, "Redis stays on the compose network"


def test_compose_servers_share_that_redis(compose: dict) -> None:
    services = compose["services"]
    servers = {n: s for n, s in services.items() if "VLV_SESSION_STORE" in _env(s)}
    assert set(servers) >= {"vlv-a", "vlv-b"}
    host_ports = []
    for name, s in servers.items():
        env = _env(s)
        url = urlparse(env["VLV_SESSION_STORE"])
        assert url.scheme == "redis" and url.hostname in services, (name, url)
        assert "redis" in services[url.hostname]["image"]
        assert s["depends_on"][url.hostname]["condition"] == "service_healthy"
        assert env["VLV_LOG_FORMAT"] == "json"
        assert "VLV_API_KEYS" in env and env["VLV_API_KEYS"] is None, "from the shell, not set"
        for key in env:
            assert key[4:].lower() in Settings.model_fields, key
        (port,) = s["ports"]
        _, host_port, container = published(port, {})
        assert container == "8000"
        host_ports.append(host_port)
        build = s["build"]
        context = (COMPOSE.parent / build["context"]).resolve()
        assert context == ROOT and (context / build["dockerfile"]).resolve() == DOCKERFILE
    assert sorted(host_ports) == ["8000", "8001"]


def interpolate(text: str, env: dict[str, str]) -> str:
    """Compose's ``${VAR}`` and ``${VAR:-default}`` (default when VAR is unset or empty)."""

    def value(m: re.Match[str]) -> str:
        name, default = m.group(1), m.group(3)
        got = env.get(name)
        return got if got else (default or "")

    return re.sub(r"\$\{(\w+)(:-([^}]*))?\}", value, text)


def published(port: object, env: dict[str, str]) -> tuple[str, str, str]:
    """(host address, host port, container port) of a short-syntax ``ports`` entry; an entry
    without an address publishes on every interface (0.0.0.0)."""
    parts = interpolate(str(port), env).split(":")
    if len(parts) == 2:
        parts.insert(0, "0.0.0.0")
    assert len(parts) == 3, port
    return parts[0], parts[1], parts[2]


def server_ports(compose: dict, env: dict[str, str]) -> list[tuple[str, str, str]]:
    services = compose["services"].values()
    return sorted(published(p, env) for s in services for p in s.get("ports", []))


def test_compose_publishes_on_loopback_unless_told_otherwise(compose: dict) -> None:
    assert server_ports(compose, {}) == [
        ("127.0.0.1", "8000", "8000"),
        ("127.0.0.1", "8001", "8000"),
    ]
    assert {host for host, _, _ in server_ports(compose, {"VLV_BIND": "0.0.0.0"})} == {"0.0.0.0"}
    assert {host for host, _, _ in server_ports(compose, {"VLV_BIND": "10.0.0.5"})} == {"10.0.0.5"}


def test_docker_readme_says_what_compose_publishes_and_how_to_open_it(compose: dict) -> None:
    text = DOCKER_README.read_text()
    for host, port, _ in server_ports(compose, {}):
        assert f"{host}:{port}" in text, f"docker/README.md does not say {host}:{port}"
    assert "VLV_BIND=0.0.0.0" in text and "VLV_API_KEYS=" in text
    # Every docker run in it publishes on this machine only, or turns keys on.
    for line in text.splitlines():
        if line.startswith("docker run") and " -p " in line:
            assert "-p 127.0.0.1:" in line or "VLV_API_KEYS=" in line, line
    dockerfile_runs = [line for line in DOCKERFILE.read_text().splitlines() if "docker run" in line]
    assert dockerfile_runs and all("-p 127.0.0.1:" in line for line in dockerfile_runs)


def install_extras(text: str) -> list[str]:
    """The extras of every ``pip install ".[...]"`` of the project in text."""
    return re.findall(r"""pip install ["']?\.\[([^\]]*)\]""", text)


def test_docker_readme_installs_what_the_dockerfile_installs() -> None:
    (dockerfile,) = install_extras(DOCKERFILE.read_text())
    described = install_extras(DOCKER_README.read_text())
    assert described and set(described) == {dockerfile}, (described, dockerfile)


def test_docker_readme_lists_the_routes_open_without_a_key() -> None:
    text = DOCKER_README.read_text()
    for path in (*OPEN_PATHS, "/v1/view", "/v1/sessions/{id}/view"):
        assert f"`{path}`" in text, f"docker/README.md does not list {path} as open"
