"""Procedural houses for the embedded simulator: typed rooms, walls, doors and furniture.

A house is a 2.5D grid at ``resolution_m`` (0.05 m by default): every cell holds the top height
of what stands on it (0 = floor, 2.5 m = wall), the target category and object id of a target
object there, its room, and a surface id the renderer colours. Arrays follow the OccupancyGrid
convention of client/grid.py: row 0 is the lowest y, cell (i, j) has its centre at
x = origin_x + (j + 0.5) res, y = origin_y + (i + 0.5) res.

Layouts are zoned like real homes: a public wing (living room, kitchen beside the dining room,
often open-plan, usually an entry) and one or two private wings of bedrooms and bathrooms off
hallways, with bathrooms beside bedrooms or hallways. The plan is grown room by room from the
living room, then rotated or mirrored, so wings point every way. Everything is drawn from one
numpy Generator per (seed, attempt), so a seed always gives the same house.
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from client.grid import OccupancyGrid
from service.categories import CATEGORIES
from service.planning import inflation_kernel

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

#: Floor patterns, by the id in RoomLook.floor_pattern_id.
FLOOR_PATTERNS = ("planks", "tiles", "checker", "carpet")

SPLIT_BASES = {"train": 1_000_000, "test": 2_000_000, "video": 3_000_000}

# Wall colour families (hue degrees, saturation range, value range) per room type.
_WALL_FAMILY = {
    "bedroom": (215.0, (0.40, 0.60), (0.70, 0.85)),
    "bathroom": (178.0, (0.45, 0.65), (0.70, 0.85)),
    "kitchen": (55.0, (0.50, 0.70), (0.75, 0.88)),
    "dining": (25.0, (0.50, 0.70), (0.75, 0.88)),
    "living": (118.0, (0.35, 0.55), (0.60, 0.78)),
    "hallway": (295.0, (0.30, 0.50), (0.65, 0.80)),
}

# Furniture: (main HSV, accent HSV); hue in degrees. Target categories get distinct families so
# they are recognisable: red beds, white toilets, violet couches, walnut tables, black chairs.
_KIND_LOOK: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "bed": ((355.0, 0.75, 0.72), (40.0, 0.05, 0.95)),
    "toilet": ((200.0, 0.02, 0.97), (200.0, 0.06, 0.84)),
    "couch": ((268.0, 0.55, 0.50), (268.0, 0.60, 0.36)),
    "dining_table": ((20.0, 0.65, 0.36), (20.0, 0.65, 0.30)),
    "chair": ((30.0, 0.35, 0.18), (30.0, 0.35, 0.11)),
    "wardrobe": ((35.0, 0.30, 0.78), (35.0, 0.30, 0.70)),
    "nightstand": ((30.0, 0.45, 0.55), (30.0, 0.45, 0.50)),
    "desk": ((35.0, 0.30, 0.70), (35.0, 0.30, 0.62)),
    "dresser": ((28.0, 0.40, 0.60), (28.0, 0.40, 0.55)),
    "counter": ((0.0, 0.02, 0.88), (0.0, 0.0, 0.45)),
    "fridge": ((210.0, 0.04, 0.80), (210.0, 0.04, 0.70)),
    "island": ((0.0, 0.0, 0.45), (0.0, 0.0, 0.40)),
    "sink": ((0.0, 0.0, 0.92), (0.0, 0.0, 0.85)),
    "bathtub": ((190.0, 0.06, 0.93), (190.0, 0.06, 0.86)),
    "shower": ((190.0, 0.15, 0.80), (190.0, 0.15, 0.72)),
    "tv_stand": ((0.0, 0.0, 0.30), (0.0, 0.0, 0.08)),
    "coffee_table": ((35.0, 0.40, 0.62), (35.0, 0.40, 0.55)),
    "bookshelf": ((25.0, 0.55, 0.42), (25.0, 0.55, 0.36)),
    "sideboard": ((35.0, 0.35, 0.66), (35.0, 0.35, 0.60)),
    "cabinet": ((0.0, 0.0, 0.62), (0.0, 0.0, 0.55)),
}
KINDS: tuple[str, ...] = tuple(_KIND_LOOK)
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

RGB = tuple[float, float, float]


def _hsv(h_deg: float, s: float, v: float) -> RGB:
    r, g, b = colorsys.hsv_to_rgb((h_deg / 360.0) % 1.0, min(max(s, 0.0), 1.0), min(max(v, 0), 1))
    return (r, g, b)


@dataclass(frozen=True)
class RoomLook:
    """How a room looks: wall colour and floor pattern (colours are RGB in 0-1).

    floor_pattern_id indexes FLOOR_PATTERNS; floor_scale_m is the tile, square or plank width;
    floor_axis 0 runs planks along x, 1 along y.
    """

    wall_rgb: RGB
    floor_pattern_id: int
    floor_rgb: RGB
    floor_rgb2: RGB
    floor_scale_m: float
    floor_axis: int = 0


@dataclass(frozen=True)
class Room:
    """A rectangular room. bbox_rc = (row0, col0, row1, col1) half-open cells of its floor;
    bbox_xy = (x0, y0, x1, y1) metres. tag refines the kind: "entry", "master", "ensuite",
    "powder", "eat-in" or ""."""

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
    rgb / accent_rgb: its colours (0-1).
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
    -1 on walls, furniture keeps its room; surface uint8 SURFACE_* id.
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
        look = _room_look(np.random.default_rng(0), kind, _house_tints(np.random.default_rng(0)))
        house.rooms.append(Room(0, kind, "", bbox, house.rect_xy(bbox), look))
        return house

    def add_object(
        self,
        kind: str,
        bbox_xy: tuple[float, float, float, float],
        height_m: float | None = None,
        category: str | None = None,
    ) -> HouseObject:
        """Add a box of furniture over (x0, y0, x1, y1) metres, snapped to cells; returns it.

        category defaults to kind when kind is a target category (CATEGORIES), else None;
        height_m defaults to KIND_HEIGHT_M[kind].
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
        main, accent = _KIND_LOOK[kind]
        obj = HouseObject(
            id=len(self.objects),
            kind=kind,
            category=category,
            room=room,
            bbox_rc=bbox,
            bbox_xy=self.rect_xy(bbox),
            height_m=height,
            rgb=_hsv(*main),
            accent_rgb=_hsv(*accent),
        )
        _paint(self, bbox, height, SURFACE_MAIN, obj.id, category)
        self.objects.append(obj)
        self.version += 1
        return obj


def _paint(
    house: House,
    bbox_rc: tuple[int, int, int, int],
    height_m: float,
    surface: int,
    object_id: int,
    category: str | None,
) -> None:
    r0, c0, r1, c1 = bbox_rc
    house.height[r0:r1, c0:c1] = height_m
    house.surface[r0:r1, c0:c1] = surface
    house.instance[r0:r1, c0:c1] = object_id
    house.semantic[r0:r1, c0:c1] = -1 if category is None else CATEGORIES.index(category)


def split_seeds(split: str, count: int) -> list[int]:
    """The first count house seeds of a split ("train", "test", "video"); the splits' ranges
    are disjoint (1_000_000 + i, 2_000_000 + i, 3_000_000 + i)."""
    if split not in SPLIT_BASES:
        raise ValueError(f"unknown split {split!r}; expected one of {sorted(SPLIT_BASES)}")
    if not 0 <= count <= 1_000_000:
        raise ValueError(f"count must be in [0, 1_000_000], got {count}")
    return [SPLIT_BASES[split] + i for i in range(count)]


def generate_house(seed: int, resolution_m: float = 0.05) -> House:
    """The house of a seed: deterministic, 5-12 rooms, 60-250 m2, navigable space connected.

    The same (seed, resolution_m) always gives the same house; another resolution gives a
    similar but not identical one (sizes are rounded to cells).

    Tries successive attempts of the same seed until one passes every check (a layout with
    the right room counts and area, furniture that leaves each room connected, every target
    reachable by an agent of DESIGN_AGENT_RADIUS_M).
    """
    for attempt in range(200):
        rng = np.random.default_rng([seed, attempt])
        house = _attempt(seed, rng, resolution_m)
        if house is not None:
            return house
    raise RuntimeError(f"no valid house for seed {seed} in 200 attempts")


# ---- layout: rooms as rectangles of cells --------------------------------------------------


@dataclass(frozen=True)
class _Rect:
    """Half-open cell rectangle: columns x0..x1, rows y0..y1."""

    x0: int
    y0: int
    x1: int
    y1: int

    @property
    def w(self) -> int:
        return self.x1 - self.x0

    @property
    def h(self) -> int:
        return self.y1 - self.y0

    def span(self, side: str) -> tuple[int, int]:
        """The extent along a side: x for N/S, y for E/W."""
        return (self.x0, self.x1) if side in "NS" else (self.y0, self.y1)


_OPPOSITE = {"N": "S", "S": "N", "E": "W", "W": "E"}


def _beside(p: _Rect, side: str, start: int, along: int, depth: int, t: int) -> _Rect:
    """A rectangle on the given side of p, one wall (t cells) away."""
    if side == "N":
        return _Rect(start, p.y1 + t, start + along, p.y1 + t + depth)
    if side == "S":
        return _Rect(start, p.y0 - t - depth, start + along, p.y0 - t)
    if side == "E":
        return _Rect(p.x1 + t, start, p.x1 + t + depth, start + along)
    return _Rect(p.x0 - t - depth, start, p.x0 - t, start + along)


def _shared_wall(a: _Rect, b: _Rect, t: int) -> tuple[str, int, int, int, int] | None:
    """(axis, gap0, gap1, lo, hi) when a and b are one wall apart: the wall's cells run from
    gap0 to gap1 across axis ("x": columns, "y": rows) and from lo to hi along it."""
    if b.x0 - a.x1 == t or a.x0 - b.x1 == t:
        lo, hi = max(a.y0, b.y0), min(a.y1, b.y1)
        g0 = a.x1 if b.x0 - a.x1 == t else b.x1
        return ("x", g0, g0 + t, lo, hi) if hi > lo else None
    if b.y0 - a.y1 == t or a.y0 - b.y1 == t:
        lo, hi = max(a.x0, b.x0), min(a.x1, b.x1)
        g0 = a.y1 if b.y0 - a.y1 == t else b.y1
        return ("y", g0, g0 + t, lo, hi) if hi > lo else None
    return None


class _Layout:
    """Grows a zoned floor plan: public wing first, then private wings off hallways."""

    def __init__(self, rng: np.random.Generator, res: float):
        self.rng = rng
        self.res = res
        self.t = max(1, round(rng.uniform(0.1, 0.15) / res))  # wall thickness, cells
        self.frame = max(1, round(0.1 / res))  # door frame width, cells
        self.door_need = self.c(0.9) + 2 * self.frame  # shared wall needed for a door
        self.max_extent = self.c(24.0)
        # Homes differ in size as a whole: every room (not hallway widths, not doors) scales.
        self.scale = rng.uniform(0.9, 1.25)
        self.rects: list[_Rect] = []
        self.kinds: list[str] = []
        self.tags: list[str] = []
        self.parent_side: list[str | None] = []  # side of the parent a room was attached on
        self.links: list[tuple[int, int, str]] = []  # (a, b, "door" | "open")

    def c(self, metres: float) -> int:
        return max(1, round(metres / self.res))

    def u(self, lo: float, hi: float) -> int:
        return self.c(self.rng.uniform(lo, hi))

    def room_u(self, lo: float, hi: float) -> int:
        """A room dimension drawn from [lo, hi] metres at this home's scale, in cells."""
        return self.c(self.rng.uniform(lo, hi) * self.scale)

    def fits(self, r: _Rect) -> bool:
        """Whether a new room r keeps a wall's distance from every room, within the extent."""
        return self.fits_except(r, -1)

    def add(self, kind: str, rect: _Rect, tag: str = "", side: str | None = None) -> int:
        self.rects.append(rect)
        self.kinds.append(kind)
        self.tags.append(tag)
        self.parent_side.append(side)
        return len(self.rects) - 1

    def free_sides(self, i: int) -> list[str]:
        """Sides of room i not used by its own attachment."""
        side = self.parent_side[i]
        return [s for s in "NSEW" if side is None or s != _OPPOSITE[side]]

    def starts(self, parent: _Rect, side: str, along: int) -> list[int]:
        """Candidate starts along a side: aligned with either corner, centred, or random; all
        leave enough shared wall for a door."""
        a, b = parent.span(side)
        lo, hi = a - along + self.door_need, b - self.door_need
        if hi < lo:
            return []
        options = [a, b - along, (a + b - along) // 2, int(self.rng.integers(lo, hi + 1))]
        return [s for s in options if lo <= s <= hi]

    def attach(
        self,
        parent: int,
        kind: str,
        along_m: tuple[float, float],
        depth_m: tuple[float, float],
        sides: list[str] | None = None,
        link: str = "door",
        tag: str = "",
        tries: int = 24,
    ) -> int | None:
        """Place a room beside parent (random side, size and alignment) and link them."""
        sides = sides or self.free_sides(parent)
        for _ in range(tries):
            side = str(self.rng.choice(sides))
            size = self.u if kind == "hallway" else self.room_u
            along, depth = size(*along_m), size(*depth_m)
            starts = self.starts(self.rects[parent], side, along)
            if not starts:
                continue
            start = starts[int(self.rng.integers(len(starts)))]
            rect = _beside(self.rects[parent], side, start, along, depth, self.t)
            if self.fits(rect):
                i = self.add(kind, rect, tag, side)
                self.links.append((parent, i, link))
                return i
        return None

    # -- the wings ---------------------------------------------------------------------------

    def public_wing(self) -> list[int]:
        """Living, dining, kitchen, entry (and a powder room); returns the rooms a private
        wing may leave from. Either the living room is the heart of the plan (the entry
        hangs off it) or an entry hall is a hub between living, dining and bedrooms."""
        rng = self.rng
        entry = None
        if rng.random() < 0.4:
            entry = self.add("hallway", _Rect(0, 0, self.u(1.8, 2.8), self.u(2.6, 4.2)), "entry")
            living = self.attach(entry, "living", (4.2, 6.5), (3.8, 6.0))
            if living is None:
                return []
        else:
            living = self.add("living", _Rect(0, 0, self.room_u(4.2, 6.5), self.room_u(3.8, 6.0)))
        if rng.random() < 0.8:
            hub = entry if entry is not None and rng.random() < 0.6 else living
            link = "open" if hub == living and rng.random() < 0.25 else "door"
            dining = self.attach(hub, "dining", (3.0, 4.5), (3.0, 4.2), link=link)
            if dining is not None:
                link = "open" if rng.random() < 0.5 else "door"
                kitchen = self.attach(dining, "kitchen", (2.6, 4.0), (2.6, 3.8), link=link)
                if kitchen is None:
                    self.attach(living, "kitchen", (2.6, 4.0), (2.6, 3.8))
        if "kitchen" not in self.kinds:
            # No dining room (or none fitted): an eat-in kitchen holds the dining table.
            self.attach(living, "kitchen", (3.4, 4.5), (3.2, 4.2), tag="eat-in")
        if entry is None and rng.random() < 0.65:
            entry = self.attach(living, "hallway", (1.6, 2.6), (1.8, 3.0), tag="entry")
        if entry is not None and rng.random() < 0.4:
            self.attach(entry, "bathroom", (1.5, 1.9), (1.7, 2.2), tag="powder")
        hubs = [living] + [i for i, k in enumerate(self.kinds) if k == "dining"]
        return hubs + ([entry] if entry is not None else [])

    def private_wings(self, hubs: list[int]) -> None:
        """Bedrooms and bathrooms: off hallways (one or two wings, sometimes a T or L corridor)
        or, in small homes, straight off the public rooms."""
        rng = self.rng
        n_bed = int(rng.choice([1, 2, 3, 4], p=[0.12, 0.33, 0.38, 0.17]))
        n_bath = 1 + int(n_bed >= 3 and rng.random() < 0.5)
        queue = ["bedroom"] * n_bed + ["bathroom"] * n_bath
        rng.shuffle(queue)
        if queue[0] == "bathroom":  # a bedroom usually comes first in a wing
            queue.append(queue.pop(0))

        if n_bed <= 2 and rng.random() < 0.15:
            # A small home: the bedrooms and the bathroom open off the living room or entry.
            sitting = [h for h in hubs if self.kinds[h] != "dining"]
            for kind in queue:
                parent = sitting[int(rng.integers(len(sitting)))]
                self.attach(parent, kind, *_ROOM_SIZE[kind])
            return

        entry = [h for h in hubs if self.tags[h] == "entry"]
        first = entry[0] if entry and rng.random() < 0.7 else hubs[0]
        second_wing = n_bed >= 2 and rng.random() < 0.45
        split = len(queue) // 2 if second_wing else len(queue)
        rest = queue[split:]
        cross = bool(rest) and rng.random() < 0.5
        hall = self.hallway(first, queue[:split], keep_end=cross)
        if hall is None:
            return
        if rest:
            if cross:
                # A corridor across the end of the first one: a T or an L.
                cross = self.attach(
                    hall,
                    "hallway",
                    (3.0, 7.0),
                    (1.2, 1.6),
                    sides=[self.parent_side[hall] or "N"],
                )
                if cross is not None:
                    self.fill(cross, rest)
            else:
                others = [h for h in hubs if h != first] or hubs
                self.hallway(others[int(rng.integers(len(others)))], rest)
        # The master bedroom (the largest) may have its own bathroom.
        beds = [i for i, k in enumerate(self.kinds) if k == "bedroom"]
        if len(beds) >= 2 and rng.random() < 0.45:
            master = max(beds, key=lambda i: self.rects[i].w * self.rects[i].h)
            self.tags[master] = "master"
            self.attach(master, "bathroom", (1.8, 2.5), (2.0, 2.8), tag="ensuite")

    def hallway(self, parent: int, queue: list[str], keep_end: bool = False) -> int | None:
        """A hallway off parent with the queued rooms along it (its far end left free when
        keep_end); the hallway's index."""
        hall = self.attach(parent, "hallway", (1.2, 1.6), (3.0, 8.0))
        if hall is not None:
            self.fill(hall, queue, skip=self.parent_side[hall] if keep_end else None)
        return hall

    def fill(self, hall: int, queue: list[str], skip: str | None = None) -> None:
        """Pack the queued rooms along the hallway's long sides from the end nearest its
        parent, cut the hallway back to a short way past its last door, then put one room
        at each free end but skip (consumes the queue)."""
        rng, t = self.rng, self.t
        rect = self.rects[hall]
        far = self.parent_side[hall]
        facing = _OPPOSITE[far] if far else None
        long_len = max(rect.w, rect.h)
        sides = [s for s in "NSEW" if s != facing]
        long = [s for s in sides if rect.span(s)[1] - rect.span(s)[0] == long_len]
        ends = [s for s in sides if s not in long]
        rng.shuffle(long)
        # Along a hallway leading away from its parent, rooms start at the parent's end.
        direction = (1 if far in "NE" else -1) if far in ends else int(rng.choice([-1, 1]))
        reached = []  # how far along the hallway each side room ends
        for side in long:
            a, b = rect.span(side)
            cursor = a if direction > 0 else b
            while queue:
                remaining = b - cursor if direction > 0 else cursor - a
                kind = queue[0]
                along_m, depth_m = _ROOM_SIZE[kind]
                along = min(self.room_u(*along_m), remaining)
                if remaining < self.door_need or along < self.c(along_m[0] - 0.2):
                    break
                start = cursor if direction > 0 else cursor - along
                for shrink in (1.0, 0.8):
                    depth = round(self.room_u(*depth_m) * shrink)
                    room = _beside(rect, side, start, along, depth, t)
                    if self.fits(room):
                        self.links.append((hall, self.add(kind, room, "", side), "door"))
                        queue.pop(0)
                        reached.append(start + along if direction > 0 else start)
                        cursor += direction * (along + t)
                        break
                else:
                    cursor += direction * self.c(0.5)
        if far in ends and reached:
            # No dead-end hallway much longer than its rooms (a short stub is fine).
            margin, shortest = self.u(0.0, 0.6), self.c(2.0)
            if far == "N":
                rect = _Rect(
                    rect.x0,
                    rect.y0,
                    rect.x1,
                    max(rect.y0 + shortest, min(rect.y1, max(reached) + margin)),
                )
            elif far == "S":
                rect = _Rect(
                    rect.x0,
                    min(rect.y1 - shortest, max(rect.y0, min(reached) - margin)),
                    rect.x1,
                    rect.y1,
                )
            elif far == "E":
                rect = _Rect(
                    rect.x0,
                    rect.y0,
                    max(rect.x0 + shortest, min(rect.x1, max(reached) + margin)),
                    rect.y1,
                )
            else:
                rect = _Rect(
                    min(rect.x1 - shortest, max(rect.x0, min(reached) - margin)),
                    rect.y0,
                    rect.x1,
                    rect.y1,
                )
            self.rects[hall] = rect
        for side in ends:
            if side != skip and queue:
                kind = queue[0]
                size = _END_ROOM_SIZE.get(kind, _ROOM_SIZE[kind])
                if self.attach(hall, kind, *size, sides=[side]) is not None:
                    queue.pop(0)

    def fits_except(self, r: _Rect, skip: int) -> bool:
        """Whether r keeps a wall's distance from every room but skip, within the extent."""
        t = self.t
        others = [o for k, o in enumerate(self.rects) if k != skip] + [r]
        for o in others[:-1]:
            if not (r.x0 >= o.x1 + t or o.x0 >= r.x1 + t or r.y0 >= o.y1 + t or o.y0 >= r.y1 + t):
                return False
        width = max(o.x1 for o in others) - min(o.x0 for o in others)
        height = max(o.y1 for o in others) - min(o.y0 for o in others)
        return width <= self.max_extent and height <= self.max_extent

    def compact(self) -> None:
        """Grow rooms by up to a metre to close small gaps and line up outer walls, so that
        the outline looks built rather than scattered (hallways keep their width)."""
        limit, t = self.c(1.0), self.t
        for _ in range(2):
            for i in range(len(self.rects)):
                if self.kinds[i] == "hallway":
                    continue
                cap = self.c(_MAX_SIDE_M[self.kinds[i]])
                for side in "NSEW":
                    r = self.rects[i]
                    sign = 1 if side in "NE" else -1
                    edge = _edge(r, side)
                    targets = set()
                    for j, o in enumerate(self.rects):
                        if j == i:
                            continue
                        targets.add(_edge(o, side))  # line up with its wall
                        targets.add(_edge(o, _OPPOSITE[side]) - sign * t)  # touch it
                    for target in sorted(targets, key=lambda v: -sign * v):
                        grow = sign * (target - edge)
                        if not 0 < grow <= limit:
                            continue
                        grown = _with_edge(r, side, target)
                        if max(grown.w, grown.h) <= cap and self.fits_except(grown, i):
                            self.rects[i] = grown
                            break

    def extra_doors(self) -> None:
        """A few more doors where rooms touch, as real plans have: kitchens often open onto a
        hall or the living room as well as the dining room; now and then a loop between
        public rooms."""
        linked = {frozenset(link[:2]) for link in self.links}

        def try_link(a: int, candidates: list[int]) -> None:
            for b in candidates:
                wall = _shared_wall(self.rects[a], self.rects[b], self.t)
                if wall and wall[4] - wall[3] >= self.door_need and {a, b} not in linked:
                    self.links.append((a, b, "door"))
                    return

        others = [i for i, k in enumerate(self.kinds) if k in ("living", "hallway", "dining")]
        for kitchen in (i for i, k in enumerate(self.kinds) if k == "kitchen"):
            if self.rng.random() < 0.4:
                try_link(kitchen, others)
        if self.rng.random() < 0.15:
            public = [i for i, k in enumerate(self.kinds) if k in ("living", "dining")]
            public += [i for i, g in enumerate(self.tags) if g == "entry"]
            for a in public:
                try_link(a, [b for b in public if b > a])

    def transformed(self) -> list[_Rect]:
        """The rectangles rotated by a random multiple of 90 degrees, maybe mirrored, and moved
        to positive cells with a margin."""
        k, flip = int(self.rng.integers(4)), bool(self.rng.integers(2))
        out = []
        for r in self.rects:
            x0, y0, x1, y1 = r.x0, r.y0, r.x1, r.y1
            if flip:
                x0, x1 = -x1, -x0
            for _ in range(k):
                x0, y0, x1, y1 = -y1, x0, -y0, x1
            out.append(_Rect(x0, y0, x1, y1))
        pad = self.t + self.c(0.3)
        mx, my = min(r.x0 for r in out) - pad, min(r.y0 for r in out) - pad
        return [_Rect(r.x0 - mx, r.y0 - my, r.x1 - mx, r.y1 - my) for r in out]


# (along, depth) ranges in metres for rooms off a hallway, and at its end.
_ROOM_SIZE = {
    "bedroom": ((2.9, 4.2), (3.0, 4.4)),
    "bathroom": ((1.8, 2.6), (2.0, 2.9)),
}
_END_ROOM_SIZE = {"bedroom": ((3.2, 4.6), (3.2, 4.6))}
# The longest side compact() may grow a room to, metres.
_MAX_SIDE_M = {"bedroom": 6.0, "bathroom": 4.0, "kitchen": 5.8, "dining": 5.8, "living": 9.0}


def _chair_rect(table: _Rect, side: str, lo: int, s: int, gap: int) -> _Rect:
    """An s-cell chair gap cells off the given side of a table, starting at lo along it."""
    if side == "S":
        return _Rect(lo, table.y0 - gap - s, lo + s, table.y0 - gap)
    if side == "N":
        return _Rect(lo, table.y1 + gap, lo + s, table.y1 + gap + s)
    if side == "W":
        return _Rect(table.x0 - gap - s, lo, table.x0 - gap, lo + s)
    return _Rect(table.x1 + gap, lo, table.x1 + gap + s, lo + s)


def _edge(r: _Rect, side: str) -> int:
    return {"N": r.y1, "S": r.y0, "E": r.x1, "W": r.x0}[side]


def _with_edge(r: _Rect, side: str, value: int) -> _Rect:
    if side == "N":
        return _Rect(r.x0, r.y0, r.x1, value)
    if side == "S":
        return _Rect(r.x0, value, r.x1, r.y1)
    if side == "E":
        return _Rect(r.x0, r.y0, value, r.y1)
    return _Rect(value, r.y0, r.x1, r.y1)


# ---- looks -----------------------------------------------------------------------------------


def _house_tints(rng: np.random.Generator) -> dict[str, tuple[float, float, float]]:
    """Per-house wall tint of each room type: (hue, saturation, value)."""
    tints = {}
    for kind, (hue, s_range, v_range) in _WALL_FAMILY.items():
        tints[kind] = (hue + rng.uniform(-12, 12), rng.uniform(*s_range), rng.uniform(*v_range))
    return tints


def _room_look(
    rng: np.random.Generator, kind: str, tints: dict[str, tuple[float, float, float]]
) -> RoomLook:
    """A room's wall colour (its type's family, this house's tint) and floor pattern."""
    h, s, v = tints[kind]
    wall = _hsv(h + rng.uniform(-3, 3), s, v + rng.uniform(-0.03, 0.03))
    u = rng.uniform
    axis = int(rng.integers(2))
    if kind == "bedroom":  # wood planks
        wood = _hsv(u(22, 38), u(0.45, 0.6), u(0.45, 0.62))
        seam = tuple(0.55 * c for c in wood)
        return RoomLook(wall, 0, wood, seam, u(0.14, 0.2), axis)  # type: ignore[arg-type]
    if kind == "bathroom":  # small pale tiles, grey grout
        tile = _hsv(u(170, 210), u(0.03, 0.15), u(0.86, 0.96))
        return RoomLook(wall, 1, tile, _hsv(0, 0, u(0.45, 0.6)), u(0.15, 0.25), axis)
    if kind == "kitchen":  # checker
        hue = u(0, 360)
        dark, light = _hsv(hue, u(0, 0.2), u(0.15, 0.3)), _hsv(hue, u(0, 0.08), u(0.85, 0.95))
        return RoomLook(wall, 2, light, dark, u(0.3, 0.45), axis)
    if kind == "dining":  # large terracotta tiles
        tile = _hsv(u(12, 25), u(0.5, 0.65), u(0.55, 0.7))
        return RoomLook(wall, 1, tile, _hsv(40, 0.15, 0.85), u(0.4, 0.55), axis)
    if kind == "living":  # carpet
        carpet = _hsv(u(0, 360), u(0.1, 0.25), u(0.5, 0.65))
        return RoomLook(wall, 3, carpet, carpet, 0.05, axis)
    # hallway: big slate tiles
    tile = _hsv(u(200, 230), u(0.1, 0.2), u(0.38, 0.5))
    return RoomLook(wall, 1, tile, _hsv(0, 0, u(0.7, 0.8)), u(0.5, 0.7), axis)


# ---- rasterising and furnishing --------------------------------------------------------------


def _attempt(seed: int, rng: np.random.Generator, res: float) -> House | None:
    """One try at a house; None when it fails a check."""
    layout = _Layout(rng, res)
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

    tints = _house_tints(rng)
    for i, r in enumerate(rects):
        bbox = (r.y0, r.x0, r.y1, r.x1)
        look = _room_look(rng, kinds[i], tints)
        house.rooms.append(Room(i, kinds[i], layout.tags[i], bbox, house.rect_xy(bbox), look))
    frame_v = rng.uniform(0.9, 1.0) if rng.random() < 0.6 else rng.uniform(0.2, 0.3)
    house.frame_rgb = _hsv(30, 0.1 if frame_v > 0.5 else 0.5, frame_v)
    house.ceiling_rgb = _hsv(40, rng.uniform(0.0, 0.06), rng.uniform(0.88, 0.95))

    for a, b, kind in layout.links:
        _carve(house, layout, rects, a, b, kind == "open")

    if not _Furnisher(house, rects, rng).furnish():
        return None
    if not _connected(house):
        return None
    return house


def _carve(house: House, layout: _Layout, rects: list[_Rect], a: int, b: int, open_plan: bool):
    """Cut a doorway (or remove the whole shared wall) between rooms a and b."""
    wall = _shared_wall(rects[a], rects[b], layout.t)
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


class _Furnisher:
    """Places furniture room by room, keeping door approaches clear and each room connected."""

    def __init__(self, house: House, rects: list[_Rect], rng: np.random.Generator):
        self.house = house
        self.rects = rects
        self.rng = rng
        self.res = house.resolution_m
        self.kernel = inflation_kernel(DESIGN_AGENT_RADIUS_M / self.res)
        self.reach = inflation_kernel((DESIGN_AGENT_RADIUS_M + TARGET_MARGIN_M) / self.res)
        self.clear = np.zeros(house.shape, bool)
        for door in house.doors:
            self._clearance(door)
        # Per-house colour of each furniture kind: its family, jittered.
        self.kind_hsv = {}
        for kind, (main, accent) in _KIND_LOOK.items():
            dh, ds, dv = rng.uniform(-10, 10), rng.uniform(-0.08, 0.08), rng.uniform(-0.06, 0.06)
            self.kind_hsv[kind] = (
                (main[0] + dh, main[1] + ds, main[2] + dv),
                (accent[0] + dh, accent[1] + ds, accent[2] + dv),
            )

    def c(self, metres: float) -> int:
        return max(1, round(metres / self.res))

    def u(self, lo: float, hi: float) -> int:
        return self.c(self.rng.uniform(lo, hi))

    def _clearance(self, door: Door) -> None:
        """Keep the approach to a doorway free of furniture on both sides."""
        r0, c0, r1, c1 = door.bbox_rc
        side = self.c(0.2)
        depth = self.c(0.6 if door.open_plan else 0.9)
        across_cols = (r1 - r0) > (c1 - c0)  # the doorway runs along rows: a wall in x
        for i in door.rooms:
            rect = self.rects[i]
            if across_cols:
                box = (r0 - side, c0 - depth, r1 + side, c1 + depth)
            else:
                box = (r0 - depth, c0 - side, r1 + depth, c1 + side)
            rr0, cc0 = max(box[0], rect.y0), max(box[1], rect.x0)
            rr1, cc1 = min(box[2], rect.y1), min(box[3], rect.x1)
            if rr1 > rr0 and cc1 > cc0:
                self.clear[rr0:rr1, cc0:cc1] = True

    # -- placing one object ------------------------------------------------------------------

    def place(
        self,
        ri: int,
        kind: str,
        parts: list[tuple[_Rect, float, int]],
        category: str | None = None,
    ) -> bool:
        """Put an object made of (rect, height_m, surface) parts into room ri, if it fits
        inside the room, on bare floor, off the door approaches, and leaves the room's
        navigable floor one piece (and a target reachable)."""
        h = self.house
        room = self.rects[ri]
        for rect, _, _ in parts:
            if rect.x0 < room.x0 or rect.y0 < room.y0 or rect.x1 > room.x1 or rect.y1 > room.y1:
                return False
            if rect.w <= 0 or rect.h <= 0:
                return False
            sl = (slice(rect.y0, rect.y1), slice(rect.x0, rect.x1))
            if (h.height[sl] > 0).any() or self.clear[sl].any():
                return False
        oid = len(h.objects)
        for rect, height, surface in parts:
            _paint(h, (rect.y0, rect.x0, rect.y1, rect.x1), height, surface, oid, category)
        if not self._room_ok(ri, oid if category is not None else None):
            for rect, _, _ in parts:
                _paint(h, (rect.y0, rect.x0, rect.y1, rect.x1), 0.0, SURFACE_FLOOR, -1, None)
            return False
        x0 = min(p[0].x0 for p in parts)
        y0 = min(p[0].y0 for p in parts)
        x1 = max(p[0].x1 for p in parts)
        y1 = max(p[0].y1 for p in parts)
        bbox = (y0, x0, y1, x1)
        main, accent = self.kind_hsv[kind]
        dv = self.rng.uniform(-0.03, 0.03)
        h.objects.append(
            HouseObject(
                id=oid,
                kind=kind,
                category=category,
                room=ri,
                bbox_rc=bbox,
                bbox_xy=h.rect_xy(bbox),
                height_m=max(p[1] for p in parts),
                rgb=_hsv(main[0], main[1], main[2] + dv),
                accent_rgb=_hsv(accent[0], accent[1], accent[2] + dv),
            )
        )
        return True

    def _room_ok(self, ri: int, target_id: int | None) -> bool:
        """One navigable piece in the room (doorways included), and every target in it (the
        new one, target_id, too) has navigable floor within reach of its footprint."""
        h = self.house
        room = self.rects[ri]
        m = self.kernel.shape[0] + self.c(0.4)
        r0, c0 = max(room.y0 - m, 0), max(room.x0 - m, 0)
        r1, c1 = min(room.y1 + m, h.shape[0]), min(room.x1 + m, h.shape[1])
        blocked = cv2.dilate((h.height[r0:r1, c0:c1] > 0).astype(np.uint8), self.kernel)
        free = (blocked == 0) & (h.room[r0:r1, c0:c1] == ri)
        n, _ = cv2.connectedComponents(free.astype(np.uint8), connectivity=4)
        if n != 2:
            return False
        targets = [o.id for o in h.objects if o.room == ri and o.category is not None]
        for oid in targets + ([] if target_id is None else [target_id]):
            near = cv2.dilate((h.instance[r0:r1, c0:c1] == oid).astype(np.uint8), self.reach)
            if not (near.astype(bool) & free).any():
                return False
        return True

    # -- geometry helpers --------------------------------------------------------------------

    def against(self, ri: int, side: str, along: int, depth: int, where: str = "any") -> _Rect:
        """A footprint flush against the room's wall on side; where: "any", "corner", "middle"."""
        room = self.rects[ri]
        a, b = room.span(side)
        if b - a < along:
            return _Rect(0, 0, 0, 0)
        if where == "corner":
            start = a if self.rng.random() < 0.5 else b - along
        elif where == "middle":
            mid = (a + b - along) // 2
            jitter = (b - a - along) // 4
            start = mid + int(self.rng.integers(-jitter, jitter + 1))
        else:
            start = int(self.rng.integers(a, b - along + 1))
        if side == "S":
            return _Rect(start, room.y0, start + along, room.y0 + depth)
        if side == "N":
            return _Rect(start, room.y1 - depth, start + along, room.y1)
        if side == "W":
            return _Rect(room.x0, start, room.x0 + depth, start + along)
        return _Rect(room.x1 - depth, start, room.x1, start + along)

    @staticmethod
    def strip(rect: _Rect, side: str, th: int) -> tuple[_Rect, _Rect]:
        """(the th-cell strip of rect along its side, the rest)."""
        x0, y0, x1, y1 = rect.x0, rect.y0, rect.x1, rect.y1
        if side == "S":
            return _Rect(x0, y0, x1, y0 + th), _Rect(x0, y0 + th, x1, y1)
        if side == "N":
            return _Rect(x0, y1 - th, x1, y1), _Rect(x0, y0, x1, y1 - th)
        if side == "W":
            return _Rect(x0, y0, x0 + th, y1), _Rect(x0 + th, y0, x1, y1)
        return _Rect(x1 - th, y0, x1, y1), _Rect(x0, y0, x1 - th, y1)

    def sides(self) -> list[str]:
        s = list("NSEW")
        self.rng.shuffle(s)
        return s

    def wall_item(
        self,
        ri: int,
        kind: str,
        along_m: tuple[float, float],
        depth_m: tuple[float, float],
        where: str = "any",
        back: tuple[float, float] | None = None,
        category: str | None = None,
        sides: list[str] | None = None,
        tries: int = 16,
        height_m: float | None = None,
    ) -> tuple[_Rect, str] | None:
        """An object against a wall; back = (strip depth m, height m) of an accent part at the
        wall side (headboard, backrest, tank); height_m of the main part (default: the kind's).
        Returns (footprint, side) when placed."""
        height = KIND_HEIGHT_M[kind] if height_m is None else height_m
        order = sides or self.sides()
        for k in range(tries):
            side = order[k % len(order)]
            rect = self.against(ri, side, self.u(*along_m), self.u(*depth_m), where)
            if rect.w <= 0:
                continue
            if back is None:
                parts = [(rect, height, SURFACE_MAIN)]
            else:
                strip, rest = self.strip(rect, side, self.c(back[0]))
                parts = [(strip, back[1], SURFACE_ACCENT), (rest, height, SURFACE_MAIN)]
            if self.place(ri, kind, parts, category):
                return rect, side
        return None

    def chair(self, ri: int, rect: _Rect, back_side: str) -> bool:
        """A chair with its backrest on back_side, placed at rect (already sized)."""
        strip, rest = self.strip(rect, back_side, self.c(0.1))
        parts = [(strip, KIND_HEIGHT_M["chair"], SURFACE_ACCENT), (rest, 0.45, SURFACE_MAIN)]
        return self.place(ri, "chair", parts, "chair")

    # -- rooms -------------------------------------------------------------------------------

    def furnish(self) -> bool:
        """Furnish every room; False when a bedroom gets no bed or a bathroom no toilet."""
        has_dining = any(r.kind == "dining" for r in self.house.rooms)
        for room in self.house.rooms:
            ri = room.index
            if room.kind == "bedroom" and not self.bedroom(ri):
                return False
            if room.kind == "bathroom" and not self.bathroom(ri):
                return False
            if room.kind == "kitchen":
                self.kitchen(ri, eat_in=not has_dining)
            elif room.kind == "dining":
                self.dining_table(ri)
                if self.rng.random() < 0.6:
                    self.wall_item(ri, "sideboard", (1.2, 1.6), (0.4, 0.5))
            elif room.kind == "living":
                self.living(ri)
            elif room.kind == "hallway":
                chance = 0.6 if room.tag == "entry" else 0.2
                if self.rng.random() < chance:
                    self.wall_item(ri, "cabinet", (0.8, 1.2), (0.35, 0.45), "corner")
        return True

    def bedroom(self, ri: int) -> bool:
        rect = self.rects[ri]
        double = min(rect.w, rect.h) >= self.c(3.2) and self.rng.random() < 0.75
        width = (1.4, 1.8) if double else (0.9, 1.1)
        bed = self.wall_item(
            ri, "bed", width, (1.95, 2.05), "middle", back=(0.1, 0.9), category="bed", tries=24
        )
        if bed is None:
            return False
        bed_rect, side = bed
        # Nightstands beside the headboard.
        for offset in (-1, 1):
            if self.rng.random() < 0.6:
                self.nightstand(ri, bed_rect, side, offset)
        if self.rng.random() < 0.8:
            self.wall_item(ri, "wardrobe", (1.2, 2.0), (0.55, 0.65), "corner")
        if self.rng.random() < 0.45:
            self.desk(ri)
        if self.rng.random() < 0.3:
            self.wall_item(ri, "dresser", (0.9, 1.2), (0.45, 0.5))
        return True

    def nightstand(self, ri: int, bed: _Rect, side: str, offset: int) -> None:
        s, gap = self.c(0.45), self.c(0.05)
        depth = self.c(0.4)
        if side in "NS":
            x0 = bed.x0 - gap - s if offset < 0 else bed.x1 + gap
            y0 = bed.y0 if side == "S" else bed.y1 - depth
            rect = _Rect(x0, y0, x0 + s, y0 + depth)
        else:
            y0 = bed.y0 - gap - s if offset < 0 else bed.y1 + gap
            x0 = bed.x0 if side == "W" else bed.x1 - depth
            rect = _Rect(x0, y0, x0 + depth, y0 + s)
        self.place(ri, "nightstand", [(rect, KIND_HEIGHT_M["nightstand"], SURFACE_MAIN)])

    def desk(self, ri: int) -> None:
        placed = self.wall_item(ri, "desk", (1.0, 1.4), (0.55, 0.65))
        if placed is None:
            return
        desk, side = placed
        s, gap = self.c(0.45), self.c(0.1)
        mid_x, mid_y = (desk.x0 + desk.x1 - s) // 2, (desk.y0 + desk.y1 - s) // 2
        if side == "S":
            rect = _Rect(mid_x, desk.y1 + gap, mid_x + s, desk.y1 + gap + s)
        elif side == "N":
            rect = _Rect(mid_x, desk.y0 - gap - s, mid_x + s, desk.y0 - gap)
        elif side == "W":
            rect = _Rect(desk.x1 + gap, mid_y, desk.x1 + gap + s, mid_y + s)
        else:
            rect = _Rect(desk.x0 - gap - s, mid_y, desk.x0 - gap, mid_y + s)
        self.chair(ri, rect, _OPPOSITE[side])

    def bathroom(self, ri: int) -> bool:
        toilet = self.wall_item(
            ri, "toilet", (0.4, 0.45), (0.65, 0.72), back=(0.2, 0.8), category="toilet", tries=32
        )
        if toilet is None:
            return False
        self.wall_item(ri, "sink", (0.6, 1.0), (0.45, 0.55), "corner")
        rect = self.rects[ri]
        if max(rect.w, rect.h) >= self.c(2.3) and self.rng.random() < 0.6:
            self.wall_item(ri, "bathtub", (1.6, 1.7), (0.72, 0.8), "corner")
        elif self.rng.random() < 0.6:
            self.wall_item(ri, "shower", (0.85, 0.95), (0.85, 0.95), "corner")
        return True

    def kitchen(self, ri: int, eat_in: bool) -> None:
        rect = self.rects[ri]
        placed = None
        for _ in range(8):
            side = self.sides()[0]
            a, b = rect.span(side)
            frac = self.rng.uniform(0.6, 1.0)
            placed = self.wall_item(
                ri, "counter", (frac * (b - a) * self.res,) * 2, (0.6, 0.6), "corner", sides=[side]
            )
            if placed:
                break
        if placed and self.rng.random() < 0.6:
            # The other leg of an L along a neighbouring wall.
            side = placed[1]
            for other in "EW" if side in "NS" else "NS":
                a, b = rect.span(other)
                length = self.rng.uniform(0.4, 0.8) * (b - a) * self.res
                if self.wall_item(
                    ri, "counter", (length, length), (0.6, 0.6), "corner", sides=[other]
                ):
                    break
        if self.rng.random() < 0.9:
            self.wall_item(ri, "fridge", (0.7, 0.75), (0.7, 0.75), "corner")
        # Somewhere to sit: the dining table of an eat-in kitchen, else a breakfast table,
        # stools at an island, or a small table against the wall.
        big = min(rect.w, rect.h) >= self.c(3.0)
        choice = self.rng.random()
        if eat_in:
            self.dining_table(ri)
        elif big and choice < 0.45:
            self.dining_table(ri, small=True)
        elif big and choice < 0.8:
            self.island(ri)
        elif choice < 0.6:
            self.bistro(ri)

    def island(self, ri: int) -> None:
        island = self.free_item(ri, "island", (1.2, 1.8), (0.8, 0.9))
        if island is None or self.rng.random() < 0.3:
            return
        s, gap = self.c(0.4), self.c(0.1)
        along_x = island.w >= island.h
        side = str(self.rng.choice(["S", "N"] if along_x else ["W", "E"]))
        length = island.w if along_x else island.h
        n = max(1, min(3, round(length * self.res / 0.6)))
        for k in range(n):
            lo = (island.x0 if along_x else island.y0) + (2 * k + 1) * length // (2 * n) - s // 2
            self.chair(ri, _chair_rect(island, side, lo, s, gap), side)

    def bistro(self, ri: int) -> None:
        """A small table against a wall with a chair or two in front of it."""
        placed = self.wall_item(ri, "dining_table", (0.7, 0.9), (0.6, 0.7), category="dining_table")
        if placed is None:
            return
        table, wall = placed
        s, gap = self.c(0.45), self.c(0.08)
        front = _OPPOSITE[wall]
        length = table.w if wall in "NS" else table.h
        n = 1 + int(length >= self.c(0.85) and self.rng.random() < 0.7)
        for k in range(n):
            lo = (table.x0 if wall in "NS" else table.y0) + (2 * k + 1) * length // (2 * n) - s // 2
            self.chair(ri, _chair_rect(table, front, lo, s, gap), front)

    def free_item(self, ri: int, kind: str, long_m, short_m, tries: int = 16) -> _Rect | None:
        """A free-standing object near the room's centre, its long side along the room's."""
        rect = self.rects[ri]
        for _ in range(tries):
            long, short = self.u(*long_m), self.u(*short_m)
            w, h = (long, short) if rect.w >= rect.h else (short, long)
            jx, jy = max((rect.w - w) // 6, 0), max((rect.h - h) // 6, 0)
            x0 = (rect.x0 + rect.x1 - w) // 2 + int(self.rng.integers(-jx, jx + 1))
            y0 = (rect.y0 + rect.y1 - h) // 2 + int(self.rng.integers(-jy, jy + 1))
            box = _Rect(x0, y0, x0 + w, y0 + h)
            cat = kind if kind in CATEGORIES else None
            if self.place(ri, kind, [(box, KIND_HEIGHT_M[kind], SURFACE_MAIN)], cat):
                return box
        return None

    def dining_table(self, ri: int, small: bool = False) -> None:
        long_m = (1.0, 1.3) if small else (1.4, 2.0)
        table = self.free_item(ri, "dining_table", long_m, (0.85, 1.0))
        if table is None:
            return
        s, gap = self.c(0.45), self.c(self.rng.uniform(0.05, 0.12))
        along_x = table.w >= table.h
        length = table.w if along_x else table.h
        n = max(1, min(3, round(length * self.res / 0.65)))
        for side in ("S", "N") if along_x else ("W", "E"):
            for k in range(n):
                centre = (table.x0 if along_x else table.y0) + (2 * k + 1) * length // (2 * n)
                self.chair(ri, _chair_rect(table, side, centre - s // 2, s, gap), side)
        for side in ("W", "E") if along_x else ("S", "N"):
            if self.rng.random() < 0.5:
                continue
            mid = ((table.y0 + table.y1) if along_x else (table.x0 + table.x1)) // 2 - s // 2
            self.chair(ri, _chair_rect(table, side, mid, s, gap), side)

    def living(self, ri: int) -> None:
        seat = {"back": (0.2, 0.9), "height_m": 0.45}
        couch = self.wall_item(
            ri, "couch", (1.8, 2.4), (0.85, 0.95), "middle", category="couch", **seat
        )
        if couch is not None:
            rect, side = couch
            self.coffee_table(ri, rect, side)
            self.wall_item(
                ri, "tv_stand", (1.2, 1.6), (0.4, 0.45), "middle", sides=[_OPPOSITE[side]]
            )
            if self.rng.random() < 0.25:
                others = [s for s in "NSEW" if s not in (side, _OPPOSITE[side])]
                self.wall_item(
                    ri, "couch", (1.6, 2.0), (0.85, 0.95), category="couch", sides=others, **seat
                )
        if self.rng.random() < 0.55:  # an armchair
            self.wall_item(ri, "chair", (0.75, 0.85), (0.75, 0.85), category="chair", **seat)
        if self.rng.random() < 0.5:
            self.wall_item(ri, "bookshelf", (0.8, 1.2), (0.3, 0.38), "corner")

    def coffee_table(self, ri: int, couch: _Rect, side: str) -> None:
        gap, depth = self.c(0.45), self.c(0.55)
        length = min(self.c(1.1), (couch.w if side in "NS" else couch.h) - self.c(0.4))
        if side in "NS":
            x0 = (couch.x0 + couch.x1 - length) // 2
            y0 = couch.y1 + gap if side == "S" else couch.y0 - gap - depth
            rect = _Rect(x0, y0, x0 + length, y0 + depth)
        else:
            y0 = (couch.y0 + couch.y1 - length) // 2
            x0 = couch.x1 + gap if side == "W" else couch.x0 - gap - depth
            rect = _Rect(x0, y0, x0 + depth, y0 + length)
        self.place(ri, "coffee_table", [(rect, KIND_HEIGHT_M["coffee_table"], SURFACE_MAIN)])
