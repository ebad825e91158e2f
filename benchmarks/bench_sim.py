"""Benchmark the embedded simulator: frames/s, house statistics, category specificity.

    python benchmarks/bench_sim.py [--split val] [--houses 20] [--positions 200] [--frames 300]
        [--json benchmarks/results/sim.json] [--pictures benchmarks/results]

The houses are the --split's (default val: the generator is tuned there; the figures in
benchmarks/README.md were measured on test houses, before the val split existed).

1. Frames/s in one process: render only (random points and headings), and step (move +
   render: a forward move or a turn, alternating), at 128x128 and 256x256, in a furnished
   house; the median and best of 3 runs.
2. House statistics over the split: rooms, area, room-type counts, category presence.
3. Category specificity: at random navigable points of the houses where every present
   target category is farther than 3 m (geodesic), each category c gets a value per direction
   i of the 12 (30 degrees apart): v_c(i) = d_c(p) - d_c(q_i), q_i 1.5 m from p along i (or the
   last navigable point before an obstacle), d_c the geodesic distance to the nearest instance.
   Reported: the Spearman correlation across directions between v_c and the category-blind
   mean over present categories of v_c' (averaged over points and categories; lower = the
   target matters more; a single-corridor prototype gave 0.92), the same against the mean of
   the *other* categories, and the fraction of points where the best direction differs
   between categories.
With --pictures: houses.png (4 of the houses from above, rooms coloured, targets labelled) and
frames.png (RGB, depth and semantic frames from random points). matplotlib is needed only
for houses.png.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time
from pathlib import Path

import numpy as np

from client.vocabulary import CATEGORIES
from sim_runner.embedded import ROOM_TYPES, EmbeddedEnv, generate_house, split_seeds
from sim_runner.embedded.render import render
from sim_runner.learning.analysis.probe import FAR_M, direction_values
from sim_runner.learning.analysis.value_map import spearman
from sim_runner.nav_env import AgentState, SimCamera

# ---- frames/s --------------------------------------------------------------------------------


def frames_per_second(size: int, frames: int, seed: int, repeats: int = 3) -> dict[str, float]:
    """Render-only and step (move + render) rates at size x size in the house of seed: the
    median and the best of `repeats` runs of `frames` frames (the machine is shared)."""
    env = EmbeddedEnv(camera=SimCamera(width=size, height=size))
    env.load_house(generate_house(seed), "bench")
    rng = np.random.default_rng(0)
    points = [env.sample_navigable(rng) for _ in range(frames)]
    headings = rng.uniform(-math.pi, math.pi, frames)
    house, cam = env.house, env.camera
    render(house, *points[0], 0.0, cam)  # builds the lookup tables
    render_fps, step_fps = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for (x, y), h in zip(points, headings, strict=True):
            render(house, x, y, h, cam)
        render_fps.append(frames / (time.perf_counter() - t0))

        # A walk: forward, turn, forward, turn (left twice as often as right).
        env.reset(AgentState(*points[0], 0.0))
        t0 = time.perf_counter()
        for k in range(frames):
            turn = "turn_left" if k % 6 != 5 else "turn_right"
            env.step("move_forward" if k % 2 == 0 else turn)
        step_fps.append(frames / (time.perf_counter() - t0))
    return {
        "size": size,
        "render_fps": float(np.median(render_fps)),
        "render_fps_best": float(max(render_fps)),
        "step_fps": float(np.median(step_fps)),
        "step_fps_best": float(max(step_fps)),
    }


# ---- house statistics ------------------------------------------------------------------------


def house_statistics(seeds: list[int]) -> dict:
    """Rooms, area, room types and category presence over houses."""
    rooms, areas, gen_ms = [], [], []
    type_counts = {k: [] for k in ROOM_TYPES}
    presence = dict.fromkeys(CATEGORIES, 0)
    instances = dict.fromkeys(CATEGORIES, 0)
    extent = []
    for seed in seeds:
        t0 = time.perf_counter()
        house = generate_house(seed)
        gen_ms.append(1e3 * (time.perf_counter() - t0))
        rooms.append(len(house.rooms))
        areas.append(house.area_m2)
        for k in ROOM_TYPES:
            type_counts[k].append(sum(r.kind == k for r in house.rooms))
        for c in house.categories_present():
            presence[c] += 1
        for o in house.target_objects():
            instances[o.category] += 1
        x0, y0, x1, y1 = zip(*(r.bbox_xy for r in house.rooms), strict=True)
        extent.append(max(max(x1) - min(x0), max(y1) - min(y0)))
    n = len(seeds)
    return {
        "houses": n,
        "rooms": _summary(rooms),
        "area_m2": _summary(areas),
        "largest_extent_m": _summary(extent),
        "room_types_mean": {k: float(np.mean(v)) for k, v in type_counts.items()},
        "category_presence": {c: presence[c] / n for c in CATEGORIES},
        "instances_per_house": {c: instances[c] / n for c in CATEGORIES},
        "generate_ms": _summary(gen_ms),
    }


def _summary(values: list[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=float)
    return {"min": float(a.min()), "mean": float(a.mean()), "max": float(a.max())}


# ---- category specificity --------------------------------------------------------------------


def category_specificity(seeds: list[int], positions: int, seed: int = 0) -> dict:
    """Specificity statistics over `positions` far points spread evenly over the houses."""
    env = EmbeddedEnv(cache_houses=2)
    rng = np.random.default_rng(seed)
    rho_all, rho_others, differs, pair_differs, kept = [], [], [], [], 0
    by_category = {c: [] for c in CATEGORIES}
    for hi, s in enumerate(seeds):
        if kept >= positions:
            break
        env.load_house(generate_house(s), f"house-{hi}")
        cats = env.house.categories_present()
        # Share what is left among the houses left: a small house with few far points
        # passes its share on.
        want = math.ceil((positions - kept) / (len(seeds) - hi))
        for _ in range(20000):
            if want == 0:
                break
            p = env.sample_navigable(rng)
            d = [env.geodesic_distance(p, c) for c in cats]
            if not all(FAR_M < x < math.inf for x in d):
                continue
            v = direction_values(env, p, cats)
            mean = v.mean(axis=0)
            for ci, c in enumerate(cats):
                r = spearman(v[ci], mean)
                others = np.delete(v, ci, axis=0).mean(axis=0)
                r_o = spearman(v[ci], others)
                if not math.isnan(r):
                    rho_all.append(r)
                    by_category[c].append(r)
                if not math.isnan(r_o):
                    rho_others.append(r_o)
            best = v.argmax(axis=1)
            differs.append(len(set(best.tolist())) > 1)
            pairs = [(a, b) for a in range(len(cats)) for b in range(a + 1, len(cats))]
            pair_differs.extend(best[a] != best[b] for a, b in pairs)
            want -= 1
            kept += 1
        env.close()
    return {
        "positions": kept,
        "spearman_vs_mean": float(np.mean(rho_all)),
        "spearman_vs_others": float(np.mean(rho_others)),
        "spearman_by_category": {c: float(np.mean(v)) for c, v in by_category.items() if v},
        "best_direction_differs": float(np.mean(differs)),
        "best_direction_differs_pairwise": float(np.mean(pair_differs)),
    }


# ---- pictures --------------------------------------------------------------------------------

ROOM_RGB = {
    "bedroom": (0.55, 0.65, 1.0),
    "bathroom": (0.45, 0.9, 0.9),
    "kitchen": (1.0, 0.93, 0.45),
    "dining": (1.0, 0.72, 0.45),
    "living": (0.55, 0.9, 0.55),
    "hallway": (0.85, 0.65, 0.92),
}


def save_house_pictures(seeds: list[int], path: Path) -> None:
    """Top-down pictures of houses: rooms coloured by type, furniture grey, targets labelled."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(seeds), figsize=(6 * len(seeds), 6.5))
    for ax, s in zip(np.ravel(axes), seeds, strict=True):
        house = generate_house(s)
        img = np.ones((*house.shape, 3))
        for r in house.rooms:
            img[house.room == r.index] = ROOM_RGB[r.kind]
        img[house.height >= 2.4] = 0.1
        img[(house.height > 0) & (house.height < 2.4)] = 0.6
        img[house.semantic >= 0] = 0.3
        img[house.surface == 2] = (0.8, 0.1, 0.1)  # door frames
        ox, oy = house.origin_xy
        h, w = house.shape
        res = house.resolution_m
        ax.imshow(img, origin="lower", extent=(ox, ox + w * res, oy, oy + h * res))
        for o in house.target_objects():
            ax.text(
                *o.center_xy,
                o.category.replace("dining_table", "table"),
                fontsize=7,
                ha="center",
                va="center",
                color="white",
            )
        for r in house.rooms:
            x0, _, x1, y1 = r.bbox_xy
            label = r.kind if not r.tag else f"{r.kind} ({r.tag})"
            ax.text((x0 + x1) / 2, y1 - 0.25, label, fontsize=8, ha="center", va="top")
        ax.set_title(f"seed {s}: {len(house.rooms)} rooms, {house.area_m2:.0f} m2")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    fig.tight_layout()
    fig.savefig(path, dpi=70)
    plt.close(fig)


def save_frames(seed: int, path: Path, size: int = 128, count: int = 6) -> None:
    """A strip of RGB | depth | semantic frames from random points of a house (PNG via cv2)."""
    import cv2

    env = EmbeddedEnv(camera=SimCamera(width=size, height=size))
    env.load_house(generate_house(seed), "frames")
    rng = np.random.default_rng(1)
    palette = np.array(
        [[230, 30, 30], [20, 20, 20], [150, 40, 230], [140, 80, 20], [250, 250, 250]]
    )
    rows = []
    for _ in range(count):
        x, y = env.sample_navigable(rng)
        obs = env.reset(AgentState(x, y, float(rng.uniform(-math.pi, math.pi))))
        depth = (np.clip(obs.depth / 8.0, 0, 1) * 255).astype(np.uint8)
        sem = np.where(obs.semantic[..., None] >= 0, palette[obs.semantic], 90).astype(np.uint8)
        rows.append(np.concatenate([obs.rgb, np.repeat(depth[..., None], 3, axis=2), sem], 1))
    image = np.concatenate(rows, 0)
    cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))


# ---- main ------------------------------------------------------------------------------------


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--split", default="val", help="which houses (tune on val)")
    parser.add_argument("--houses", type=int, default=20, help="houses of the split to use")
    parser.add_argument("--positions", type=int, default=200)
    parser.add_argument("--frames", type=int, default=300, help="frames per fps measurement")
    parser.add_argument("--json", type=Path, default=Path("benchmarks/results/sim.json"))
    parser.add_argument("--pictures", type=Path, default=None, help="folder for the PNGs")
    parser.add_argument("--skip-fps", action="store_true")
    args = parser.parse_args()

    seeds = split_seeds(args.split, args.houses)
    result: dict = {"machine": platform.processor() or platform.machine()}
    if not args.skip_fps:
        result["fps"] = [frames_per_second(s, args.frames, seeds[0]) for s in (128, 256)]
        print("| size | render fps (median, best) | step fps (median, best) |\n|---|---|---|")
        for r in result["fps"]:
            print(
                f"| {r['size']} | {r['render_fps']:.0f}, {r['render_fps_best']:.0f} "
                f"| {r['step_fps']:.0f}, {r['step_fps_best']:.0f} |"
            )

    stats = house_statistics(seeds)
    result["houses"] = stats
    print(f"\nhouses: {stats['houses']}")
    for key in ("rooms", "area_m2", "largest_extent_m", "generate_ms"):
        s = stats[key]
        print(f"{key:>18}: min {s['min']:.1f}  mean {s['mean']:.1f}  max {s['max']:.1f}")
    print(
        "  room types/house: "
        + ", ".join(f"{k} {v:.2f}" for k, v in stats["room_types_mean"].items())
    )
    print(
        "  category presence: "
        + ", ".join(f"{k} {v:.2f}" for k, v in stats["category_presence"].items())
    )
    print(
        "  instances/house: "
        + ", ".join(f"{k} {v:.2f}" for k, v in stats["instances_per_house"].items())
    )

    spec = category_specificity(seeds, args.positions)
    result["specificity"] = spec
    print(f"\ncategory specificity over {spec['positions']} far points (target <= 0.7):")
    print(f"  Spearman v_c vs category mean: {spec['spearman_vs_mean']:.3f}")
    print(f"  Spearman v_c vs mean of others: {spec['spearman_vs_others']:.3f}")
    print(
        "  by category: "
        + ", ".join(f"{k} {v:.2f}" for k, v in spec["spearman_by_category"].items())
    )
    print(
        f"  best direction differs between categories: {spec['best_direction_differs']:.2f}"
        f" of points, {spec['best_direction_differs_pairwise']:.2f} of category pairs"
    )

    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=2))
    if args.pictures is not None:
        args.pictures.mkdir(parents=True, exist_ok=True)
        save_house_pictures(seeds[:4], args.pictures / "houses.png")
        save_frames(seeds[0], args.pictures / "frames.png")


if __name__ == "__main__":
    main()
