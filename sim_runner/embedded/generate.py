"""Generation of the embedded houses: a seed's layout, walls, doorways and furniture.

generate_house grows a layout (sim_runner.embedded.layout), rasterises its rooms and walls onto
a House grid, paints the looks (sim_runner.embedded.looks), carves doorways, furnishes it
(sim_runner.embedded.furnish) and checks it, retrying until an attempt passes. Everything is
drawn from one numpy Generator per (seed, attempt), so a seed always gives the same house.
"""

from __future__ import annotations

import cv2
import numpy as np

from service.planning import inflation_kernel
from sim_runner.embedded.furnish import Furnisher
from sim_runner.embedded.house import (
    DESIGN_AGENT_RADIUS_M,
    SURFACE_FLOOR,
    SURFACE_FRAME,
    SURFACE_WALL,
    WALL_HEIGHT_M,
    Door,
    House,
    Room,
)
from sim_runner.embedded.layout import Layout, Rect, shared_wall
from sim_runner.embedded.looks import (
    CONTENTS_WORLDS,
    DEFAULT_WORLD,
    ContentsLooks,
    LookNoise,
    check_world,
    house_tints,
    hsv,
    room_look,
)
from sim_runner.embedded.spare import SpareFurnisher


def generate_house(
    seed: int, resolution_m: float = 0.05, look_noise: float = 0.0, world: str = DEFAULT_WORLD
) -> House:
    """The house of a seed: deterministic, 5-12 rooms, 60-250 m2, navigable space connected.

    The same (seed, resolution_m) always gives the same house; another resolution gives a
    similar but not identical one (sizes are rounded to cells).

    look_noise in [0, 1]: the probability that a room takes the look (wall colour, floor) of a
    random room type instead of its own; at 1 a room's look says nothing about its type. The
    layout and the furniture are the same at every look_noise (the draws come from a stream
    of their own), so are the episodes.

    world, one of WORLDS: "classic" paints each room type its own walls and floor and each
    furniture kind its own colours; "contents" draws walls and floors from one pool per house
    whatever the room's type, builds each piece from its kind's parts and textures, and draws
    every kind's colours from one shared pool (sim_runner.embedded.looks). The cells every
    piece occupies, so the navigable space and the episodes, are the same in both worlds.
    "spare" has the contents world's looks, and some rooms do not hold their type's target
    (sim_runner.embedded.furnish.Furnisher: spare rooms), so its houses are other houses.
    look_noise applies to the classic world only.

    Tries successive attempts of the same seed until one passes every check (a layout with
    the right room counts and area, furniture that leaves each room connected, every target
    reachable by an agent of DESIGN_AGENT_RADIUS_M).
    """
    if not (0.0 <= look_noise <= 1.0):
        raise ValueError(f"look_noise must be in [0, 1], got {look_noise}")
    if check_world(world) != "classic" and look_noise > 0:
        raise ValueError("look_noise applies to the classic world only")
    for attempt in range(200):
        rng = np.random.default_rng([seed, attempt])
        looks = LookNoise(look_noise, np.random.default_rng([seed, attempt, 1]))
        contents = spare = None
        if world in CONTENTS_WORLDS:  # its looks from a stream of their own: the same cells
            contents = ContentsLooks(np.random.default_rng([seed, attempt, 2]))
        if world == "spare":  # which rooms are spare, from a stream of its own
            spare = np.random.default_rng([seed, attempt, 3])
        house = _attempt(seed, rng, resolution_m, looks, contents, spare)
        if house is not None:
            return house
    raise RuntimeError(f"no valid house for seed {seed} in 200 attempts")


def _attempt(
    seed: int,
    rng: np.random.Generator,
    res: float,
    looks: LookNoise,
    contents: ContentsLooks | None = None,
    spare: np.random.Generator | None = None,
) -> House | None:
    """One try at a house; None when it fails a check. contents: the contents world's looks
    (the classic looks are drawn all the same, so that the layout's draws do not change);
    spare: the spare world's stream of spare rooms (Furnisher)."""
    layout = Layout(rng, res)
    hubs = layout.public_wing()
    if not hubs:
        return None
    layout.private_wings(hubs)
    layout.compact()
    layout.extra_doors()
    kinds = layout.kinds
    area = sum(r.w * r.h for r in layout.rects) * res * res
    if not (5 <= len(kinds) <= 12 and 60.0 <= area <= 250.0):
        return None
    if "bedroom" not in kinds or "bathroom" not in kinds or "kitchen" not in kinds:
        return None

    rects = layout.transformed()
    t = layout.t
    width = max(r.x1 for r in rects) + t + layout.c(0.3)
    height = max(r.y1 for r in rects) + t + layout.c(0.3)
    shape = (height, width)
    house = House.blank(shape, res, seed=seed)
    for i, r in enumerate(rects):
        house.room[r.y0 : r.y1, r.x0 : r.x1] = i
    interior = (house.room >= 0).astype(np.uint8)
    walls = cv2.dilate(interior, np.ones((2 * t + 1, 2 * t + 1), np.uint8)).astype(bool)
    walls &= interior == 0
    house.height[walls] = WALL_HEIGHT_M
    house.surface[walls] = SURFACE_WALL

    tints = house_tints(rng)
    for i, r in enumerate(rects):
        bbox = (r.y0, r.x0, r.y1, r.x1)
        look = looks.swap(room_look(rng, kinds[i], tints), kinds[i], tints)
        if contents is not None:
            look = contents.room_look()
        house.rooms.append(Room(i, kinds[i], layout.tags[i], bbox, house.rect_xy(bbox), look))
    frame_v = rng.uniform(0.9, 1.0) if rng.random() < 0.6 else rng.uniform(0.2, 0.3)
    house.frame_rgb = hsv(30, 0.1 if frame_v > 0.5 else 0.5, frame_v)
    house.ceiling_rgb = hsv(40, rng.uniform(0.0, 0.06), rng.uniform(0.88, 0.95))

    for a, b, kind in layout.links:
        _carve(house, layout, rects, a, b, kind == "open")

    if contents is not None:
        house.world = "contents" if spare is None else "spare"
    if spare is None:
        furnisher = Furnisher(house, rects, rng, contents)
    else:
        furnisher = SpareFurnisher(house, rects, rng, contents, spare)
    if not furnisher.furnish():
        return None
    if not _connected(house):
        return None
    return house


def _carve(
    house: House, layout: Layout, rects: list[Rect], a: int, b: int, open_plan: bool
) -> None:
    """Cut a doorway (or remove the whole shared wall) between rooms a and b."""
    wall = shared_wall(rects[a], rects[b], layout.t)
    if wall is None:  # cannot happen for linked rooms; keep the house valid regardless
        return
    axis, g0, g1, lo, hi = wall
    f = layout.frame
    if open_plan:
        d0, d1 = lo, hi
    else:
        width = min(layout.u(0.9, 1.5), hi - lo - 2 * f)
        pair = {layout.kinds[a], layout.kinds[b]}
        if pair <= {"hallway", "bedroom", "bathroom"} and pair & {"bedroom", "bathroom"}:
            width = min(layout.u(0.9, 1.1), width)
        d0 = int(layout.rng.integers(lo + f, hi - f - width + 1))
        d1 = d0 + width
    low, high = (a, b) if (rects[a].x1 if axis == "x" else rects[a].y1) <= g0 else (b, a)
    mid = (g0 + g1) / 2.0
    gap = np.arange(g0, g1)
    for k in gap:
        owner = low if k + 0.5 < mid else high
        sl = (slice(d0, d1), k) if axis == "x" else (k, slice(d0, d1))
        house.height[sl] = 0.0
        house.surface[sl] = SURFACE_FLOOR
        house.room[sl] = owner
        if not open_plan:
            for e0, e1 in ((d0 - f, d0), (d1, d1 + f)):
                fs = (slice(e0, e1), k) if axis == "x" else (k, slice(e0, e1))
                house.surface[fs] = np.where(
                    house.surface[fs] == SURFACE_WALL, SURFACE_FRAME, house.surface[fs]
                )
    bbox = (d0, g0, d1, g1) if axis == "x" else (g0, d0, g1, d1)
    house.doors.append(Door((a, b), bbox, (d1 - d0) * house.resolution_m, open_plan))


def _navigable(house: House, radius_m: float = DESIGN_AGENT_RADIUS_M) -> np.ndarray:
    """(H, W) bool: cells of a room whose centre is at least radius_m from anything standing."""
    kernel = inflation_kernel(radius_m / house.resolution_m)
    blocked = cv2.dilate((house.height > 0).astype(np.uint8), kernel)
    return (blocked == 0) & (house.room >= 0)


def _connected(house: House) -> bool:
    """Whether the navigable cells form one 4-connected component."""
    n, _ = cv2.connectedComponents(_navigable(house).astype(np.uint8), connectivity=4)
    return n == 2
