"""``python -m sim_runner branching``: why Q-learning. In the branching environment
(sim_runner.learning.training.branching) Q-learning learns the best values from sub-optimal
demonstrations past a branch point, where TD(0) and Monte Carlo learn the demonstrator's;
values.json, values.csv and branching.png, and the table printed.

    python -m sim_runner branching --p-long 0.8 --out runs/branching
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict
from pathlib import Path

NAME = "branching"
HELP = "why Q-learning: values past a branch point"
DESCRIPTION = (
    "Why Q-learning: in a small branching environment it learns the best values from "
    "sub-optimal demonstrations past a branch point, where TD(0) and Monte Carlo learn the "
    "demonstrator's. Writes values.json, values.csv and branching.png and prints the table."
)
EXAMPLES = ("python -m sim_runner branching --p-long 0.8 --out runs/branching",)
REQUIRES = ("torch",)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``branching`` command's options."""
    p.add_argument("--out", type=Path, help="output folder (default runs/branching-<time>)")
    p.add_argument(
        "--n1", type=int, default=5, help="corridor states before the branch point (default 5)"
    )
    p.add_argument("--k1", type=int, default=4, help="short branch states (default 4)")
    p.add_argument("--k2", type=int, default=40, help="long branch states (default 40)")
    p.add_argument("--episodes", type=int, default=40, help="demonstrations (default 40)")
    p.add_argument("--p-long", type=float, default=0.8, help="P(long branch) (default 0.8)")
    p.add_argument("--gamma", type=float, default=0.99, help="discount per step")
    p.add_argument("--steps", type=int, default=3000, help="training steps per method")
    p.add_argument("--seed", type=int, default=0, help="random seed")


def run(args: argparse.Namespace) -> int:
    """values.json, values.csv, branching.png; prints the table."""
    from sim_runner.learning.training.branching import (
        ADAM_EPS,
        LABELS,
        METHODS,
        RIGHT,
        BranchingEnv,
        behaviour_values,
        demonstrations,
        optimal_values,
        plot_branching,
        state_values,
        tabular_config,
        train_tabular,
        write_values_csv,
    )

    try:
        env = BranchingEnv(args.n1, args.k1, args.k2)
        data = demonstrations(env, args.episodes, args.p_long, args.seed, args.gamma)
        configs = {m: tabular_config(m, args.steps, args.seed, args.gamma) for m in METHODS}
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = args.out or Path("runs") / time.strftime("branching-%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    values = {
        "optimal": optimal_values(env, args.gamma),
        "behaviour": behaviour_values(env, args.gamma, args.p_long),
    }
    wall: dict[str, float] = {}
    for method in METHODS:
        t0 = time.perf_counter()
        model = train_tabular(method, env, data, args.steps, args.seed, args.gamma)
        values[method] = state_values(method, model)
        wall[method] = time.perf_counter() - t0
    at_b = data.before == env.branch
    report = {
        "env": asdict(env),
        "states": {"start": env.start, "branch": env.branch, "goal": env.goal},
        "gamma": args.gamma,
        "p_long": args.p_long,
        "p_long_data": float((data.action[at_b] == RIGHT).mean()),
        "episodes": args.episodes,
        "transitions": len(data),
        "steps": args.steps,
        "seed": args.seed,
        "config": {m: c.to_dict() for m, c in configs.items()},
        "adam_eps": ADAM_EPS,
        "wall_s": wall,
        "values": {k: [round(float(x), 6) for x in v] for k, v in values.items()},
    }
    (out / "values.json").write_text(json.dumps(report, indent=2) + "\n")
    write_values_csv(out / "values.csv", env, values)
    plot_branching(
        {m: values[m] for m in METHODS}, env, out / "branching.png", args.gamma, args.p_long
    )

    names = {"optimal": "V*", "behaviour": "V^pi", **LABELS}
    print(f"{'state':<8}" + "".join(f"{names[k]:>13}" for k in values))
    for label, s in (("start", env.start), ("B", env.branch)):
        print(f"{label:<8}" + "".join(f"{v[s]:>13.4f}" for v in values.values()))
    print(f"wrote {out}/values.json, values.csv, branching.png")
    return 0
