"""Benchmark presets: habitat-lab's ObjectNav protocols as small TOML files (sim_runner/presets).

``eval --benchmark hm3d-objectnav`` (or ``mp3d-objectnav``) sets the options a preset names
(the simulator, the episodes, the camera, the depth range, the step budget, the success
distance, the stop mode) wherever the command line does not: an option given explicitly wins,
even one given at its default value. The actions (30 degree turns, 0.25 m steps) and the
agent's cylinder are fixed by the server's vocabulary and the Habitat backend: a preset names
them so that they are checked and recorded, not set. Each file says where in habitat-lab each
value comes from.

Nothing here reads a command line: ``apply_preset`` takes the parsed options and the names of
those given explicitly (sim_runner.commands.common.explicit_options).
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from client.vocabulary import FORWARD_STEP_M, TURN_RAD

#: Where the preset files are: one ``<name>.toml`` per benchmark.
PRESETS_DIR = Path(__file__).resolve().parent / "presets"
#: The benchmarks --benchmark takes.
BENCHMARKS: tuple[str, ...] = ("hm3d-objectnav", "mp3d-objectnav")
#: Preset keys that set an option, by section: key -> the option's destination.
OPTION_KEYS: dict[str, dict[str, str]] = {
    "": {"sim": "sim"},
    "episodes": {
        "episodes_file": "episodes_file",
        "scenes_dir": "scenes_dir",
        "episodes": "episodes",
    },
    "camera": {
        "image_width": "image_width",
        "image_height": "image_height",
        "hfov": "hfov",
        "sensor_height": "sensor_height",
    },
    "depth": {"min_depth": "min_depth", "max_depth": "max_depth"},
    "task": {"max_steps": "max_steps", "success_distance": "success_distance", "stop": "stop"},
}
#: Options whose value is a path.
PATH_OPTIONS = ("episodes_file", "scenes_dir")
#: Preset keys checked against what the harness does, by section: key -> its value here.
FIXED: dict[str, dict[str, Any]] = {
    "actions": {"turn_angle_deg": math.degrees(TURN_RAD), "forward_step_m": FORWARD_STEP_M},
    # HabitatEnv's defaults (sim_runner.habitat_env): the agent's cylinder, no wall sliding.
    "agent": {"agent_height_m": 0.88, "agent_radius_m": 0.18, "allow_sliding": False},
}


class PresetError(ValueError):
    """A preset file that cannot be read, or that asks for what the harness cannot do."""


@dataclass(frozen=True)
class Preset:
    """A benchmark preset: its name, its file, the options it sets (destination -> value, with
    None for "all" episodes) and the fixed values it checked."""

    name: str
    path: Path
    options: dict[str, Any] = field(default_factory=dict)
    fixed: dict[str, Any] = field(default_factory=dict)


def read_toml(path: Path) -> dict[str, Any]:
    """A TOML file as a dict (tomllib from Python 3.11, the tomli package before it)."""
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - the harness's Python 3.9 and 3.10
        try:
            import tomli as tomllib
        except ImportError as exc:
            raise PresetError(
                "reading a benchmark preset before Python 3.11 needs tomli: pip install tomli"
            ) from exc
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise PresetError(f"benchmark preset {path}: {exc}") from exc


def load_preset(name: str, presets_dir: Path = PRESETS_DIR) -> Preset:
    """The preset ``<name>.toml`` of presets_dir; PresetError for an unknown name, a key it
    does not know or a fixed value the harness does not have."""
    path = presets_dir / f"{name}.toml"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in presets_dir.glob("*.toml")))
        raise PresetError(f"no benchmark preset {name!r} (presets: {known})")
    body = read_toml(path)
    options: dict[str, Any] = {}
    fixed: dict[str, Any] = {}
    for section, table in _sections(body, path):
        for key, value in table.items():
            if key in OPTION_KEYS.get(section, {}):
                options[OPTION_KEYS[section][key]] = _option_value(key, value)
            elif key in FIXED.get(section, {}):
                fixed[key] = _checked(key, value, FIXED[section][key], path)
            elif not (section == "" and key == "name"):
                raise PresetError(f"{path}: unknown key {'.'.join(filter(None, (section, key)))}")
    return Preset(str(body.get("name", name)), path, options, fixed)


def _sections(body: dict[str, Any], path: Path) -> list[tuple[str, dict[str, Any]]]:
    top = {k: v for k, v in body.items() if not isinstance(v, dict)}
    tables = [(k, v) for k, v in body.items() if isinstance(v, dict)]
    unknown = [k for k, _ in tables if k not in OPTION_KEYS and k not in FIXED]
    if unknown:
        raise PresetError(f"{path}: unknown section [{unknown[0]}]")
    return [("", top), *tables]


def _option_value(key: str, value: Any) -> Any:
    if key == "episodes" and value == "all":
        return None
    return Path(value) if key in PATH_OPTIONS else value


def _checked(key: str, value: Any, expected: Any, path: Path) -> Any:
    same = value == expected if isinstance(expected, bool) else math.isclose(value, expected)
    if not same:
        raise PresetError(
            f"{path}: {key} = {value!r}, but the harness's is {expected!r} (not an option)"
        )
    return value


def apply_preset(args: argparse.Namespace, explicit: set[str]) -> dict[str, Any] | None:
    """Set the options of args.benchmark's preset that were not given explicitly; what the run
    records of it (None without --benchmark): its name and file, every value the run uses
    (destination -> value), which of them the command line gave, and the fixed values."""
    name = getattr(args, "benchmark", None)
    if not name:
        return None
    preset = load_preset(name)
    given = sorted(dest for dest in preset.options if dest in explicit)
    for dest, value in preset.options.items():
        if dest not in explicit:
            setattr(args, dest, value)
    values = {dest: _plain(getattr(args, dest)) for dest in preset.options}
    return {
        "name": preset.name,
        "file": str(preset.path),
        "values": values,
        "from_command_line": given,
        "fixed": dict(preset.fixed),
    }


def _plain(value: Any) -> Any:
    return str(value) if isinstance(value, Path) else value
