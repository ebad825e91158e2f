"""Episodes per minute of `python -m sim_runner eval`, and where the time goes.

    python benchmarks/bench_episodes.py --episodes 9 --methods vlv detection_seeker \\
        topological_exploration --workers 2 --out runs/bench-quick   # 9 val episodes
    python benchmarks/bench_episodes.py --episodes 1075 --methods vlv --workers 2 \\
        --split test --out runs/bench-full                            # the full test set

The episodes come from the val houses unless --split says otherwise (tune on val, report on
test).

Runs the evaluation as a user would (a spawned server, N worker processes), then reads the
run folder: wall time, episodes per minute, and the mean seconds per episode spent in each
stage (render, mapping, following the last plan between plans, HTTP to /v1/plan, HTTP to
next_goal and, inside it, the server's decoding, model and policy). Also the CPU seconds of
the whole run (server and workers, from the children's rusage) per episode and the load
average around it: on a shared machine the wall time follows the other users' load, the CPU
time much less.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=9)
    parser.add_argument("--methods", nargs="+", default=["vlv"])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--split", default="val", help="which houses (default val: tune there)")
    parser.add_argument("--out", type=Path, default=Path("runs/bench-episodes"))
    args = parser.parse_args()
    cmd = [
        sys.executable,
        "-m",
        "sim_runner",
        "eval",
        "--episodes",
        str(args.episodes),
        "--workers",
        str(args.workers),
        "--seed",
        str(args.seed),
        "--split",
        args.split,
        "--out",
        str(args.out),
    ]
    for m in args.methods:
        cmd += ["--method", m]
    load_before = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    load_after = os.getloadavg()[0]
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    summary = json.loads((args.out / "summary.json").read_text())
    wall = summary["config"]["wall_s"]
    runs = args.episodes * len(args.methods)
    print(
        f"{runs} episodes ({args.episodes} x {len(args.methods)} methods), "
        f"{args.workers} workers: {wall:.0f} s, {60 * runs / wall:.1f} episodes/min; "
        f"CPU {cpu:.0f} s ({cpu / runs:.2f} s/episode); "
        f"1-min load average {load_before:.1f} before, {load_after:.1f} after"
    )
    stages = ["render", "mapping", "follow", "http_plan", "http_next_goal"]
    stages += ["server_decode", "model", "server_policy"]  # the server's part of next_goal
    print(f"{'method':<24} {'steps':>6} {'SPL':>6} " + " ".join(f"{s:>14}" for s in stages))
    rows = {}
    for method, s in summary["stops"]["oracle"].items():
        t = s["mean_timings_s"]
        rows[method] = {"mean_steps": s["mean_steps"], "spl": s["spl"]["overall"]["mean"], **t}
        print(
            f"{method:<24} {s['mean_steps']:>6.0f} {s['spl']['overall']['mean']:>6.3f} "
            + " ".join(f"{t.get(k, 0.0):>14.2f}" for k in stages)
        )
    result = {
        "episodes": runs,
        "workers": args.workers,
        "wall_s": wall,
        "episodes_per_min": 60 * runs / wall,
        "cpu_s": cpu,
        "cpu_s_per_episode": cpu / runs,
        "load_average_1min": [load_before, load_after],
        "per_method_s": rows,
    }
    out = Path("benchmarks/results") / f"episodes_{args.episodes}x{len(args.methods)}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
