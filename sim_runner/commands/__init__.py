"""The harness's commands, ``python -m sim_runner COMMAND``: the registry and the parser.

Each command is a module of this package holding NAME (the command), HELP (its line in
``--help``), ``add_arguments(parser)`` (its options) and ``run(args) -> int`` (the exit status).
A command that needs more than the evaluation harness names it in REQUIRES (top-level module
names, e.g. ``("torch",)``): where one is not installed, a stand-in parser says so. The modules
are imported when the parser is built, so they import nothing heavy at module level (torch,
fastapi: inside run()); ``--help`` and ``eval`` work in a Python with the harness only.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import importlib.util
import sys
from types import ModuleType

from sim_runner.simulators import SimulatorUnavailable

DESCRIPTION = (
    "``python -m sim_runner``: ObjectGoal evaluation of the server, as a robot would use it."
)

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
    "semantic-checks": "sim_runner.commands.semantic_checks",
    "train-trunk": "sim_runner.commands.train_trunk",
}


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows every option's default, unless its help says it already or it has none."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        none = default is None or default is False or default is argparse.SUPPRESS
        if none or "default" in text.lower() or not action.option_strings:
            return text
        return super()._get_help_string(action) or text


def build_parser() -> argparse.ArgumentParser:
    """The ``python -m sim_runner`` parser: every registered command."""
    p = argparse.ArgumentParser(
        prog="python -m sim_runner", description=DESCRIPTION, formatter_class=HelpFormatter
    )
    sub = p.add_subparsers(
        dest="command",
        required=True,
        parser_class=functools.partial(argparse.ArgumentParser, formatter_class=HelpFormatter),
    )
    for name, path in COMMANDS.items():
        add_command(sub, name, importlib.import_module(path))
    return p


def add_command(sub: argparse._SubParsersAction, name: str, module: ModuleType) -> None:
    """Add one command's parser (or, where it cannot run here, a stand-in that says why)."""
    if name != module.NAME:
        raise ValueError(f"the registry's {name!r} is {module.__name__}, command {module.NAME!r}")
    why = missing_requirement(module)
    if why is not None:
        stub = sub.add_parser(name, help="(unavailable in this Python: needs torch)")
        stub.set_defaults(func=lambda _args: _unavailable(name, why))
        return
    parser = sub.add_parser(name, help=module.HELP)
    module.add_arguments(parser)
    parser.set_defaults(func=module.run)


def missing_requirement(module: ModuleType) -> str | None:
    """Why the command cannot run in this Python (a module of its REQUIRES is not installed),
    or None."""
    for required in getattr(module, "REQUIRES", ()):
        if importlib.util.find_spec(required) is None:
            return f"ModuleNotFoundError: No module named {required!r}"
    return None


def _unavailable(command: str, why: str) -> int:
    print(
        f"error: '{command}' needs the full project (torch, on Python 3.10 or later), which "
        f"this Python cannot import ({why}); run it where `pip install -e .` was done",
        file=sys.stderr,
    )
    return 2


def main(argv: list[str] | None = None) -> int:
    """Parse the command line and run the command; its exit status."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except SimulatorUnavailable as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
