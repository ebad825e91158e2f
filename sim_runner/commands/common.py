"""Options several commands share: the simulator and its camera (SimOptions from them), the
camera, look noise or scenes of a command without the episodes, the server a run talks to,
which episodes in how many workers, whole numbers; and EvalOptions from them (eval and
calibrate). An option that applies to one simulator, or to the server, goes in that group of
the command's --help (option_group); the others are the command's common options."""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
from pathlib import Path
from typing import Any

from service.inference.runtimes.names import AUTO, RUNTIME_CHOICES
from sim_runner.embedded.looks import DEFAULT_WORLD, WORLDS
from sim_runner.evaluation import EvalOptions
from sim_runner.nav_env import SPLIT_HELP, split_arg
from sim_runner.options import options_from
from sim_runner.protocol import BENCHMARKS, PresetError, apply_preset
from sim_runner.runner import LOCAL_RAY, RAY_INSTALL
from sim_runner.simulators import SIMULATORS, SimOptions

RUNTIME_HELP = (
    "model runtime of a spawned server (auto: VLV_RUNTIME if set, else the server measures "
    "the runtimes at start-up and serves the fastest that decides as fp32)"
)
SERVER_HELP = (
    "URL of a running server (default: spawn one); a server with API keys on takes the key from "
    "the VLV_API_KEY environment variable"
)
#: The option groups of a command's --help, by key (option_group).
GROUPS = {
    "server": "the server",
    "embedded": "embedded simulator (--sim embedded, the default)",
    "habitat": "Habitat (--sim habitat)",
    "learning": "learning (the networks and their training)",
    "ablations": "ablations (the truth instead of what the pipeline infers)",
}
RAY_HELP = (
    f"run the episodes as Ray tasks (needs Ray: {RAY_INSTALL}). Alone (or "
    "'local'): a private local Ray with --workers CPUs (default: all cores); ADDRESS: an "
    "existing cluster, as ray.init takes it ('auto', 'ray://host:10001', 'host:6379'), at most "
    "--workers episodes at a time (default: all its CPUs). The workers must have this package "
    "installed and reach the server: a spawned server listens on 127.0.0.1, so for a cluster "
    "of other machines run one they can reach and pass --server URL"
)


def option_group(parser: argparse.ArgumentParser, key: str) -> argparse._ArgumentGroup:
    """The parser's group of that GROUPS key, made on first use (so several helpers add to
    one group, which --help lists where it was first made)."""
    title = GROUPS[key]
    for group in parser._action_groups:
        if group.title == title:
            return group
    return parser.add_argument_group(title)


def add_sim_options(parser: argparse.ArgumentParser) -> None:
    """--sim, --scene-dataset, --scenes-dir, --scenes, --category-table, the camera, --seed,
    and Habitat's sensor and task options (add_habitat_sensor_options)."""
    add_scene_options(parser)
    parser.add_argument("--resolution", type=int, default=128, help="camera image side (px)")
    parser.add_argument("--hfov", type=float, default=90.0, help="camera HFOV (degrees)")
    parser.add_argument("--seed", type=int, default=0, help="which episodes are drawn")
    parser.add_argument(
        "--sensor-height", type=float, default=0.88, help="camera height above the floor (m)"
    )
    add_habitat_sensor_options(parser)


def add_habitat_sensor_options(parser: argparse.ArgumentParser) -> None:
    """--image-width, --image-height, --min-depth, --max-depth, --success-distance (Habitat)."""
    habitat = option_group(parser, "habitat")
    for side in ("width", "height"):
        habitat.add_argument(
            f"--image-{side}",
            type=positive_int,
            help=f"camera image {side} (px; default --resolution): a camera need not be square",
        )
    habitat.add_argument(
        "--min-depth",
        type=float,
        help="depth sensor's range (m): nearer readings read this (default: no range)",
    )
    habitat.add_argument(
        "--max-depth", type=float, help="depth sensor's range (m): farther readings read no return"
    )
    habitat.add_argument(
        "--success-distance",
        type=float,
        help="success within this geodesic distance (m) of a goal's view points (default 0.1)",
    )


def add_benchmark_options(parser: argparse.ArgumentParser, *, unknown: bool = True) -> None:
    """--benchmark, --detector and (unless unknown is False) --skip-unknown-categories. The
    command calls track_explicit once its options are all added: a preset yields to those the
    command line gives."""
    parser.add_argument(
        "--benchmark",
        choices=BENCHMARKS,
        help="set habitat-lab's ObjectNav protocol (sim_runner/presets/NAME.toml: the camera, "
        "depth range, step budget, success distance, Policy Stop, every episode of the split); "
        "options given here win over it",
    )
    parser.add_argument(
        "--detector",
        metavar="MODULE:FUNCTION",
        help="a detector run on each frame instead of the ground-truth one (default), as "
        "videos ingest --detector takes it: RGB frames in, COCO-style detections out",
    )
    if unknown:
        parser.add_argument(
            "--skip-unknown-categories",
            action="store_true",
            help="leave the episodes of categories the model does not know out of habitat-lab's "
            "metrics (default: they count as failures)",
        )


#: Where a parsed Namespace keeps the destinations its command line set (track_explicit).
_EXPLICIT = "_explicit_options"


def track_explicit(parser: argparse.ArgumentParser) -> None:
    """Make each of the parser's options note, when the command line gives it, its destination
    in the Namespace (read back with explicit_options)."""
    for action in parser._actions:
        if action.option_strings and not isinstance(action, argparse._HelpAction):
            action.__class__ = _noting(type(action))


@functools.cache
def _noting(cls: type) -> type:
    def __call__(
        self: argparse.Action,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: Any,
        option_string: str | None = None,
    ) -> None:
        setattr(namespace, _EXPLICIT, {*getattr(namespace, _EXPLICIT, ()), self.dest})
        cls.__call__(self, parser, namespace, values, option_string)

    return type(cls.__name__, (cls,), {"__call__": __call__})


def explicit_options(args: argparse.Namespace) -> set[str]:
    """The destinations of the options the command line gave (track_explicit)."""
    return set(getattr(args, _EXPLICIT, ()))


def benchmark_preset(args: argparse.Namespace) -> dict[str, Any] | None:
    """Apply --benchmark's preset to args (protocol.apply_preset); what the run records of it,
    or None. A preset that cannot be read ends the command with one line."""
    try:
        return apply_preset(args, explicit_options(args))
    except PresetError as exc:
        raise SystemExit(f"error: {exc}") from None


def add_scene_options(parser: argparse.ArgumentParser) -> None:
    """--sim, --scene-dataset, --scenes-dir, --scenes, --look-noise, --world and
    --category-table."""
    parser.add_argument("--sim", choices=SIMULATORS, default="embedded", help="the simulator")
    embedded, habitat = option_group(parser, "embedded"), option_group(parser, "habitat")
    habitat.add_argument("--scene-dataset", type=Path, help="the *.scene_dataset_config.json")
    habitat.add_argument(
        "--scenes-dir", type=Path, help="the folder the dataset's scene ids are under"
    )
    habitat.add_argument("--scenes", action="append", help="keep only these scenes (repeatable)")
    embedded.add_argument(
        "--look-noise",
        type=look_noise_arg,
        default=0.0,
        help="the probability that a room looks like a random room type (0: every room has "
        "its type's look; 1: looks say nothing, only furniture and layout do)",
    )
    embedded.add_argument(
        "--world",
        choices=WORLDS,
        default=DEFAULT_WORLD,
        help="the houses' looks (classic: each room type has its own walls and floor, "
        "each furniture kind its own colours; contents: walls, floors and furniture colours "
        "from pools shared by every type, so rooms are told by their furniture and furniture by "
        "its shape and texture; the same houses, furniture footprints and episodes; spare: the "
        "contents world's looks in other houses, where a room's type does not promise its "
        "target: some bedrooms are studies, some bathrooms have no toilet, some living rooms no "
        "couch)",
    )
    habitat.add_argument(
        "--category-table",
        type=Path,
        help="the scene dataset's category table (habitat-sim's "
        "hm3dsem_category_mappings.tsv or matterport_category_mappings.tsv), to know its raw "
        "object labels (default: exact names only)",
    )


def add_camera_options(parser: argparse.ArgumentParser, *, hfov: bool = True) -> None:
    """--resolution and, unless hfov is False, --hfov: the square camera of a command without
    add_sim_options (sim_options reads them; a command without --hfov keeps 90 degrees)."""
    parser.add_argument("--resolution", type=int, default=128, help="camera image side (px)")
    if hfov:
        parser.add_argument("--hfov", type=float, default=90.0, help="camera HFOV (degrees)")


def add_look_noise_option(parser: argparse.ArgumentParser) -> None:
    """--look-noise of a command that walks the embedded houses only (add_scene_options has its
    own, which says what it means beside habitat)."""
    parser.add_argument(
        "--look-noise",
        type=look_noise_arg,
        default=0.0,
        help="the probability that a room looks like a random room type",
    )


def add_walk_options(parser: argparse.ArgumentParser, episodes_file: str) -> None:
    """add_scene_options and --episodes-file, for a command that walks a simulator's scenes
    rather than running its episodes (tours, value-map): habitat takes the scenes of an
    ObjectNav split file; episodes_file says which of them the command walks."""
    add_scene_options(parser)
    habitat = option_group(parser, "habitat")
    habitat.add_argument(
        "--episodes-file",
        type=Path,
        help=f"a habitat-lab ObjectNav split file; {episodes_file}",
    )
    habitat.add_argument(
        "--classes",
        choices=["default", "dataset"],
        default="default",
        help="the classes the scenes' objects are of: default, the shipped model's five; "
        "dataset, the ObjectNav dataset's own (HM3D: chair, bed, plant, toilet, tv_monitor, "
        "sofa), for a model of those classes",
    )


def walk_sim_options(args: argparse.Namespace) -> SimOptions:
    """The SimOptions of a command add_walk_options made (--classes dataset: the dataset's
    own classes); SystemExit for --classes dataset without --sim habitat."""
    sim = sim_options(args, episodes_file=args.episodes_file, split=args.split)
    if args.classes != "dataset":
        return sim
    if sim.sim != "habitat":
        raise SystemExit("error: --classes dataset takes a habitat dataset's: --sim habitat")
    return dataclasses.replace(sim, own_categories=True)


def look_noise_arg(text: str) -> float:
    """argparse type of --look-noise: a probability."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"a probability in [0, 1], got {text!r}")
    return value


def sim_options(
    args: argparse.Namespace,
    *,
    episodes_file: Path | None = None,
    episodes: int | None = None,
    split: str | None = None,
    world_control: str | None = None,
) -> SimOptions:
    """The SimOptions of a command's parsed options: those add_scene_options added, the camera
    (--resolution, --hfov: add_sim_options, or the command's own), and the episodes the
    command names (its own options: not every command has them)."""
    return options_from(
        SimOptions,
        args,
        scenes=tuple(args.scenes) if args.scenes is not None else None,
        episodes_file=episodes_file,
        episodes=episodes,
        split=split,
        world_control=world_control,
        world=args.world,
        # --classes (tours, value-map) says where the scenes' classes come from, not which:
        # SimOptions.classes is a served model's list, which eval reads from the server.
        classes=None,
    )


def positive_int(text: str) -> int:
    """An argparse type: a whole number of at least 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def add_server_options(q: argparse.ArgumentParser) -> None:
    """Which server the episodes go to, and the model a spawned one serves (their group)."""
    server = option_group(q, "server")
    server.add_argument("--checkpoint", type=Path, help="Q-network checkpoint for a spawned server")
    server.add_argument(
        "--strong-checkpoint", type=Path, help="the strong-supervision baseline's checkpoint"
    )
    server.add_argument(
        "--strong-server", help="URL of a server running the strong-supervision model"
    )
    server.add_argument("--server", help=SERVER_HELP)
    server.add_argument("--ray", nargs="?", const=LOCAL_RAY, metavar="ADDRESS", help=RAY_HELP)
    server.add_argument("--runtime", choices=RUNTIME_CHOICES, default=AUTO, help=RUNTIME_HELP)


def add_run_options(q: argparse.ArgumentParser, split: str, name: str, defaults: str) -> None:
    """Which episodes (--split: an embedded option), in how many workers, into which run
    folder."""
    option_group(q, "embedded").add_argument(
        "--split",
        type=split_arg,
        default=split,
        help=f"which houses' episodes: {SPLIT_HELP}",
    )
    q.add_argument("--episodes", type=positive_int, help=f"episodes to run (default {defaults})")
    q.add_argument("--episodes-file", type=Path, help="run the episodes of this file")
    q.add_argument("--workers", type=positive_int, help="worker processes (default 1)")
    q.add_argument("--out", type=Path, help=f"run folder (default runs/{name}-<time>)")


def eval_options(
    args: argparse.Namespace,
    *,
    methods: list[str],
    stop: str,
    episodes: int | None,
    workers: int | None,
    max_steps: int | None = None,
    view: bool = False,
    stop_distances: Path | None = None,
    value_controls: tuple[str, ...] = (),
    world_control: str | None = None,
    benchmark: dict[str, Any] | None = None,
) -> EvalOptions:
    """The EvalOptions of eval's or calibrate's parsed options (add_sim_options,
    add_server_options, add_run_options): the seed, the server's options and --out under
    their names; the rest, which the two commands choose differently, as arguments."""
    sim = sim_options(
        args,
        episodes_file=args.episodes_file,
        episodes=episodes,
        split=args.split,
        world_control=world_control,
    )
    return options_from(
        EvalOptions,
        args,
        sim=sim,
        methods=tuple(methods),
        stop=stop,
        workers=workers,
        max_steps=max_steps,
        view=view,
        stop_distances=stop_distances,
        value_controls=value_controls,
        benchmark=benchmark,
    )
