"""``python -m sim_runner``: ObjectGoal evaluation of the server, as a robot would use it.

    python -m sim_runner eval --quick                       # the README's main job
    python -m sim_runner eval --method vlv --method topological_exploration \\
        --split test --episodes 200 --workers 2 --out runs/test200
    python -m sim_runner episodes --split test --episodes 1075 --out episodes/test.json.gz
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

from client import Client
from service.launcher import spawn_server
from sim_runner.agent import AgentConfig
from sim_runner.embedded import EmbeddedEnv
from sim_runner.env import CameraSpec
from sim_runner.episodes import generate_episodes, load_episodes, save_episodes
from sim_runner.metrics import summarise
from sim_runner.report import format_tables, write_run
from sim_runner.runner import Job, run_episodes

METHODS = ("vlv", "detection_seeker", "topological_exploration")
SPLITS = {"train": "train", "test": "test", "video": "video"}
QUICK = {"episodes": 9, "workers": 2, "methods": list(METHODS)}


def make_env(args: argparse.Namespace) -> functools.partial:
    camera = CameraSpec(width=args.resolution, height=args.resolution, hfov_deg=args.hfov)
    return functools.partial(EmbeddedEnv, camera=camera)


def cmd_episodes(args: argparse.Namespace) -> int:
    env = make_env(args)()
    episodes = generate_episodes(env, args.split, args.episodes, args.seed)
    meta = {"split": args.split, "seed": args.seed, "simulator": env.name}
    save_episodes(args.out, episodes, meta)
    print(f"wrote {len(episodes)} episodes to {args.out}")
    return 0


@contextlib.contextmanager
def server_url(args: argparse.Namespace):
    """The --server URL, or a server spawned on a free loopback port for this run."""
    if args.server:
        yield args.server
        return
    env = {"VLV_LOG_LEVEL": "warning"}
    if args.checkpoint:
        env["VLV_CHECKPOINT"] = str(args.checkpoint)
    with tempfile.TemporaryDirectory() as tmp, spawn_server(Path(tmp), env) as server:
        print(f"server: {server.url} (spawned, pid {server.process.pid})", file=sys.stderr)
        yield server.url


def cmd_eval(args: argparse.Namespace) -> int:
    if args.quick:
        args.episodes = args.episodes or QUICK["episodes"]
        args.workers = args.workers or QUICK["workers"]
        args.method = args.method or QUICK["methods"]
    methods = args.method or ["vlv"]
    workers = args.workers or 1
    out = args.out or Path("runs") / time.strftime("eval-%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    env = make_env(args)()

    if args.episodes_file:
        episodes, meta = load_episodes(args.episodes_file)
        episodes = episodes[: args.episodes] if args.episodes else episodes
    else:
        count = args.episodes or 50
        episodes = generate_episodes(env, args.split, count, args.seed)
        meta = {"split": args.split, "seed": args.seed, "simulator": env.name}
    save_episodes(out / "episodes.json.gz", episodes, meta)

    stop_distances = json.loads(args.stop_distances.read_text()) if args.stop_distances else {}
    records = []
    t0 = time.perf_counter()
    with server_url(args) as url:
        with Client(url) as c:
            model = c.model()
        print(
            f"model: {model.checkpoint} (trained={model.trained}, input {model.input_size}); "
            f"{len(episodes)} episodes x {len(methods)} methods, {workers} workers",
            file=sys.stderr,
        )
        for method in methods:
            config = AgentConfig(
                method=method, stop=args.stop, stop_distances_m=stop_distances.get(method, {})
            )
            job = Job(make_env(args), url, config, args.seed)
            records += run_episodes(job, episodes, workers, desc=method)
    wall = time.perf_counter() - t0
    order = {e.episode_id: i for i, e in enumerate(episodes)}
    records.sort(key=lambda r: (methods.index(r.method), order[r.episode_id]))

    config = {
        "methods": methods,
        "stop": args.stop,
        "split": meta.get("split"),
        "episodes": len(episodes),
        "seed": args.seed,
        "workers": workers,
        "checkpoint": model.checkpoint,
        "trained": model.trained,
        "simulator": env.name,
        "camera": asdict(env.camera),
        "wall_s": wall,
    }

    def top_down(scene_id: str):
        env.load(scene_id)
        return env.top_down_map()

    write_run(out, records, config, top_down=top_down)
    print(format_tables(summarise(records)))
    print(f"\n{len(records)} episodes in {wall:.0f} s; run folder: {out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m sim_runner", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    def sim_options(q: argparse.ArgumentParser) -> None:
        q.add_argument("--resolution", type=int, default=128, help="camera image side (px)")
        q.add_argument("--hfov", type=float, default=90.0, help="camera HFOV (degrees)")
        q.add_argument("--seed", type=int, default=0, help="which episodes are drawn")

    e = sub.add_parser("eval", help="run episodes through the server, print SPL and success")
    sim_options(e)
    e.add_argument("--method", action="append", choices=METHODS, help="repeatable; default vlv")
    e.add_argument("--checkpoint", type=Path, help="Q-network checkpoint for a spawned server")
    e.add_argument("--stop", choices=["oracle", "policy"], default="oracle")
    e.add_argument("--split", choices=sorted(SPLITS), default="test")
    e.add_argument("--episodes", type=int, help="episodes to run (default 50; quick 9)")
    e.add_argument("--episodes-file", type=Path, help="run the episodes of this file")
    e.add_argument("--stop-distances", type=Path, help="d_c per method and category (calibrate)")
    e.add_argument("--workers", type=int, help="worker processes (default 1; quick 2)")
    e.add_argument("--server", help="URL of a running server (default: spawn one)")
    e.add_argument("--out", type=Path, help="run folder (default runs/eval-<time>)")
    e.add_argument("--quick", action="store_true", help="3 methods x 9 test episodes, 2 workers")
    e.set_defaults(func=cmd_eval)

    g = sub.add_parser("episodes", help="generate an episode file")
    sim_options(g)
    g.add_argument("--split", choices=sorted(SPLITS), default="test")
    g.add_argument("--episodes", type=int, default=1075)
    g.add_argument("--out", type=Path, required=True)
    g.set_defaults(func=cmd_episodes)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
