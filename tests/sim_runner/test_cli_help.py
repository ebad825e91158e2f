"""Every command's --help speaks of the product: each option explains itself and shows its
default, and no internal shorthand (the paper's symbols, issue numbers) reaches the reader."""

from __future__ import annotations

import argparse
import re
import subprocess
import sys

import pytest

from sim_runner.__main__ import HelpFormatter, build_parser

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
