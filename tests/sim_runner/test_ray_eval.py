"""`python -m sim_runner eval --ray`: how the option parses, and what it says without Ray (the
run itself, against a local run, is in tests/e2e/test_sim_runner.py)."""

from __future__ import annotations

import sys

import pytest

from sim_runner.commands import build_parser
from sim_runner.runner import RAY_MISSING, ray_session


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        ([], None),
        (["--ray"], "local"),
        (["--ray", "--episodes", "3"], "local"),  # a following option is not taken as ADDRESS
        (["--ray", "auto"], "auto"),
        (["--ray", "ray://head:10001", "--episodes", "3"], "ray://head:10001"),
        (["--ray=127.0.0.1:6379"], "127.0.0.1:6379"),
    ],
)
@pytest.mark.parametrize("command", ["eval", "calibrate"])
def test_ray_option_parses_with_and_without_an_address(
    command: str, argv: list[str], expected: str | None
) -> None:
    args = build_parser().parse_args([command, *argv])
    assert args.ray == expected
    assert args.episodes == (3 if "--episodes" in argv else None)


def test_without_ray_installed_the_error_says_how_to_install_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")  # restored after (ray_session sets it)
    with pytest.raises(SystemExit, match=r"pip install 'ray>=2.9'") as raised, ray_session():
        pass
    assert str(raised.value) == RAY_MISSING
