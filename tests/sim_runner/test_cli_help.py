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


def _modules() -> dict[str, object]:
    import importlib

    from sim_runner.commands import COMMANDS as REGISTRY

    return {name: importlib.import_module(path) for name, path in REGISTRY.items()}


def test_the_command_list_gives_each_command_one_line_and_an_example() -> None:
    text = build_parser().format_help()
    listing = text[text.index("commands:") : text.index("examples:")].splitlines()
    modules = _modules()
    for name, module in modules.items():
        (line,) = [row for row in listing if row.split()[:1] == [name]]
        assert line.split(None, 1)[1] == module.HELP, f"{name}'s summary wraps: {line!r}"
        assert module.EXAMPLES[0].splitlines()[0] in text, name
    assert text.splitlines()[0] == "usage: python -m sim_runner [-h] COMMAND ..."


@pytest.mark.parametrize("name", sorted(_modules()))
def test_each_command_describes_itself_and_its_examples_parse(name: str) -> None:
    import shlex

    module = _modules()[name]
    parser = build_parser()
    text = COMMANDS[name].format_help()
    assert getattr(module, "DESCRIPTION", module.HELP).split()[0] in text
    assert text.splitlines()[0].startswith(f"usage: python -m sim_runner {name} [options]")
    assert module.EXAMPLES, f"{name} has no example"
    for example in module.EXAMPLES:
        for line in example.splitlines():
            assert line in text, f"{name} --help lacks its example line {line!r}"
        words = shlex.split(example.replace("\\\n", " "), comments=True)
        assert words[:3] == ["python", "-m", "sim_runner"], example
        args = parser.parse_args(words[3:])  # every option of the example is one it has
        assert args.command == words[3]


def test_eval_help_opens_with_one_usage_line_and_groups_its_options() -> None:
    text = COMMANDS["eval"].format_help()
    assert text.splitlines()[0] == "usage: python -m sim_runner eval [options]"
    assert text.splitlines()[1] == ""
    groups = {g.title: {o for a in g._group_actions for o in a.option_strings}
              for g in COMMANDS["eval"]._action_groups}  # fmt: skip
    assert {"--scene-dataset", "--scenes-dir", "--scenes", "--category-table"} <= groups[
        "Habitat (--sim habitat)"
    ]
    assert {"--look-noise", "--world", "--world-control", "--split"} <= groups[
        "embedded simulator (--sim embedded, the default)"
    ]
    assert {"--server", "--checkpoint", "--ray", "--runtime"} <= groups["the server"]
    assert {"--quick", "--method", "--episodes", "--workers", "--out", "--sim"} <= groups[
        "common options"
    ]
    learning = {o for g in COMMANDS["train"]._action_groups if g.title.startswith("learning")
                for a in g._group_actions for o in a.option_strings}  # fmt: skip
    assert {"--gamma", "--lr", "--steps", "--inverse-epochs"} <= learning


def test_ray_help_names_what_pip_can_install() -> None:
    # The project is installed from its checkout (it is not on the package index): the help
    # names Ray itself, or the checkout's extra.
    (ray,) = [a for a in COMMANDS["eval"]._actions if "--ray" in a.option_strings]
    assert "pip install 'ray>=2.9'" in ray.help and "-e '.[ray]'" in ray.help
    assert "vlv-nav[" not in COMMANDS["eval"].format_help()


def test_without_torch_a_learning_command_with_options_says_what_it_needs() -> None:
    blocked = (
        "import sys\nsys.modules['torch'] = None\nfrom sim_runner.commands import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    done = _run_python(blocked, "train", "--tours", "x", "--steps", "10")
    assert done.returncode == 2, done.stderr
    assert "unrecognized arguments" not in done.stderr
    assert "'train' needs the full project" in done.stderr
    assert "pip install -e ." in done.stderr
    done = _run_python(blocked, "eval", "--no-such-option")  # a whole parser still says so
    assert done.returncode == 2 and "unrecognized arguments: --no-such-option" in done.stderr


def test_no_help_shows_an_escaped_percent() -> None:
    """argparse formats an option's help with %, not a description: '%%' in a description is
    printed as it is written."""
    shown = {name: p.format_help() for name, p in COMMANDS.items()}
    escaped = sorted(name for name, text in shown.items() if "%%" in text)
    assert not escaped, f"--help of {escaped} shows '%%'"
    assert "95% intervals" in shown["semantic-checks"]
