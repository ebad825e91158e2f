"""Every command's --help speaks of the product: each option explains itself and shows its
default, and no internal shorthand (the paper's symbols, issue numbers) reaches the reader."""

from __future__ import annotations

import argparse
import re
import subprocess
import sys

import pytest

from sim_runner.commands import HelpFormatter, build_parser

#: Words a reader of --help cannot know: split names, the paper's symbols and figure numbers.
INTERNAL = re.compile(
    r"\bissue \d|\bV_syn\b|\bE_(train|test|video)\b|\bd_c\b|Figure S\d|\bS\d\.\d|\bf_comb\b"
    r"|\btau_c\b|\bB\b"
)


def subcommands_action() -> argparse._SubParsersAction:
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return sub


COMMANDS = dict(subcommands_action().choices)
# Commands with subcommands of their own (videos ingest, videos export): each checked too.
for _name, _parser in list(COMMANDS.items()):
    for _action in _parser._actions:
        if isinstance(_action, argparse._SubParsersAction):
            COMMANDS.update({f"{_name} {k}": v for k, v in _action.choices.items()})


def test_every_command_has_a_plain_summary() -> None:
    sub = subcommands_action()
    assert set(COMMANDS) >= {"eval", "calibrate", "episodes", "report", "tours", "train"}
    for choice in sub._choices_actions:
        assert choice.help, f"{choice.dest} has no summary"
        assert not INTERNAL.search(choice.help), f"{choice.dest}: {choice.help}"


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_option_explains_itself_and_shows_its_default(name: str) -> None:
    parser = COMMANDS[name]
    text = parser.format_help()
    assert not INTERNAL.search(text), f"{name} --help: {INTERNAL.search(text).group(0)!r}"
    formatter = HelpFormatter(prog=parser.prog)
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        label = action.option_strings or action.dest
        assert action.help, f"{name} {label} has no help"
        default = action.default
        if default is None or default is False or not action.option_strings:
            continue
        shown = formatter._get_help_string(action) or ""
        assert "default" in shown.lower(), f"{name} {label} hides its default {default!r}"


def test_report_offers_only_what_it_uses() -> None:
    options = {o for a in COMMANDS["report"]._actions for o in a.option_strings}
    assert options == {"-h", "--help", "--out", "--paired", "--methods", "--resamples", "--only"}


def test_help_runs_from_the_command_line() -> None:
    # Each command's text is checked above, in this process; here, that both programs start.
    for argv in (["sim_runner", "--help"], ["service", "-h"]):
        done = subprocess.run(
            [sys.executable, "-m", *argv], capture_output=True, text=True, timeout=120, check=False
        )
        assert done.returncode == 0, done.stderr
        assert not INTERNAL.search(done.stdout), done.stdout


def _run_python(code: str, *argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", code, *argv],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_building_the_parser_loads_no_torch_or_web_code() -> None:
    done = _run_python(
        "import sys\nfrom sim_runner.commands import build_parser\nbuild_parser()\n"
        "print(' '.join(sorted({m.split('.')[0] for m in sys.modules})))"
    )
    assert done.returncode == 0, done.stderr
    assert not {"torch", "fastapi", "starlette", "uvicorn"} & set(done.stdout.split())


def test_without_torch_the_learning_commands_say_what_they_need() -> None:
    # torch made unimportable: its commands are stand-ins that say so; eval's parser is whole.
    blocked = (
        "import sys\nsys.modules['torch'] = None\nfrom sim_runner.commands import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    for argv, status, text in (
        (["train"], 2, "needs the full project"),
        (["value-map"], 2, "needs the full project"),
        (["eval", "--help"], 0, "--value-control"),
    ):
        done = _run_python(blocked, *argv)
        assert done.returncode == status, (argv, done.stderr)
        assert text in done.stdout + done.stderr, argv


def test_the_parsers_offer_what_the_algorithms_take() -> None:
    """The command modules state some choices and defaults themselves (they import no torch):
    each must be what the learning code takes."""
    pytest.importorskip("torch")
    from dataclasses import fields

    from sim_runner.commands import value_map as value_map_command
    from sim_runner.learning.analysis import value_map
    from sim_runner.learning.training import branching, pipeline

    assert value_map_command.REDUCTIONS == value_map.REDUCTIONS
    assert COMMANDS["branching"].get_default("gamma") == branching.GAMMA
    options = {a.dest for a in COMMANDS["train"]._actions} - {"help"}
    assert options == {f.name for f in fields(pipeline.TrainOptions)}
