"""Benchmark the worlds of the embedded houses: render time, and contact sheets to look at.

    python benchmarks/bench_worlds.py [--houses 6] [--poses 30] [--repeats 11]
        [--json benchmarks/results/worlds.json] [--pictures benchmarks/results] [--spare-only]

Render time: the same val houses (seeds) and the same random poses in the classic and the
contents world (the same cells, so the same poses are free in both), the colour image made
(as an agent's step makes it), at 96x96 and 128x128; the worlds take turns house by house
and each keeps its best of --repeats passes, so a busy machine slows both alike. Reported: ms
per frame of each world and the ratio contents / classic.

With --pictures: worlds-classic.png and worlds-contents.png, six views per room type (rows) at
the same poses in both worlds, and kinds-classic.png and kinds-contents.png, two views of each
furniture kind at the same poses (the kind written in the corner); and spare-rooms.png, six
views each of the spare world's bedrooms, studies, bathrooms, wet rooms, living rooms and
lounges (its houses are other houses, so it is not timed beside the two).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from sim_runner.embedded import ROOM_TYPES, EmbeddedEnv, generate_house, split_seeds
from sim_runner.embedded.looks import KINDS
from sim_runner.embedded.render import render, render_surfaces
from sim_runner.machine import cpu_name
from sim_runner.nav_env import SimCamera

#: The worlds whose furniture stands on the same cells, so the same poses serve both.
WORLDS = ("classic", "contents")
#: The spare world's contact sheet: (room kind, tag) rows, each room labelled by its tag.
SPARE_ROWS = (
    ("bedroom", ""),
    ("bedroom", "study"),
    ("bathroom", ""),
    ("bathroom", "wet room"),
    ("living", ""),
    ("living", "lounge"),
)


def render_times(houses: int, poses: int, repeats: int, size: int) -> dict[str, float]:
    """ms per frame (rgb made) of each world, best of repeats, and their ratio."""
    cam = SimCamera(width=size, height=size)
    work: dict[str, list] = {w: [] for w in WORLDS}
    for seed in split_seeds("val", houses):
        env = EmbeddedEnv(camera=cam)
        env.load_house(generate_house(seed), "poses")
        rng = np.random.default_rng(seed)
        points = [env.sample_navigable(rng) for _ in range(poses)]
        headings = rng.uniform(-math.pi, math.pi, poses)
        for world in WORLDS:
            house = generate_house(seed, world=world)
            _ = render(house, *points[0], 0.0, cam).rgb  # the lookup tables
            work[world].append((house, points, headings))
    best = {w: [math.inf] * houses for w in WORLDS}
    for _ in range(repeats):
        for k in range(houses):
            for world in WORLDS:
                house, points, headings = work[world][k]
                t0 = time.perf_counter()
                for (x, y), h in zip(points, headings, strict=True):
                    _ = render(house, x, y, h, cam).rgb
                best[world][k] = min(best[world][k], (time.perf_counter() - t0) / poses)
    ms = {w: 1e3 * float(np.mean(best[w])) for w in WORLDS}
    return {
        "size": size,
        **{f"{w}_ms": v for w, v in ms.items()},
        "ratio": ms["contents"] / ms["classic"],
    }


def _label(image: np.ndarray, text: str) -> np.ndarray:
    import cv2

    image = image.copy()
    cv2.putText(image, text, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (0, 0, 0), 2)
    cv2.putText(image, text, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (255, 255, 255), 1)
    return image


def _pieces(objects: np.ndarray) -> float:
    """How much furniture a view shows: pieces seen by at least 30 pixels, ties broken by the
    share of pixels on furniture up to a half (a piece filling the view is not a room)."""
    counts = np.bincount(objects[objects >= 0].ravel())
    share = (objects >= 0).mean()
    return float((counts >= 30).sum() + min(share, 1.0 - share))


def _val_houses(size: int, world: str = "classic") -> Iterator[tuple[EmbeddedEnv, SimCamera, int]]:
    """(env with the house loaded, its square camera, the house's seed) of each val house in
    turn, for the pose searches below."""
    cam = SimCamera(width=size, height=size)
    env = EmbeddedEnv(camera=cam, cache_houses=1, world=world)
    for scene in env.scenes("val"):
        env.load(scene)
        yield env, cam, env.scene_seed(scene)


def room_poses(per_type: int, size: int) -> list[tuple[int, str, tuple[float, float, float]]]:
    """(seed, room type, pose) of views in val houses: per_type per room type, each the heading
    (of 8 tried) that shows the most pieces of furniture (_pieces) from a random point of a
    room of that type."""
    found: dict[str, list] = {t: [] for t in ROOM_TYPES}
    rng = np.random.default_rng(7)
    for env, cam, seed in _val_houses(size):
        house = env.house
        for _ in range(40):
            x, y = env.sample_navigable(rng)
            kind = house.rooms[int(house.room[house.world_to_cell(x, y)])].kind
            if len(found[kind]) >= per_type or any(s == seed for s, _ in found[kind]):
                continue
            headings = rng.uniform(-math.pi, math.pi, 8)
            shown = [_pieces(render_surfaces(house, x, y, h, cam)[1]) for h in headings]
            found[kind].append((seed, (x, y, float(headings[int(np.argmax(shown))]))))
        if all(len(v) >= per_type for v in found.values()):
            break
    return [(s, t, pose) for t in ROOM_TYPES for s, pose in found[t]]


def spare_poses(per_row: int, size: int) -> list[tuple[int, str, tuple[float, float, float]]]:
    """(seed, row label, pose) of spare-world views, per_row for each of SPARE_ROWS, chosen as
    room_poses chooses them (a regular room's label is its kind, a spare room's its tag)."""
    rows = {row: [] for row in SPARE_ROWS}
    rng = np.random.default_rng(9)
    for env, cam, seed in _val_houses(size, "spare"):
        house = env.house
        for _ in range(40):
            x, y = env.sample_navigable(rng)
            room = house.rooms[int(house.room[house.world_to_cell(x, y)])]
            tag = room.tag if room.tag in ("study", "wet room", "lounge") else ""
            found = rows.get((room.kind, tag))
            if found is None or len(found) >= per_row or any(s == seed for s, _ in found):
                continue
            headings = rng.uniform(-math.pi, math.pi, 8)
            shown = [_pieces(render_surfaces(house, x, y, h, cam)[1]) for h in headings]
            found.append((seed, (x, y, float(headings[int(np.argmax(shown))]))))
        if all(len(v) >= per_row for v in rows.values()):
            break
    return [(s, tag or kind, pose) for (kind, tag), found in rows.items() for s, pose in found]


def kind_poses(per_kind: int, size: int) -> list[tuple[int, str, tuple[float, float, float]]]:
    """(seed, kind, pose) of views of each furniture kind: 1-2 m away in its room, turned to it,
    the piece covering at least 8% of the view."""
    found: dict[str, list] = {k: [] for k in KINDS}
    rng = np.random.default_rng(8)
    for env, cam, seed in _val_houses(size):
        house = env.house
        for obj in house.objects:
            if len(found[obj.kind]) >= per_kind or any(s == seed for s, _ in found[obj.kind]):
                continue
            cx, cy = obj.center_xy
            for _ in range(60):
                x, y = env.sample_navigable(rng)
                near = 1.0 <= math.hypot(x - cx, y - cy) <= 2.0
                if not near or house.room[house.world_to_cell(x, y)] != obj.room:
                    continue
                h = math.atan2(cy - y, cx - x)
                if (render_surfaces(house, x, y, h, cam)[1] == obj.id).mean() >= 0.08:
                    found[obj.kind].append((seed, (x, y, h)))
                    break
    return [(s, k, pose) for k in KINDS for s, pose in found[k]]


def contact_sheet(poses: list, world: str, columns: int, size: int, path: Path) -> None:
    """The views at poses in a world, `columns` a row, each labelled, as a PNG."""
    import cv2

    cam = SimCamera(width=size, height=size)
    houses: dict[int, object] = {}
    tiles = []
    for seed, label, (x, y, h) in poses:
        if seed not in houses:
            houses[seed] = generate_house(seed, world=world)
        tiles.append(_label(render(houses[seed], x, y, h, cam).rgb, label))
    while len(tiles) % columns:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.concatenate(tiles[i : i + columns], axis=1) for i in range(0, len(tiles), columns)]
    cv2.imwrite(str(path), cv2.cvtColor(np.concatenate(rows, axis=0), cv2.COLOR_RGB2BGR))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--houses", type=int, default=6, help="val houses timed")
    parser.add_argument("--poses", type=int, default=30, help="poses per house")
    parser.add_argument("--repeats", type=int, default=11, help="passes; each world keeps its best")
    parser.add_argument("--json", type=Path, default=Path("benchmarks/results/worlds.json"))
    parser.add_argument("--pictures", type=Path, default=None, help="folder for the PNGs")
    parser.add_argument(
        "--spare-only",
        action="store_true",
        help="only the spare world's contact sheet (no timing, no other pictures)",
    )
    args = parser.parse_args()
    if args.spare_only and args.pictures is None:
        parser.error("--spare-only needs --pictures")

    sizes = () if args.spare_only else (96, 128)
    times = [render_times(args.houses, args.poses, args.repeats, s) for s in sizes]
    if times:
        print("| size | classic ms/frame | contents ms/frame | contents / classic |")
        print("|---|---|---|---|")
    for t in times:
        print(
            f"| {t['size']} | {t['classic_ms']:.2f} | {t['contents_ms']:.2f} | {t['ratio']:.2f} |"
        )
    result = {"cpu": cpu_name(), "config": {**vars(args), "json": str(args.json)}, "render": times}
    if args.pictures is not None:
        args.pictures.mkdir(parents=True, exist_ok=True)
        result["pictures"] = []
        if not args.spare_only:
            rooms, kinds = room_poses(6, 128), kind_poses(2, 128)
            for world in WORLDS:
                contact_sheet(rooms, world, 6, 128, args.pictures / f"worlds-{world}.png")
                contact_sheet(kinds, world, 8, 128, args.pictures / f"kinds-{world}.png")
            result["pictures"] = [f"{n}-{w}.png" for n in ("worlds", "kinds") for w in WORLDS]
        contact_sheet(spare_poses(6, 128), "spare", 6, 128, args.pictures / "spare-rooms.png")
        result["pictures"].append("spare-rooms.png")
        result["config"]["pictures"] = str(args.pictures)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
