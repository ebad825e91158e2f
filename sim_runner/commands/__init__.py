"""The harness's commands, ``python -m sim_runner COMMAND``: the registry and the parser.

Each command is a module of this package holding NAME (the command), HELP (its one line in
``--help``), EXAMPLES (command lines; the first is also listed in ``--help``), optionally
DESCRIPTION (what its own ``--help`` opens with; default HELP), ``add_arguments(parser)`` (its
options, in groups where some apply to one simulator or one stage only) and ``run(args) ->
int`` (the exit status). A command that needs more than the evaluation harness names it in
REQUIRES (top-level module names, e.g. ``("torch",)``): where one is not installed, a
stand-in parser takes any options and says what the command needs. The modules
are imported when the parser is built, so they import nothing heavy at module level (torch,
fastapi: inside run()); ``--help`` and ``eval`` work in a Python with the harness only.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import importlib.util
import sys
from collections.abc import Iterable
from types import ModuleType

from sim_runner.simulators import SimulatorUnavailable

DESCRIPTION = (
    "ObjectGoal evaluation of the server, as a robot would use it, and the learning pipeline "
    "of its model. Each command's --help says what it does, its options and an example."
)
#: Where a command's parser lists its options that no group claims, and -h.
COMMON_TITLE = "common options"

#: Command name -> its module, in the order ``--help`` lists them.
COMMANDS: dict[str, str] = {
    "eval": "sim_runner.commands.eval",
    "calibrate": "sim_runner.commands.calibrate",
    "episodes": "sim_runner.commands.episodes",
    "report": "sim_runner.commands.report",
    "tours": "sim_runner.commands.tours",
    "train": "sim_runner.commands.train",
    "value-map": "sim_runner.commands.value_map",
    "branching": "sim_runner.commands.branching",
    "probe": "sim_runner.commands.probe",
    "videos": "sim_runner.commands.videos",
    "runtime-panoramas": "sim_runner.commands.runtime_panoramas",
    "runtime-situations": "sim_runner.commands.runtime_situations",
    "semantic-checks": "sim_runner.commands.semantic_checks",
    "train-trunk": "sim_runner.commands.train_trunk",
}
#: What a command that needs the full project tells a Python that lacks it.
FULL_PROJECT = (
    "error: '{command}' needs the full project (torch, on Python 3.10 to 3.12), which this "
    "Python cannot import ({why}). Install it from the repository root: pip install "
    "torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu && pip install -e ."
)


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows every option's default, unless its help says it already or it has none; in a
    description or epilog, keeps the lines that start with spaces (examples) as written."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        none = default is None or default is False or default is argparse.SUPPRESS
        if none or "default" in text.lower() or not action.option_strings:
            return text
        return super()._get_help_string(action) or text

    def add_argument(self, action: argparse.Action) -> None:
        super().add_argument(action)
        if isinstance(action, argparse._SubParsersAction):
            # argparse measures the commands at the list's indent, then lists them deeper: a
            # name as long as runtime-panoramas would push its line to the next.
            deeper = self._current_indent + 2 * self._indent_increment
            longest = max(map(len, action.choices), default=0) + deeper
            self._action_max_length = max(self._action_max_length, longest)

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        blocks = []
        for block in text.split("\n\n"):
            if block.startswith(" "):
                blocks.append("\n".join(indent + line for line in block.splitlines()))
            else:
                blocks.append(super()._fill_text(block, width, indent))
        return "\n\n".join(blocks)


def build_parser() -> argparse.ArgumentParser:
    """The ``python -m sim_runner`` parser: every registered command."""
    modules = {name: importlib.import_module(path) for name, path in COMMANDS.items()}
    p = argparse.ArgumentParser(
        prog="python -m sim_runner",
        description=DESCRIPTION,
        epilog=examples_text(m.EXAMPLES[0] for m in modules.values()),
        formatter_class=HelpFormatter,
    )
    sub = p.add_subparsers(
        dest="command",
        metavar="COMMAND",
        title="commands",
        required=True,
        parser_class=functools.partial(argparse.ArgumentParser, formatter_class=HelpFormatter),
    )
    for name, module in modules.items():
        add_command(sub, name, module)
    return p


def examples_text(examples: Iterable[str]) -> str:
    """An epilog: the example commands (each one line, or lines joined by a backslash),
    indented so that HelpFormatter keeps them as written."""
    lines = [line for example in examples for line in example.splitlines()]
    return "examples:\n\n" + "\n".join(f"  {line}" for line in lines)


def add_command(sub: argparse._SubParsersAction, name: str, module: ModuleType) -> None:
    """Add one command's parser (or, where it cannot run here, a stand-in that says why): its
    one-line HELP in the list of commands; its DESCRIPTION (default HELP), EXAMPLES and a
    short usage line in its own --help."""
    if name != module.NAME:
        raise ValueError(f"the registry's {name!r} is {module.__name__}, command {module.NAME!r}")
    description = getattr(module, "DESCRIPTION", module.HELP)
    epilog = examples_text(module.EXAMPLES)
    why = missing_requirement(module)
    if why is not None:
        stub = sub.add_parser(
            name,
            help=f"{module.HELP} (needs the full project)",
            description=f"{description}\n\n{FULL_PROJECT.format(command=name, why=why)}",
            epilog=epilog,
            usage="%(prog)s [options]",
        )
        # main() hands it every option it is given: whatever they are, the answer is this.
        stub.set_defaults(func=lambda _args: _unavailable(name, why), stands_in=True)
        return
    parser = sub.add_parser(name, help=module.HELP, description=description, epilog=epilog)
    parser._optionals.title = COMMON_TITLE
    module.add_arguments(parser)
    shorten_usage(parser)
    parser.set_defaults(func=module.run)


def shorten_usage(parser: argparse.ArgumentParser) -> None:
    """``usage: PROG [options] POSITIONALS``, instead of argparse's list of every option;
    likewise for the parsers of a command's own subcommands."""
    formatter = parser._get_formatter()
    positionals = [
        formatter._format_args(a, a.dest)
        for a in parser._actions
        if not a.option_strings and a.help is not argparse.SUPPRESS
    ]
    parser.usage = " ".join(["%(prog)s [options]", *positionals])
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                shorten_usage(child)


def missing_requirement(module: ModuleType) -> str | None:
    """Why the command cannot run in this Python (a module of its REQUIRES is not installed),
    or None."""
    for required in getattr(module, "REQUIRES", ()):
        if importlib.util.find_spec(required) is None:
            return f"ModuleNotFoundError: No module named {required!r}"
    return None


def _unavailable(command: str, why: str) -> int:
    print(FULL_PROJECT.format(command=command, why=why), file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    """Parse the command line and run the command; its exit status."""
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra and not getattr(args, "stands_in", False):
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        return args.func(args)
    except SimulatorUnavailable as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
