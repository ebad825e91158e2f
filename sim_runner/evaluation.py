"""ObjectGoal evaluation of the server, as a robot would use it: the episodes of a run, every
method on every episode against a running or spawned server, the run folder, and Policy Stop's
calibration. ``python -m sim_runner eval`` and ``calibrate`` (sim_runner.commands) build the
EvalOptions; nothing here reads a command line.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import shutil
import sys
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import httpx
from tqdm import tqdm

from client import Client
from service.inference.runtimes.names import AUTO
from sim_runner.agent import AgentConfig
from sim_runner.calibrate import calibrate
from sim_runner.detector import GroundTruthDetector, ModuleDetector, detector_label
from sim_runner.embedded.world_controls import base_method, world_label
from sim_runner.episodes import Episode, save_episodes
from sim_runner.habitat_floors import other_floor_episodes
from sim_runner.launcher import spawn_server
from sim_runner.metrics import EpisodeRecord
from sim_runner.nav_env import NavEnv
from sim_runner.protocol_metrics import protocol_summary
from sim_runner.report import SUMMARY_JSON, format_tables, scene_top_down, write_run
from sim_runner.report_terminal import closing_lines
from sim_runner.runner import LOCAL_RAY, Job, ray_session, run_episodes
from sim_runner.simulators import (
    EnvFactory,
    SimOptions,
    SimulatorUnavailable,
    check_habitat,
    episodes_for,
)
from sim_runner.value_controls import parse_label

METHODS = ("vlv", "detection_seeker", "topological_exploration", "strong_supervision")
#: The session method (lambda preset) a harness method asks the server for, where it is not the
#: method's own name: the strong-supervision baseline scores as vlv does (lambdas 1, 1, 1), with
#: its own model.
SERVER_METHOD = {"strong_supervision": "vlv"}


@dataclass(frozen=True)
class EvalOptions:
    """One evaluation (or calibration) run.

    sim: the simulator and the episodes (count, file, split); seed: which episodes are drawn,
    and the agent's per-episode seeds; methods: the records' method labels in order (a value
    control's as ``vlv+CONTROL``; under a world control, sim.world_control, each record's
    label gains ``@CONTROL``); stop: oracle, policy or none (calibration: the whole search
    is recorded); workers: episodes at a time (None: 1, or on Ray its CPUs); ray: None, "local"
    or a Ray address; out: the run folder (None: runs/<kind>-<time>); max_steps: the actions
    per episode (None: the simulator's); view: print the first episode's live-view address;
    stop_distances: a JSON file of Policy Stop's distances per method and category;
    value_controls: the controls run, as the run's configuration records them; detector: a
    ``module:function`` detector (None: the ground-truth one); skip_unknown_categories: leave
    the episodes of categories the model does not know out of habitat-lab's metrics (else they
    count as failures); benchmark: what the run records of its --benchmark preset, or None.

    The server: server, a running one's URL (None: spawn one serving checkpoint, None the
    default model, with the model runtime `runtime`); strong_server / strong_checkpoint the
    same for the strong-supervision baseline's model.
    """

    sim: SimOptions
    methods: tuple[str, ...] = ("vlv",)
    stop: str = "oracle"
    seed: int = 0
    workers: int | None = None
    ray: str | None = None
    out: Path | None = None
    max_steps: int | None = None
    view: bool = False
    stop_distances: Path | None = None
    value_controls: tuple[str, ...] = ()
    detector: str | None = None
    skip_unknown_categories: bool = False
    benchmark: dict[str, Any] | None = None
    server: str | None = None
    checkpoint: Path | None = None
    strong_server: str | None = None
    strong_checkpoint: Path | None = None
    runtime: str = AUTO


@dataclass
class PreparedRun:
    """A run's folder, its environment (factory and one built here) and its episodes."""

    out: Path
    factory: EnvFactory
    env: NavEnv
    episodes: list[Episode]
    meta: dict[str, Any] = field(default_factory=dict)


@dataclass
class MethodRuns:
    """What run_methods gives: the records (method, then episode order), the main server's
    ModelInfo, and each method's wall time in seconds under its records' label."""

    records: list[EpisodeRecord]
    model: Any
    wall_s: dict[str, float]


@contextlib.contextmanager
def server_url(
    options: EvalOptions,
    log_dir: Path,
    checkpoint: Path | None,
    server: str | None,
    workers: int,
    untrained_input: int | None = None,
) -> Iterator[str]:
    """server (a URL), or a server spawned on a free loopback port for this run serving
    checkpoint (None: the default model; untrained_input: the untrained network at that input
    side), its log in log_dir, with the options' runtime and model threads that leave each of
    the `workers` a core."""
    if server:
        yield server
        return
    env = {"VLV_LOG_LEVEL": "warning"}
    if options.runtime != AUTO:  # auto: the server's own setting (VLV_RUNTIME if set, else auto)
        env["VLV_RUNTIME"] = options.runtime
    if "VLV_TORCH_THREADS" not in os.environ:
        # Each worker keeps a core busy; the model's intra-op threads get the other cores (idle
        # threads spin: 2 workers on 2 cores took 19% less CPU with 1 thread than with 2).
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
        env["VLV_TORCH_THREADS"] = str(max(1, (cores or 1) - (workers or 1)))
    if checkpoint:
        env["VLV_CHECKPOINT"] = str(checkpoint)
    if untrained_input is not None:
        env.update(VLV_UNTRAINED="1", VLV_UNTRAINED_INPUT_SIZE=str(untrained_input))
    with spawn_server(log_dir, env) as spawned:
        threads = env.get("VLV_TORCH_THREADS") or os.environ["VLV_TORCH_THREADS"]
        with Client(spawned.url) as c:  # the runtime it serves, as the server chose it
            served = c.model()
        how = " (auto)" if served.runtime_selection else ""
        tqdm.write(  # above the run's progress bar, where one is drawn
            f"server: {spawned.url} (spawned, runtime {served.runtime}{how}, {threads} model "
            f"threads, log {spawned.log_path})",
            file=sys.stderr,
        )
        yield spawned.url


def require_reachable(url: str, timeout_s: float = 10.0) -> None:
    """SystemExit with one line when nothing answers at url (before a run folder is made)."""
    try:
        httpx.get(f"{url.rstrip('/')}/readyz", timeout=timeout_s)
    except httpx.TransportError as e:
        raise SystemExit(f"error: the server at {url} cannot be reached: {e}") from None


def require_servers(options: EvalOptions) -> None:
    """require_reachable for each server the options name by URL."""
    for url in (options.server, options.strong_server):
        if url:
            require_reachable(url)


def prepare_run(
    options: EvalOptions, kind: str, default_count: int, out: Path | None = None
) -> PreparedRun:
    """The run folder (out, else run_folder's), the env factory, an env, and the episodes (saved
    in the folder, so an embedded run can be repeated; a habitat run is repeated from its
    dataset file). A server given by URL that nothing answers at ends the command first, in
    one line."""
    require_servers(options)
    factory, episodes, meta = episodes_for(options.sim, options.seed, default_count)
    out = out or run_folder(options, kind)
    out.mkdir(parents=True, exist_ok=True)
    save_episodes(out / "episodes.json.gz", episodes, meta)
    return PreparedRun(out, factory, factory(), episodes, meta)


def run_folder(options: EvalOptions, kind: str) -> Path:
    """The run's folder: --out, else runs/<kind>-<time>."""
    return options.out or Path("runs") / time.strftime(f"{kind}-%Y%m%d-%H%M%S")


@contextlib.contextmanager
def prepared_run(
    options: EvalOptions, kind: str, default_count: int, workers: int
) -> Iterator[tuple[EvalOptions, PreparedRun]]:
    """prepare_run's run, and the options to run it with. Habitat: the main server (--server's,
    or one spawned here for the whole run, which the options then name) is asked for its
    model's classes (GET /v1/model) first, and the dataset's categories are mapped onto them
    (sim_runner.objectnav.category_mapping): a six-class HM3D model runs every HM3D category
    with its own head, the five-class model sofa as couch. A run that fails before its first
    episode leaves no folder it made."""
    if options.sim.sim != "habitat":
        yield options, prepare_run(options, kind, default_count)
        return
    check_habitat(options.sim)
    require_servers(options)
    out = run_folder(options, kind)
    fresh, run = not out.exists(), None
    try:
        with server_url(options, out, options.checkpoint, options.server, workers) as url:
            with Client(url) as c:
                classes = tuple(c.model().classes)
            options = dataclasses.replace(
                options, server=url, sim=dataclasses.replace(options.sim, classes=classes)
            )
            run = prepare_run(options, kind, default_count, out)
            yield options, run
    except SimulatorUnavailable:
        if run is None and fresh:
            shutil.rmtree(out, ignore_errors=True)
        raise


def run_methods(
    options: EvalOptions,
    run: PreparedRun,
    workers: int,
    stop_distances: dict | None = None,
    on_ray: bool = False,
) -> MethodRuns:
    """Every method on every episode, under one progress bar for the whole run.

    on_ray: the episodes run as tasks on the connected Ray cluster, `workers` at a time.

    The methods that score with the main model share one server; strong_supervision scores
    with its own model, so it gets a second server (--strong-checkpoint or --strong-server).
    """
    methods = list(options.methods)
    runs = MethodRuns([], None, {})
    with tqdm(total=len(run.episodes) * len(methods), unit="ep") as bar:
        for group in _server_groups(methods):
            _run_group(options, run, group, workers, stop_distances or {}, on_ray, bar, runs)
    order = {e.episode_id: i for i, e in enumerate(run.episodes)}
    runs.records.sort(key=lambda r: (methods.index(base_method(r.method)), order[r.episode_id]))
    return runs


def _run_group(
    options: EvalOptions,
    run: PreparedRun,
    group: list[str],
    workers: int,
    stop_distances: dict,
    on_ray: bool,
    bar: tqdm,
    runs: MethodRuns,
) -> None:
    """The methods of one server (_server_groups) on every episode, added to runs."""
    world = options.sim.world_control
    strong = group == ["strong_supervision"]
    if strong and not (options.strong_checkpoint or options.strong_server):
        raise SystemExit(
            "strong_supervision needs --strong-checkpoint PATH (make one with `python -m "
            "sim_runner train --supervision strong`) or --strong-server URL"
        )
    checkpoint = options.strong_checkpoint if strong else options.checkpoint
    server = options.strong_server if strong else options.server
    main = server_url(options, run.out, checkpoint, server, workers)
    with main as url, contextlib.ExitStack() as extra:  # one line: the harness runs on 3.9
        with Client(url) as c:
            info = c.model()
        runs.model = runs.model if strong and runs.model is not None else info
        episodes = known_episodes(options, run, info.classes)
        tqdm.write(
            f"model: {info.checkpoint} (trained={info.trained}, input {info.input_size}); "
            f"{len(run.episodes)} episodes x {len(group)} methods, {workers} workers"
            + (" on Ray" if on_ray else ""),
            file=sys.stderr,
        )
        untrained_url = None
        for method in group:
            control = parse_label(method)
            if control == "untrained" and untrained_url is None:
                untrained = server_url(
                    options, run.out, None, None, workers, untrained_input=info.input_size[0]
                )
                untrained_url = extra.enter_context(untrained)
            config = AgentConfig(
                method=world_label(method, world),
                preset=SERVER_METHOD.get(method, "vlv" if control else world and method),
                stop=options.stop,
                stop_distances_m=stop_distances.get(method if control is None else "vlv", {}),
                max_steps=options.max_steps,
                view_episode=episodes[0].episode_id if options.view and episodes else None,
                detector=agent_detector(options, getattr(run.env, "categories", None)),
                value_control=control,
                value_server=untrained_url if control == "untrained" else None,
            )
            job = Job(run.factory, url, config, options.seed)
            t0 = time.perf_counter()
            runs.records += run_episodes(
                job, episodes, workers, desc=config.method, on_ray=on_ray, bar=bar
            )
            runs.wall_s[config.method] = time.perf_counter() - t0


def agent_detector(
    options: EvalOptions, classes: tuple[str, ...] | None = None
) -> GroundTruthDetector | ModuleDetector:
    """The agents' detector: --detector's module:function, else the ground-truth one reading
    the semantic images of classes (the env's; None: the five)."""
    if options.detector:
        return ModuleDetector(options.detector)
    return GroundTruthDetector(classes=classes) if classes else GroundTruthDetector()


def known_episodes(options: EvalOptions, run: PreparedRun, classes: Any) -> list[Episode]:
    """The episodes a Habitat run gives the agent: those of the categories the model knows
    (GET /v1/model's classes); the others join run.meta's "unknown_episodes", scored by
    habitat-lab's metrics as failures. An embedded run's episodes, all of them."""
    if options.sim.sim != "habitat":
        return run.episodes
    known = set(classes)
    unknown = run.meta.setdefault("unknown_episodes", [])
    listed = {u["episode_id"] for u in unknown}
    for e in run.episodes:
        if e.category not in known and e.episode_id not in listed:
            unknown.append(
                {"episode_id": e.episode_id, "category": e.category, "distance_m": e.shortest_m}
            )
    return [e for e in run.episodes if e.category in known]


def _server_groups(methods: list[str]) -> list[list[str]]:
    """The methods grouped by the model they score with, main model first."""
    main = [m for m in methods if m != "strong_supervision"]
    return [g for g in (main, [m for m in methods if m not in main]) if g]


def run_config(
    options: EvalOptions, run: PreparedRun, workers: int, model: Any, wall: float
) -> dict[str, Any]:
    """The run's configuration, as its folder records it (summary.json); a Habitat run's
    "classes", its episodes' (the model's), are the columns of its tables by class."""
    env = run.env
    max_steps = options.max_steps or env.success.max_steps
    strong = options.strong_checkpoint
    classes = {"classes": list(env.categories)} if env.name == "habitat" else {}
    return {
        "methods": [world_label(m, options.sim.world_control) for m in options.methods],
        "world_control": options.sim.world_control,
        "stop": options.stop,
        "split": run.meta.get("split"),
        "episodes": len(run.episodes),
        "seed": options.seed,
        "workers": workers,
        "ray": options.ray,
        "checkpoint": model.checkpoint,
        "trained": model.trained,
        "runtime": model.runtime,
        "runtime_selection": model.runtime_selection,
        "strong_checkpoint": str(strong) if strong else None,
        "simulator": env.name,
        "camera": asdict(env.camera),
        "look_noise": getattr(env, "look_noise", None),
        "world": getattr(env, "world", None),
        "success": {**env.success.to_dict(), "max_steps": max_steps},
        "skipped_categories": run.meta.get("skipped_categories", {}),
        "depth_range_m": _range(getattr(env, "depth_range_m", None)),
        "detector": detector_label(agent_detector(options)),
        "benchmark": options.benchmark,
        **classes,
        "wall_s": wall,
    }


def _range(depth_range_m: tuple[float, float] | None) -> list[float | None] | None:
    """A depth range as JSON holds it: no upper bound (inf) is None."""
    if depth_range_m is None:
        return None
    return [v if math.isfinite(v) else None for v in depth_range_m]


@contextlib.contextmanager
def ray_or_not(options: EvalOptions) -> Iterator[int | None]:
    """Without ray: None. With it: connected to Ray for the run, yields its CPU count."""
    if not options.ray:
        yield None
        return
    local = options.ray == LOCAL_RAY
    if not local and not options.server:
        print(
            "ray: the spawned server listens on 127.0.0.1; workers on other machines cannot "
            "reach it (pass --server URL)",
            file=sys.stderr,
        )
    with ray_session(options.ray, options.workers if local else None) as cpus:
        where = f"local, {cpus} CPUs" if local else f"{options.ray}, {cpus} CPUs"
        print(f"ray: {where}", file=sys.stderr)
        yield max(cpus, 1)


def evaluate(options: EvalOptions) -> int:
    """Run the episodes, write the run folder, print the tables; the exit status."""
    stop_distances = (
        json.loads(options.stop_distances.read_text()) if options.stop_distances else {}
    )
    with ray_or_not(options) as ray_cpus:
        # A spawned server's model threads leave each worker a core.
        workers = options.workers or ray_cpus or 1
        with prepared_run(options, "eval", 50, workers) as (options, run):
            t0 = time.perf_counter()
            runs = run_methods(options, run, workers, stop_distances, on_ray=bool(ray_cpus))
            wall = time.perf_counter() - t0
    config = run_config(options, run, workers, runs.model, wall)
    config["stop_distances"] = stop_distances
    config["value_controls"] = list(options.value_controls)
    config["method_wall_s"] = runs.wall_s
    habitat_protocol(options, run, runs.records, config)
    files = write_run(run.out, runs.records, config, top_down=scene_top_down(run.env))
    # What the folder records, read back: the terminal says what summary.json says.
    summary = json.loads(files[SUMMARY_JSON].read_text("utf-8"))
    print(format_tables(summary))  # a Habitat run's habitat-lab section after the tables
    print("\n".join(closing_lines(summary, run.out, files)))
    return 0


def habitat_protocol(
    options: EvalOptions, run: PreparedRun, records: list[EpisodeRecord], config: dict[str, Any]
) -> None:
    """For a Habitat run: habitat-lab's metrics and the episodes not run, added to config
    (where the tables find them); nothing for another simulator."""
    if run.env.name != "habitat":
        return
    unknown = run.meta.get("unknown_episodes", [])
    config["unknown_episodes"] = unknown
    ran = {(r.scene_id, r.episode_id) for r in records}
    episodes = [e for e in run.episodes if (e.scene_id, e.episode_id) in ran]
    config["other_floor_episodes"] = other_floor = other_floor_episodes(run.env, episodes)
    config["habitat_metrics"] = protocol_summary(
        records, unknown, skip_unknown=options.skip_unknown_categories, other_floor=other_floor
    )


def calibrate_stop(options: EvalOptions, write: Path) -> int:
    """Policy Stop's stop distance per category for options.methods[0], from episodes run
    without stopping (the whole search recorded, Policy Stop replayed on it); merged into the
    JSON file `write`, the table beside the run's records. The exit status."""
    (method,) = options.methods
    with ray_or_not(options) as ray_cpus:
        workers = options.workers or ray_cpus or 1
        with prepared_run(options, "calibrate", 100, workers) as (options, run):
            t0 = time.perf_counter()
            runs = run_methods(options, run, workers, on_ray=bool(ray_cpus))
            wall = time.perf_counter() - t0
    write_run(run.out, runs.records, run_config(options, run, workers, runs.model, wall))
    table = calibrate(runs.records, success_distance_m=run.env.success.distance_m)
    values = json.loads(write.read_text()) if write.exists() else {}
    values[method] = {c: v["d_c"] for c, v in table.items()}
    write.parent.mkdir(parents=True, exist_ok=True)
    write.write_text(json.dumps(values, indent=2) + "\n")
    (run.out / "calibration.json").write_text(json.dumps(table, indent=2) + "\n")
    print(f"{'category':<13} {'d_c m':>6} {'SPL':>6} {'success':>8} {'n':>4}")
    for c, v in table.items():
        print(f"{c:<13} {v['d_c']:>6.2f} {v['spl']:>6.3f} {v['success']:>8.3f} {v['n']:>4}")
    print(f"wrote {write} (use it with: eval --stop policy --stop-distances {write})")
    return 0
