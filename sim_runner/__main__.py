"""``python -m sim_runner``: ObjectGoal evaluation of the server, as a robot would use it.

    python -m sim_runner eval --quick                       # the README's main job
    python -m sim_runner eval --method vlv --method topological_exploration \\
        --split test --episodes 200 --workers 2 --out runs/test200
    python -m sim_runner episodes --split test --episodes 1075 --out episodes/test.json.gz
    python -m sim_runner eval --ray --workers 4 --episodes 200   # episodes as Ray tasks
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import importlib.util
import json
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from client import Client
from client.grid import OccupancyGrid
from sim_runner.agent import AgentConfig
from sim_runner.calibrate import calibrate
from sim_runner.commands import train_trunk
from sim_runner.controls import VALUE_CONTROLS, control_label, parse_label
from sim_runner.embedded import EmbeddedEnv
from sim_runner.episodes import generate_episodes, save_episodes
from sim_runner.launcher import spawn_server
from sim_runner.metrics import summarise
from sim_runner.nav_env import SPLIT_HELP, split_arg
from sim_runner.report import format_tables, merge_runs, read_records, write_run
from sim_runner.runner import LOCAL_RAY, Job, ray_session, run_episodes
from sim_runner.simulators import (
    SimulatorUnavailable,
    add_sim_options,
    env_factory,
    episodes_for,
)

METHODS = ("vlv", "detection_seeker", "topological_exploration", "strong_supervision")
#: The session method (lambda preset) a harness method asks the server for, where it is not the
#: method's own name: the strong-supervision baseline scores as vlv does (lambdas 1, 1, 1), with
#: its own model.
SERVER_METHOD = {"strong_supervision": "vlv"}
QUICK = {"episodes": 9, "workers": 2, "methods": list(METHODS[:3])}
RUNTIMES = ("auto", "torch", "onnx", "bf16", "int8")
RUNTIME_HELP = (
    "model runtime of a spawned server (auto: VLV_RUNTIME if set, else the server measures "
    "the runtimes at start-up and serves the fastest that agrees with fp32)"
)
SERVER_HELP = (
    "URL of a running server (default: spawn one); a server with API keys on takes the key from "
    "the VLV_API_KEY environment variable"
)
RAY_HELP = (
    "run the episodes as Ray tasks (the optional extra: pip install 'vlv-nav[ray]'). Alone (or "
    "'local'): a private local Ray with --workers CPUs (default: all cores); ADDRESS: an "
    "existing cluster, as ray.init takes it ('auto', 'ray://host:10001', 'host:6379'), at most "
    "--workers episodes at a time (default: all its CPUs). The workers must have this package "
    "installed and reach the server: a spawned server listens on 127.0.0.1, so for a cluster "
    "of other machines run one they can reach and pass --server URL"
)


def cmd_episodes(args: argparse.Namespace) -> int:
    if args.sim != "embedded":
        raise SimulatorUnavailable(
            "habitat episodes come from a habitat-lab ObjectNav dataset: pass its split file to "
            "eval or calibrate as --episodes-file"
        )
    env = env_factory(args)()
    episodes = generate_episodes(env, args.split, args.episodes, args.seed)
    meta = {"split": args.split, "seed": args.seed, "simulator": env.name}
    save_episodes(args.out, episodes, meta)
    print(f"wrote {len(episodes)} episodes to {args.out}")
    return 0


@contextlib.contextmanager
def server_url(
    args: argparse.Namespace,
    log_dir: Path,
    checkpoint: Path | None,
    server: str | None,
    untrained_input: int | None = None,
):
    """server (a URL), or a server spawned on a free loopback port for this run serving
    checkpoint (None: the default model; untrained_input: the untrained network at that input
    side), its log in log_dir, with the --runtime runtime and model threads that leave each
    worker a core."""
    if server:
        yield server
        return
    runtime = getattr(args, "runtime", "auto")
    if runtime == "auto":  # VLV_RUNTIME if set, else the server's own choice
        runtime = os.environ.get("VLV_RUNTIME") or "auto"
    env = {"VLV_LOG_LEVEL": "warning", "VLV_RUNTIME": runtime}
    if "VLV_TORCH_THREADS" not in os.environ:
        # Each worker keeps a core busy; the model's intra-op threads get the other cores (idle
        # threads spin: 2 workers on 2 cores took 19% less CPU with 1 thread than with 2).
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
        env["VLV_TORCH_THREADS"] = str(max(1, (cores or 1) - (getattr(args, "workers", 0) or 1)))
    if checkpoint:
        env["VLV_CHECKPOINT"] = str(checkpoint)
    if untrained_input is not None:
        env.update(VLV_UNTRAINED="1", VLV_UNTRAINED_INPUT_SIZE=str(untrained_input))
    with spawn_server(log_dir, env) as server:
        threads = env.get("VLV_TORCH_THREADS") or os.environ["VLV_TORCH_THREADS"]
        print(
            f"server: {server.url} (spawned, runtime {runtime}, {threads} model threads, "
            f"log {server.log_path})",
            file=sys.stderr,
        )
        yield server.url


def prepare_run(args: argparse.Namespace, kind: str, default_count: int):
    """The run folder, the env factory, an env, and the episodes (saved in the folder, so an
    embedded run can be repeated; a habitat run is repeated from its dataset file)."""
    factory, episodes, meta = episodes_for(args, default_count)
    out = args.out or Path("runs") / time.strftime(f"{kind}-%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    save_episodes(out / "episodes.json.gz", episodes, meta)
    args.env_factory = factory
    return out, factory(), episodes, meta


def run_methods(
    args: argparse.Namespace,
    out: Path,
    episodes: list,
    methods: list[str],
    stop: str,
    workers: int,
    stop_distances: dict | None = None,
    on_ray: bool = False,
) -> tuple[list, object]:
    """Every method on every episode: (records, the main server's ModelInfo).

    on_ray: the episodes run as tasks on the connected Ray cluster, `workers` at a time.

    The methods that score with the main model share one server; strong_supervision scores
    with its own model, so it gets a second server (--strong-checkpoint or --strong-server).
    """
    records = []
    model = None
    for group in _server_groups(methods):
        strong = group == ["strong_supervision"]
        if strong and not (args.strong_checkpoint or args.strong_server):
            raise SystemExit(
                "strong_supervision needs --strong-checkpoint PATH (make one with `python -m "
                "sim_runner train --supervision strong`) or --strong-server URL"
            )
        checkpoint = args.strong_checkpoint if strong else args.checkpoint
        server = args.strong_server if strong else args.server
        with server_url(args, out, checkpoint, server) as url, contextlib.ExitStack() as extra:
            with Client(url) as c:
                info = c.model()
            model = model if strong and model is not None else info
            print(
                f"model: {info.checkpoint} (trained={info.trained}, input {info.input_size}); "
                f"{len(episodes)} episodes x {len(group)} methods, {workers} workers"
                + (" on Ray" if on_ray else ""),
                file=sys.stderr,
            )
            untrained_url = None
            for method in group:
                control = parse_label(method)
                if control == "untrained" and untrained_url is None:
                    untrained_url = extra.enter_context(
                        server_url(args, out, None, None, untrained_input=info.input_size[0])
                    )
                distances = (stop_distances or {}).get(method if control is None else "vlv", {})
                config = AgentConfig(
                    method=method,
                    preset=SERVER_METHOD.get(method, "vlv" if control else None),
                    stop=stop,
                    stop_distances_m=distances,
                    max_steps=getattr(args, "max_steps", None),
                    view_episode=episodes[0].episode_id if getattr(args, "view", False) else None,
                    value_control=control,
                    value_server=untrained_url if control == "untrained" else None,
                )
                job = Job(args.env_factory, url, config, args.seed)
                records += run_episodes(job, episodes, workers, desc=method, on_ray=on_ray)
    order = {e.episode_id: i for i, e in enumerate(episodes)}
    records.sort(key=lambda r: (methods.index(r.method), order[r.episode_id]))
    return records, model


def _server_groups(methods: list[str]) -> list[list[str]]:
    """The methods grouped by the model they score with, main model first."""
    main = [m for m in methods if m != "strong_supervision"]
    return [g for g in (main, [m for m in methods if m not in main]) if g]


def run_config(args, methods, stop, workers, model, env, meta, episodes, wall) -> dict:
    max_steps = getattr(args, "max_steps", None) or env.success.max_steps
    return {
        "methods": methods,
        "stop": stop,
        "split": meta.get("split"),
        "episodes": len(episodes),
        "seed": args.seed,
        "workers": workers,
        "ray": getattr(args, "ray", None),
        "checkpoint": model.checkpoint,
        "trained": model.trained,
        "runtime": model.runtime,
        "runtime_selection": model.runtime_selection,
        "strong_checkpoint": str(args.strong_checkpoint) if args.strong_checkpoint else None,
        "simulator": env.name,
        "camera": asdict(env.camera),
        "look_noise": getattr(env, "look_noise", None),
        "success": {**env.success.to_dict(), "max_steps": max_steps},
        "skipped_categories": meta.get("skipped_categories", {}),
        "wall_s": wall,
    }


def cmd_eval(args: argparse.Namespace) -> int:
    if args.quick:
        args.episodes = args.episodes or QUICK["episodes"]
        args.workers = args.workers or QUICK["workers"]
        args.method = args.method or QUICK["methods"]
    controls = list(dict.fromkeys(args.value_control or []))
    methods = (args.method or ([] if controls else ["vlv"])) + [control_label(c) for c in controls]
    out, env, episodes, meta = prepare_run(args, "eval", 50)
    stop_distances = json.loads(args.stop_distances.read_text()) if args.stop_distances else {}

    t0 = time.perf_counter()
    with _ray_or_not(args) as ray_cpus:
        workers = args.workers or ray_cpus or 1
        args.workers = workers  # a spawned server's model threads leave each worker a core
        records, model = run_methods(
            args, out, episodes, methods, args.stop, workers, stop_distances, on_ray=bool(ray_cpus)
        )
    wall = time.perf_counter() - t0
    config = run_config(args, methods, args.stop, workers, model, env, meta, episodes, wall)
    config["stop_distances"] = stop_distances
    config["value_controls"] = controls

    def top_down(scene_id: str):
        env.load(scene_id)
        return env.top_down_map()

    write_run(out, records, config, top_down=top_down)
    print(format_tables(summarise(records), config))
    print(f"\n{len(records)} episodes in {wall:.0f} s; run folder: {out}")
    return 0


@contextlib.contextmanager
def _ray_or_not(args: argparse.Namespace):
    """Without --ray: None. With it: connected to Ray for the run, yields its CPU count."""
    if not args.ray:
        yield None
        return
    local = args.ray == LOCAL_RAY
    if not local and not args.server:
        print(
            "ray: the spawned server listens on 127.0.0.1; workers on other machines cannot "
            "reach it (pass --server URL)",
            file=sys.stderr,
        )
    with ray_session(args.ray, args.workers if local else None) as cpus:
        where = f"local, {cpus} CPUs" if local else f"{args.ray}, {cpus} CPUs"
        print(f"ray: {where}", file=sys.stderr)
        yield max(cpus, 1)


def cmd_calibrate(args: argparse.Namespace) -> int:
    out, env, episodes, meta = prepare_run(args, "calibrate", 100)
    t0 = time.perf_counter()
    with _ray_or_not(args) as ray_cpus:
        workers = args.workers or ray_cpus or 1
        args.workers = workers
        # No stopping at all: the whole search is recorded and Policy Stop is replayed on it.
        records, model = run_methods(
            args, out, episodes, [args.method], "none", workers, on_ray=bool(ray_cpus)
        )
    wall = time.perf_counter() - t0
    write_run(
        out,
        records,
        run_config(args, [args.method], "none", workers, model, env, meta, episodes, wall),
    )
    table = calibrate(records, success_distance_m=env.success.distance_m)
    values = json.loads(args.write.read_text()) if args.write.exists() else {}
    values[args.method] = {c: v["d_c"] for c, v in table.items()}
    args.write.parent.mkdir(parents=True, exist_ok=True)
    args.write.write_text(json.dumps(values, indent=2) + "\n")
    (out / "calibration.json").write_text(json.dumps(table, indent=2) + "\n")
    print(f"{'category':<13} {'d_c m':>6} {'SPL':>6} {'success':>8} {'n':>4}")
    for c, v in table.items():
        print(f"{c:<13} {v['d_c']:>6.2f} {v['spl']:>6.3f} {v['success']:>8.3f} {v['n']:>4}")
    print(f"wrote {args.write} (use it with: eval --stop policy --stop-distances {args.write})")
    return 0


def cmd_paired(args: argparse.Namespace) -> int:
    """B minus A per episode, with house-clustered intervals (sim_runner.paired). A side given
    as RUN1,RUN2,... is the per-episode mean of those runs (one recipe, several seeds)."""
    from sim_runner.paired import (
        format_paired,
        paired_comparison_of_means,
        pick_method,
        write_paired,
    )

    if len(args.runs) != 2:
        print("error: --paired compares two run folders: RUN_A RUN_B", file=sys.stderr)
        return 2
    try:
        sides, labels = [], []
        for k, side in enumerate(args.runs):
            folders = [Path(part) for part in str(side).split(",") if part]
            if not folders:
                raise ValueError(f"{str(side)!r} names no run folder")
            runs, methods = [], []
            for run in folders:
                records = read_records(run)
                method = pick_method(records, args.methods[k] if args.methods else None, str(run))
                runs.append([r for r in records if r.method == method])
                methods.append(method)
            if len(set(methods)) > 1:
                raise ValueError(f"the runs of {side} hold different methods {methods}")
            sides.append(runs)
            labels.append("+".join(f.name for f in folders) + f":{methods[0]}")
        result = paired_comparison_of_means(*sides, resamples=args.resamples)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(format_paired(result, *labels))
    if args.out is not None:
        paths = write_paired(args.out, result, *labels)
        print(f"\nwrote {', '.join(p.name for p in paths)} to {args.out}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    """Merge the records of several run folders (e.g. one per method) into one report."""
    if args.paired:
        return cmd_paired(args)
    if args.out is None:
        print("error: report needs --out (a report folder)", file=sys.stderr)
        return 2
    try:
        records, configs = merge_runs(args.runs, args.only)
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    stops = {c.get("stop") for c in configs}
    splits = {c.get("split") for c in configs}
    config = {
        "runs": configs,
        "stop": stops.pop() if len(stops) == 1 else "mixed",
        "split": splits.pop() if len(splits) == 1 else "mixed",
        "methods": list(dict.fromkeys(r.method for r in records)),
    }
    top_down = None
    # Records read from a CSV have no path to draw.
    drawable = all(r.scene_id.startswith("embedded/") and r.path_xy for r in records)
    if records and drawable:
        env = EmbeddedEnv()

        def top_down(scene_id: str) -> OccupancyGrid:
            env.load(scene_id)
            return env.top_down_map()

    write_run(args.out, records, config, top_down=top_down)
    print(format_tables(summarise(records), config))
    print(f"\n{len(records)} records from {len(args.runs)} runs; report folder: {args.out}")
    return 0


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows every option's default, unless its help says it already or it has none."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        none = default is None or default is False or default is argparse.SUPPRESS
        if none or "default" in text.lower() or not action.option_strings:
            return text
        return super()._get_help_string(action) or text


def _server_options(q: argparse.ArgumentParser) -> None:
    """Which server the episodes go to, and the model a spawned one serves."""
    q.add_argument("--checkpoint", type=Path, help="Q-network checkpoint for a spawned server")
    q.add_argument(
        "--strong-checkpoint", type=Path, help="the strong-supervision baseline's checkpoint"
    )
    q.add_argument("--strong-server", help="URL of a server running the strong-supervision model")
    q.add_argument("--server", help=SERVER_HELP)
    q.add_argument("--ray", nargs="?", const=LOCAL_RAY, metavar="ADDRESS", help=RAY_HELP)
    q.add_argument("--runtime", choices=RUNTIMES, default="auto", help=RUNTIME_HELP)


def positive_int(text: str) -> int:
    """An argparse type: a whole number of at least 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _run_options(q: argparse.ArgumentParser, split: str, name: str, defaults: str) -> None:
    """Which episodes, in how many workers, into which run folder."""
    q.add_argument(
        "--split",
        type=split_arg,
        default=split,
        help=f"which houses' episodes (embedded): {SPLIT_HELP}",
    )
    q.add_argument("--episodes", type=positive_int, help=f"episodes to run (default {defaults})")
    q.add_argument("--episodes-file", type=Path, help="run the episodes of this file")
    q.add_argument("--workers", type=positive_int, help="worker processes (default 1)")
    q.add_argument("--out", type=Path, help=f"run folder (default runs/{name}-<time>)")


def _eval_parser(sub: Any) -> None:
    """The ``eval`` command's options."""
    e = sub.add_parser("eval", help="run episodes through the server, print SPL and success")
    add_sim_options(e)
    _server_options(e)
    e.add_argument("--method", action="append", choices=METHODS, help="repeatable; default vlv")
    e.add_argument(
        "--value-control",
        action="append",
        choices=VALUE_CONTROLS,
        help="repeatable: also run vlv with the agent scoring panoramas itself (/v1/value) "
        "and sending these values; recorded as method vlv+CONTROL. right-head: the target's "
        "head (same decisions as images); wrong-category: another class's head; mean-head: "
        "the mean of the five heads; shuffled: the 12 values permuted; untrained: the "
        "untrained network (a second spawned server)",
    )
    _run_options(e, "test", "eval", "50; quick 9")
    e.add_argument(
        "--stop",
        choices=["oracle", "policy"],
        default="oracle",
        help="oracle: an episode succeeds when the agent comes near the object; policy: the "
        "agent must also stop there itself (Policy Stop)",
    )
    e.add_argument(
        "--stop-distances",
        type=Path,
        help="Policy Stop's stop distances per method and category, as calibrate writes them "
        "(default: the server's)",
    )
    e.add_argument(
        "--max-steps",
        type=positive_int,
        help="actions per episode, scan turns included, after which it fails (default: the "
        "simulator's, 500 as in habitat-lab's ObjectNav); a smaller budget makes a quick check",
    )
    e.add_argument(
        "--view",
        action="store_true",
        help="print the address of the first episode's live view (a page that draws the "
        "session as the agent runs it, then follows the next episodes); with API keys on, add "
        "#key=<key> to it or type the key in the page",
    )
    e.add_argument("--quick", action="store_true", help="3 methods x 9 test episodes, 2 workers")
    e.set_defaults(func=cmd_eval)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m sim_runner",
        description=__doc__.splitlines()[0],
        formatter_class=HelpFormatter,
    )
    sub = p.add_subparsers(
        dest="command",
        required=True,
        parser_class=functools.partial(argparse.ArgumentParser, formatter_class=HelpFormatter),
    )

    _eval_parser(sub)

    c = sub.add_parser(
        "calibrate",
        help="tune Policy Stop's stop distance per category (how close a detection must be)",
    )
    add_sim_options(c)
    _server_options(c)
    _run_options(c, "train", "calibrate", "100, as the paper")
    c.add_argument("--method", choices=METHODS, default="vlv", help="the method to tune for")
    c.add_argument(
        "--write",
        type=Path,
        default=Path("stop_distances.json"),
        help="JSON of stop distances per method and category, merged into the file",
    )
    c.set_defaults(func=cmd_calibrate)

    g = sub.add_parser("episodes", help="generate an episode file")
    add_sim_options(g)
    g.add_argument("--split", type=split_arg, default="test", help=f"which houses: {SPLIT_HELP}")
    g.add_argument("--episodes", type=positive_int, default=1075, help="how many episodes")
    g.add_argument("--out", type=Path, required=True, help="episode file to write (.json.gz)")
    g.set_defaults(func=cmd_episodes)

    r = sub.add_parser(
        "report",
        help="merge the records of run folders into one report (the trajectory maps of "
        "embedded runs are redrawn; a Habitat run's need the simulator: eval draws them)",
    )
    r.add_argument("runs", type=Path, nargs="+", help="run folders (eval --out)")
    r.add_argument("--out", type=Path, help="report folder (required without --paired)")
    r.add_argument(
        "--paired",
        action="store_true",
        help="compare two runs on the episodes both ran: per-episode SPL and success "
        "differences (the second run minus the first) with 95%% intervals that resample houses; "
        "a side given as RUN1,RUN2 is the per-episode mean of those runs (seeds of one recipe)",
    )
    r.add_argument(
        "--methods",
        nargs=2,
        metavar=("FIRST", "SECOND"),
        help="with --paired: the method of each run to compare (default: each run's only one)",
    )
    r.add_argument(
        "--resamples", type=positive_int, default=5000, help="with --paired: bootstrap resamples"
    )
    r.add_argument(
        "--only",
        action="append",
        metavar="METHOD",
        help="without --paired: keep only this method's records (repeatable; default all)",
    )
    r.set_defaults(func=cmd_report)

    add_learning_commands(sub)
    t = sub.add_parser(train_trunk.NAME, help=train_trunk.HELP)
    train_trunk.add_arguments(t)
    t.set_defaults(func=train_trunk.run)
    return p


#: The value-learning pipeline's commands and their modules; each module adds its own.
LEARNING_COMMANDS = {
    "tours": "tours_cli",
    "train": "train",
    "value-map": "value_map",
    "branching": "branching",
    "probe": "probe",
    "videos": "videos_cli",
    "runtime-panoramas": "runtime_panoramas",
}


def add_learning_commands(sub: argparse._SubParsersAction) -> None:
    """Add the learning commands. Imported here, not at the top: spawned eval workers
    re-import this module, and the harness also runs where torch is not installed (a
    habitat-sim environment, say), where the commands that need it say so."""
    for command, name in LEARNING_COMMANDS.items():
        try:
            module = importlib.import_module(f"sim_runner.learning.{name}")
        except ImportError as exc:  # torch absent, or a Python the model code does not run on
            why = f"{type(exc).__name__}: {exc}"
            stub = sub.add_parser(command, help="(unavailable in this Python: needs torch)")
            stub.set_defaults(func=lambda _args, c=command, w=why: _unavailable(c, w))
            continue
        module.add_parser(sub)


def _unavailable(command: str, why: str) -> int:
    print(
        f"error: '{command}' needs the full project (torch, on Python 3.10 or later), which "
        f"this Python cannot import ({why}); run it where `pip install -e .` was done",
        file=sys.stderr,
    )
    return 2


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except SimulatorUnavailable as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
