"""The planner's banded first march against marching the whole grid, on the robot's maps.

``plan()`` first marches the goal field only as far as the plan will read it (1.5 x the
straight line to the nearest goal, plus 1 m) and marches the whole grid only where the start
lies beyond that. This times both on the embedded simulator's val houses (the full house
map at 0.05 m, as a robot's map ends up), for random navigable starts and goals binned by their
straight-line distance, each pair timed alternately with the band on and off, and checks that
every plan is the same either way.

    python benchmarks/bench_plan_band.py [--houses 10] [--pairs 30] [--repeats 5]
        [--json benchmarks/results/plan_band.json]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from service.inference.runtimes.cpu import cpu_info
from service.planning import PlanningError, fmm_planner, plan
from sim_runner.embedded import EmbeddedEnv

BINS = ((0.5, 2.0), (2.0, 5.0), (5.0, 10.0), (10.0, 30.0))
BAND = fmm_planner.FIRST_BAND


def outcome(grid, start, goal, heading):
    try:
        p = plan(grid, start, [goal], heading_rad=heading, agent_radius_m=0.18)
    except PlanningError as exc:
        return ("error", exc.code)
    return (p.distance_m, p.path_xy.tolist(), p.next_action)


def timed(band, grid, start, goal, heading) -> tuple[float, tuple]:
    fmm_planner.FIRST_BAND = band
    t = time.perf_counter()
    out = outcome(grid, start, goal, heading)
    return time.perf_counter() - t, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--houses", type=int, default=10)
    parser.add_argument("--pairs", type=int, default=30, help="start/goal pairs per house")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=Path("benchmarks/results/plan_band.json"))
    args = parser.parse_args()

    env = EmbeddedEnv()
    rng = np.random.default_rng(args.seed)
    per_bin: dict[str, dict[str, list[float]]] = {
        f"{lo:g}-{hi:g} m": {"band": [], "whole": []} for lo, hi in BINS
    }
    same = total = 0
    shapes = []
    for scene in tqdm(env.scenes("val")[: args.houses], desc="houses"):
        env.load(scene)
        grid = env.top_down_map()
        shapes.append(grid.shape)
        for _ in range(args.pairs):
            start, goal = env.sample_navigable(rng), env.sample_navigable(rng)
            straight = math.dist(start, goal)
            label = next((f"{lo:g}-{hi:g} m" for lo, hi in BINS if lo <= straight < hi), None)
            if label is None:
                continue
            heading = float(rng.uniform(-math.pi, math.pi))
            times = {"band": [], "whole": []}
            for _ in range(args.repeats):
                tb, ob = timed(BAND, grid, start, goal, heading)
                tw, ow = timed(None, grid, start, goal, heading)
                times["band"].append(tb)
                times["whole"].append(tw)
            fmm_planner.FIRST_BAND = BAND
            same += ob == ow
            total += 1
            for k in times:
                per_bin[label][k].append(float(np.median(times[k])) * 1e3)

    cpu = cpu_info().summary()
    rows = []
    print(f"CPU: {cpu['name']}; {args.houses} val houses, grids {min(shapes)} to {max(shapes)}")
    print("| straight line | pairs | banded ms (median) | whole grid ms (median) | ratio |")
    print("|---|---|---|---|---|")
    for label, t in per_bin.items():
        if not t["band"]:
            continue
        b, w = float(np.median(t["band"])), float(np.median(t["whole"]))
        total_ratio = sum(t["band"]) / sum(t["whole"])
        rows.append(
            {"bin": label, "pairs": len(t["band"]), "band_ms": b, "whole_ms": w, "ratio": b / w}
        )
        print(f"| {label} | {len(t['band'])} | {b:.2f} | {w:.2f} | **{b / w:.2f}** |")
        rows[-1]["ratio_of_sums"] = total_ratio
    all_b = sum(sum(t["band"]) for t in per_bin.values())
    all_w = sum(sum(t["whole"]) for t in per_bin.values())
    print(f"all pairs: {all_b / all_w:.2f} of the time; identical plans: {same} of {total}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(
        json.dumps(
            {
                "cpu": cpu,
                "houses": args.houses,
                "repeats": args.repeats,
                "rows": rows,
                "ratio_all": all_b / all_w,
                "identical": same,
                "pairs": total,
            },
            indent=2,
        )
        + "\n"
    )
    if same != total:
        raise SystemExit(f"error: {total - same} plans differ with the band")


if __name__ == "__main__":
    main()
