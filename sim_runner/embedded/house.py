"""The house data of the embedded simulator: typed rooms, walls, doors and furniture on a grid.

A house is a 2.5D grid at ``resolution_m`` (0.05 m by default): every cell holds the top height
of what stands on it (0 = floor, 2.5 m = wall), the target category and object id of a target
object there, its room, and a surface id the renderer colours. Arrays follow the OccupancyGrid
convention of client/grid.py: row 0 is the lowest y, cell (i, j) has its centre at
x = origin_x + (j + 0.5) res, y = origin_y + (i + 0.5) res.

This module holds the data (House, Room, Door, HouseObject), the constants shared by the
generator, the furnisher and the renderer, and the seeds of the splits (split_seeds). Houses are
made by sim_runner.embedded.generate.generate_house; their looks come from
sim_runner.embedded.looks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from client.grid import OccupancyGrid
from client.vocabulary import CATEGORIES
from sim_runner.embedded.furniture_shapes import detail_parts
from sim_runner.embedded.layout import Rect
from sim_runner.embedded.looks import (
    CONTENTS_WORLDS,
    DEFAULT_WORLD,
    RGB,
    RoomLook,
    house_tints,
    kind_rgb,
    room_look,
)

ROOM_TYPES = ("bedroom", "bathroom", "kitchen", "dining", "living", "hallway")
WALL_HEIGHT_M = 2.5
#: The agent radius houses are validated for (connectivity, reachable targets), metres.
DESIGN_AGENT_RADIUS_M = 0.18
#: Targets count as reachable from navigable cells this much beyond the agent radius, metres.
TARGET_MARGIN_M = 0.1

# Surface ids of the `surface` grid: what kind of thing a cell shows the camera.
SURFACE_FLOOR = 0
SURFACE_WALL = 1
SURFACE_FRAME = 2  # wall cells beside a doorway, painted in the house's frame colour
SURFACE_MAIN = 3  # a furniture body
SURFACE_ACCENT = 4  # a furniture part in its second colour: headboard, backrest, tank
SURFACE_TRIM = 5  # a part in its third colour (the contents world): pillows, lamp, screen

#: The first house seed of each split (one of sim_runner.nav_env.SPLITS).
#: Seeds from 5_000_000 on belong to no split: "seeds:START:COUNT" houses nobody has tuned on.
SPLIT_BASES = {"train": 1_000_000, "test": 2_000_000, "video": 3_000_000, "val": 4_000_000}
#: The first seed of no split.
NO_SPLIT_SEED = 5_000_000

#: Default box heights (metres) of objects added by hand (House.add_object).
KIND_HEIGHT_M = {
    "bed": 0.6,
    "toilet": 0.45,
    "couch": 0.9,
    "dining_table": 0.75,
    "chair": 0.9,
    "wardrobe": 2.0,
    "nightstand": 0.55,
    "desk": 0.75,
    "dresser": 1.0,
    "counter": 0.9,
    "fridge": 1.8,
    "island": 0.9,
    "sink": 0.85,
    "bathtub": 0.55,
    "shower": 2.0,
    "tv_stand": 0.5,
    "coffee_table": 0.45,
    "bookshelf": 1.8,
    "sideboard": 0.9,
    "cabinet": 1.0,
}


@dataclass(frozen=True)
class Room:
    """A rectangular room. bbox_rc = (row0, col0, row1, col1) half-open cells of its floor;
    bbox_xy = (x0, y0, x1, y1) metres. tag refines the kind: "entry", "master", "ensuite",
    "powder", "eat-in", a spare room's "study", "wet room" or "lounge" (the spare world:
    sim_runner.embedded.spare) or ""."""

    index: int
    kind: str
    tag: str
    bbox_rc: tuple[int, int, int, int]
    bbox_xy: tuple[float, float, float, float]
    look: RoomLook

    @property
    def area_m2(self) -> float:
        x0, y0, x1, y1 = self.bbox_xy
        return (x1 - x0) * (y1 - y0)


@dataclass(frozen=True)
class Door:
    """A gap in the wall between two rooms. open_plan: the whole shared wall is removed.

    bbox_rc: (row0, col0, row1, col1) half-open cells of the carved gap; width_m across it.
    """

    rooms: tuple[int, int]
    bbox_rc: tuple[int, int, int, int]
    width_m: float
    open_plan: bool


@dataclass(frozen=True)
class HouseObject:
    """A piece of furniture. category is one of CATEGORIES for target objects, None for clutter.

    bbox_rc / bbox_xy: its footprint like Room's; room: the room index; height_m: its top;
    rgb / accent_rgb / trim_rgb: the colours (0-1) of its SURFACE_MAIN, SURFACE_ACCENT and
    SURFACE_TRIM parts (trim: the contents world only; None: the accent); facing: the side of
    the room whose wall its back is against ("N", "S", "E", "W"), "" when free-standing.
    """

    id: int
    kind: str
    category: str | None
    room: int
    bbox_rc: tuple[int, int, int, int]
    bbox_xy: tuple[float, float, float, float]
    height_m: float
    rgb: RGB
    accent_rgb: RGB
    trim_rgb: RGB | None = None
    facing: str = ""

    @property
    def center_xy(self) -> tuple[float, float]:
        x0, y0, x1, y1 = self.bbox_xy
        return ((x0 + x1) / 2.0, (y0 + y1) / 2.0)


@dataclass(eq=False)
class House:
    """A house on a 2.5D grid; every array is (H, W) in the OccupancyGrid frame.

    height float32 metres (top of what occupies the cell, 0 = floor); semantic int16 index into
    CATEGORIES of a target object's cells, -1 elsewhere; instance int32 object id (targets and
    clutter) or -1; room int16 room index of floor cells (doorways split at the wall's midline),
    -1 on walls, furniture keeps its room; surface uint8 SURFACE_* id. world: which of the
    looks' WORLDS it belongs to (the renderer textures the contents world's furniture).
    """

    seed: int | None
    resolution_m: float
    origin_xy: tuple[float, float]
    height: np.ndarray
    semantic: np.ndarray
    instance: np.ndarray
    room: np.ndarray
    surface: np.ndarray
    rooms: list[Room]
    doors: list[Door] = field(default_factory=list)
    objects: list[HouseObject] = field(default_factory=list)
    frame_rgb: RGB = (0.95, 0.95, 0.93)
    ceiling_rgb: RGB = (0.93, 0.93, 0.90)
    world: str = DEFAULT_WORLD
    #: Bumped on every change so that the renderer's cached tables stay in step.
    version: int = 0
    #: The renderer's lookup tables for this house (built on first use).
    render_cache: object = field(default=None, repr=False, compare=False)

    @property
    def shape(self) -> tuple[int, int]:
        return self.height.shape  # type: ignore[return-value]

    @property
    def area_m2(self) -> float:
        """Floor area of the rooms (m2), doorways not counted."""
        return float(sum(r.area_m2 for r in self.rooms))

    def rect_xy(self, bbox_rc: tuple[int, int, int, int]) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) metres of a (row0, col0, row1, col1) cell box."""
        r0, c0, r1, c1 = bbox_rc
        ox, oy = self.origin_xy
        res = self.resolution_m
        return (ox + c0 * res, oy + r0 * res, ox + c1 * res, oy + r1 * res)

    def world_to_cell(self, x: float, y: float) -> tuple[int, int]:
        """(row, col) of the cell holding a world point (may lie off the grid)."""
        return (
            math.floor((y - self.origin_xy[1]) / self.resolution_m),
            math.floor((x - self.origin_xy[0]) / self.resolution_m),
        )

    def occupancy_grid(self) -> OccupancyGrid:
        """Ground truth as an OccupancyGrid: 100 where anything stands (height > 0), 0 else."""
        data = np.where(self.height > 0, 100, 0).astype(np.int8)
        return OccupancyGrid(data, self.resolution_m, self.origin_xy)

    def target_objects(self) -> list[HouseObject]:
        """The objects of the 5 target categories."""
        return [o for o in self.objects if o.category is not None]

    def append_object(
        self,
        kind: str,
        category: str | None,
        room: int,
        bbox_rc: tuple[int, int, int, int],
        height_m: float,
        colours: tuple[RGB, RGB] | tuple[RGB, RGB, RGB],
        facing: str = "",
    ) -> HouseObject:
        """Add the HouseObject of the next id over the bbox_rc cells (the caller paints them
        with that id) and return it; colours: (main, accent) or (main, accent, trim)."""
        rgb, accent_rgb, *trim = colours
        obj = HouseObject(
            id=len(self.objects),
            kind=kind,
            category=category,
            room=room,
            bbox_rc=bbox_rc,
            bbox_xy=self.rect_xy(bbox_rc),
            height_m=height_m,
            rgb=rgb,
            accent_rgb=accent_rgb,
            trim_rgb=trim[0] if trim else None,
            facing=facing,
        )
        self.objects.append(obj)
        return obj

    def categories_present(self) -> list[str]:
        """Target categories with at least one instance, in CATEGORIES order."""
        present = {o.category for o in self.objects}
        return [c for c in CATEGORIES if c in present]

    @classmethod
    def blank(
        cls,
        shape: tuple[int, int],
        resolution_m: float,
        origin_xy: tuple[float, float] = (0.0, 0.0),
        seed: int | None = None,
    ) -> House:
        """An all-floor grid with no rooms, walls or objects, to build a house on."""
        return cls(
            seed=seed,
            resolution_m=resolution_m,
            origin_xy=origin_xy,
            height=np.zeros(shape, np.float32),
            semantic=np.full(shape, -1, np.int16),
            instance=np.full(shape, -1, np.int32),
            room=np.full(shape, -1, np.int16),
            surface=np.full(shape, SURFACE_FLOOR, np.uint8),
            rooms=[],
        )

    # -- test constructors -------------------------------------------------------------------

    @classmethod
    def empty_room(
        cls,
        width_m: float,
        depth_m: float,
        resolution_m: float = 0.05,
        wall_m: float = 0.1,
        kind: str = "living",
    ) -> House:
        """One empty room whose floor spans x in [0, width_m], y in [0, depth_m] (metres).

        Walls wall_m thick and WALL_HEIGHT_M high surround it; a 0.2 m margin of outside lies
        beyond. For tests: distances to walls and objects are known exactly.
        """
        res = resolution_m
        w, d, t = round(width_m / res), round(depth_m / res), max(1, round(wall_m / res))
        pad = t + max(1, round(0.2 / res))
        shape = (d + 2 * pad, w + 2 * pad)
        house = cls.blank(shape, res, (-pad * res, -pad * res))
        house.height[pad - t : pad + d + t, pad - t : pad + w + t] = WALL_HEIGHT_M
        house.surface[pad - t : pad + d + t, pad - t : pad + w + t] = SURFACE_WALL
        house.height[pad : pad + d, pad : pad + w] = 0.0
        house.surface[pad : pad + d, pad : pad + w] = SURFACE_FLOOR
        house.room[pad : pad + d, pad : pad + w] = 0
        bbox = (pad, pad, pad + d, pad + w)
        look = room_look(np.random.default_rng(0), kind, house_tints(np.random.default_rng(0)))
        house.rooms.append(Room(0, kind, "", bbox, house.rect_xy(bbox), look))
        return house

    def add_object(
        self,
        kind: str,
        bbox_xy: tuple[float, float, float, float],
        height_m: float | None = None,
        category: str | None = None,
        facing: str = "",
    ) -> HouseObject:
        """Add a box of furniture over (x0, y0, x1, y1) metres, snapped to cells; returns it.

        category defaults to kind when kind is a target category (CATEGORIES), else None;
        height_m defaults to KIND_HEIGHT_M[kind]. In the contents world the piece is built
        from its kind's parts (furniture_shapes.detail_parts, its back to the facing side, ""
        when free-standing; height_m is then not used), its trim in its accent colour.
        """
        if category is None and kind in CATEGORIES:
            category = kind
        height = KIND_HEIGHT_M[kind] if height_m is None else height_m
        x0, y0, x1, y1 = bbox_xy
        ox, oy = self.origin_xy
        res = self.resolution_m
        c0, c1 = round((x0 - ox) / res), round((x1 - ox) / res)
        r0, r1 = round((y0 - oy) / res), round((y1 - oy) / res)
        bbox = (r0, c0, r1, c1)
        rooms = self.room[r0:r1, c0:c1]
        room = int(np.bincount(rooms[rooms >= 0]).argmax()) if (rooms >= 0).any() else -1
        parts = [((r0, c0, r1, c1), height, SURFACE_MAIN)]
        if self.world in CONTENTS_WORLDS:
            pieces = detail_parts(kind, Rect(c0, r0, c1, r1), facing, res)
            parts = [((p.y0, p.x0, p.y1, p.x1), h, surface) for p, h, surface in pieces]
        for cells, h, surface in parts:
            paint(self, cells, h, surface, len(self.objects), category)
        height = max(p[1] for p in parts)
        obj = self.append_object(kind, category, room, bbox, height, kind_rgb(kind), facing)
        self.version += 1
        return obj


def paint(
    house: House,
    bbox_rc: tuple[int, int, int, int],
    height_m: float,
    surface: int,
    object_id: int,
    category: str | None,
) -> None:
    """Stamp a box on the house's grids: its height, surface id, object id (-1: none) and
    category (None: not a target) over the (row0, col0, row1, col1) cells of bbox_rc."""
    r0, c0, r1, c1 = bbox_rc
    house.height[r0:r1, c0:c1] = height_m
    house.surface[r0:r1, c0:c1] = surface
    house.instance[r0:r1, c0:c1] = object_id
    house.semantic[r0:r1, c0:c1] = -1 if category is None else CATEGORIES.index(category)


def split_seeds(split: str, count: int) -> list[int]:
    """The first count house seeds of a split ("train", "val", "test", "video"); the splits'
    ranges are disjoint (train 1_000_000 + i, test 2_000_000 + i, video 3_000_000 + i,
    val 4_000_000 + i)."""
    if split not in SPLIT_BASES:
        raise ValueError(f"unknown split {split!r}; expected one of {sorted(SPLIT_BASES)}")
    if not 0 <= count <= 1_000_000:
        raise ValueError(f"count must be in [0, 1_000_000], got {count}")
    return [SPLIT_BASES[split] + i for i in range(count)]
