"""Looks of the embedded houses: wall colour families, floor patterns, furniture colours.

The worlds (WORLDS) differ in their looks. In the classic world each room type has a wall
colour family (tinted once per house by house_tints, jittered per room by room_look) and a
floor pattern (FLOOR_PATTERNS: planks, tiles, checker, carpet), held in a RoomLook, and each
furniture kind (KINDS) has a main and an accent colour family (KIND_LOOK). In the contents
world (ContentsLooks) walls and floors come from one pool per house whatever the room's type,
and each kind's colours from one pool of materials shared by every kind: a room is told by its
furniture, and a piece of furniture by its shape and texture; the spare world looks the same
and furnishes its rooms with less certainty. Colours are RGB in 0-1, made from
HSV with the hue in degrees (hsv). Nothing here knows about grids.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass, replace

import numpy as np

#: The worlds of the embedded houses; "classic" is the default (see the module's docstring).
#: "spare" has the contents world's looks, and a room's type does not promise its target
#: (sim_runner.embedded.furnish: studies, bathrooms whose toilet is elsewhere, living rooms
#: without a couch).
WORLDS = ("classic", "contents", "spare")
DEFAULT_WORLD = "classic"
#: The worlds with the contents world's looks (ContentsLooks, textured furniture parts).
CONTENTS_WORLDS = ("contents", "spare")

#: Floor patterns, by the id in RoomLook.floor_pattern_id.
FLOOR_PATTERNS = ("planks", "tiles", "checker", "carpet")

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
KIND_LOOK: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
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
KINDS: tuple[str, ...] = tuple(KIND_LOOK)

RGB = tuple[float, float, float]


def hsv(h_deg: float, s: float, v: float) -> RGB:
    """RGB (0-1) of an HSV colour: hue in degrees (wrapped), s and v clipped to [0, 1]."""
    r, g, b = colorsys.hsv_to_rgb((h_deg / 360.0) % 1.0, min(max(s, 0.0), 1.0), min(max(v, 0), 1))
    return (r, g, b)


def kind_rgb(kind: str) -> tuple[RGB, RGB]:
    """The main and accent RGB of a furniture kind's own families (KIND_LOOK), unjittered."""
    main, accent = KIND_LOOK[kind]
    return hsv(*main), hsv(*accent)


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


def house_tints(rng: np.random.Generator) -> dict[str, tuple[float, float, float]]:
    """Per-house wall tint of each room type: (hue, saturation, value)."""
    tints = {}
    for kind, (hue, s_range, v_range) in _WALL_FAMILY.items():
        tints[kind] = (hue + rng.uniform(-12, 12), rng.uniform(*s_range), rng.uniform(*v_range))
    return tints


def room_look(
    rng: np.random.Generator, kind: str, tints: dict[str, tuple[float, float, float]]
) -> RoomLook:
    """A room's wall colour (its type's family, this house's tint) and floor pattern."""
    h, s, v = tints[kind]
    wall = hsv(h + rng.uniform(-3, 3), s, v + rng.uniform(-0.03, 0.03))
    u = rng.uniform
    axis = int(rng.integers(2))
    if kind == "bedroom":  # wood planks
        wood = hsv(u(22, 38), u(0.45, 0.6), u(0.45, 0.62))
        seam = tuple(0.55 * c for c in wood)
        return RoomLook(wall, 0, wood, seam, u(0.14, 0.2), axis)  # type: ignore[arg-type]
    if kind == "bathroom":  # small pale tiles, grey grout
        tile = hsv(u(170, 210), u(0.03, 0.15), u(0.86, 0.96))
        return RoomLook(wall, 1, tile, hsv(0, 0, u(0.45, 0.6)), u(0.15, 0.25), axis)
    if kind == "kitchen":  # checker
        hue = u(0, 360)
        dark, light = hsv(hue, u(0, 0.2), u(0.15, 0.3)), hsv(hue, u(0, 0.08), u(0.85, 0.95))
        return RoomLook(wall, 2, light, dark, u(0.3, 0.45), axis)
    if kind == "dining":  # large terracotta tiles
        tile = hsv(u(12, 25), u(0.5, 0.65), u(0.55, 0.7))
        return RoomLook(wall, 1, tile, hsv(40, 0.15, 0.85), u(0.4, 0.55), axis)
    if kind == "living":  # carpet
        carpet = hsv(u(0, 360), u(0.1, 0.25), u(0.5, 0.65))
        return RoomLook(wall, 3, carpet, carpet, 0.05, axis)
    # hallway: big slate tiles
    tile = hsv(u(200, 230), u(0.1, 0.2), u(0.38, 0.5))
    return RoomLook(wall, 1, tile, hsv(0, 0, u(0.7, 0.8)), u(0.5, 0.7), axis)


class LookNoise:
    """Rooms that take another type's look: each room, with probability ``p``, gets the look
    of a room type drawn uniformly (its own type included), from a random stream of its own, so
    the house's other draws (layout, furniture) do not depend on ``p``."""

    def __init__(self, p: float, rng: np.random.Generator) -> None:
        self.p, self.rng = float(p), rng

    def swap(
        self, look: RoomLook, kind: str, tints: dict[str, tuple[float, float, float]]
    ) -> RoomLook:
        """look, or with probability p a random type's look (this house's tint of it)."""
        if self.p <= 0.0:
            return look
        swapped = self.rng.random() < self.p
        other = str(self.rng.choice(list(_WALL_FAMILY)))
        if not swapped or other == kind:
            return look
        return room_look(self.rng, other, tints)


def check_world(world: str) -> str:
    """world if it is one of WORLDS, else ValueError."""
    if world not in WORLDS:
        raise ValueError(f"unknown world {world!r}; expected one of {WORLDS}")
    return world


# Materials of the contents world's furniture, every kind drawing from all of them: (hue range
# in degrees, saturation range, value range).
_MATERIALS = (
    ((22.0, 40.0), (0.30, 0.50), (0.60, 0.82)),  # light wood
    ((12.0, 32.0), (0.45, 0.70), (0.22, 0.45)),  # dark wood
    ((0.0, 360.0), (0.00, 0.05), (0.85, 0.97)),  # white
    ((0.0, 360.0), (0.00, 0.08), (0.35, 0.70)),  # grey
    ((0.0, 360.0), (0.00, 0.10), (0.08, 0.22)),  # black
    ((0.0, 360.0), (0.30, 0.70), (0.30, 0.75)),  # dyed fabric, painted wood
    ((0.0, 360.0), (0.12, 0.35), (0.70, 0.90)),  # pastel
)
#: Wall and floor looks a contents house draws its rooms' from.
POOL_WALLS = 3
POOL_FLOORS = 3


def material(rng: np.random.Generator) -> tuple[float, float, float]:
    """An HSV colour (hue in degrees) of a random material of the contents world."""
    hue, sat, val = _MATERIALS[int(rng.integers(len(_MATERIALS)))]
    return (rng.uniform(*hue), rng.uniform(*sat), rng.uniform(*val))


def pooled_floor(rng: np.random.Generator, wall: RGB) -> RoomLook:
    """A floor of any pattern and colour, under a given wall colour (the contents world)."""
    u = rng.uniform
    pattern = int(rng.integers(len(FLOOR_PATTERNS)))
    axis = int(rng.integers(2))
    if pattern == 0:  # wood planks
        wood = hsv(u(15, 42), u(0.25, 0.65), u(0.3, 0.75))
        seam = tuple(0.55 * c for c in wood)
        return RoomLook(wall, 0, wood, seam, u(0.12, 0.22), axis)  # type: ignore[arg-type]
    if pattern == 1:  # tiles, any colour, grey or pale grout
        tile = hsv(u(0, 360), u(0.0, 0.5), u(0.4, 0.95))
        return RoomLook(wall, 1, tile, hsv(0, 0, u(0.35, 0.85)), u(0.15, 0.7), axis)
    if pattern == 2:  # checker
        hue = u(0, 360)
        dark, light = hsv(hue, u(0, 0.3), u(0.12, 0.35)), hsv(hue, u(0, 0.12), u(0.75, 0.95))
        return RoomLook(wall, 2, light, dark, u(0.25, 0.5), axis)
    carpet = hsv(u(0, 360), u(0.05, 0.35), u(0.35, 0.75))
    return RoomLook(wall, 3, carpet, carpet, 0.05, axis)


class ContentsLooks:
    """The looks of one house of the contents world, drawn from a stream of their own.

    Walls: POOL_WALLS paint colours of any hue; floors: POOL_FLOORS floors of any pattern; each
    room takes one of each at random, whatever its type. Furniture: each kind's main, accent and
    trim colours are drawn (per house) from the materials every kind shares (material).
    """

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        u = rng.uniform
        self.walls = [hsv(u(0, 360), u(0.05, 0.55), u(0.55, 0.9)) for _ in range(POOL_WALLS)]
        self.floors = [pooled_floor(rng, self.walls[0]) for _ in range(POOL_FLOORS)]
        self.kinds = {kind: (material(rng), material(rng), material(rng)) for kind in KINDS}

    def room_look(self) -> RoomLook:
        """A room's look: a wall and a floor of the house's pools (the room type plays no part)."""
        wall = self.walls[int(self.rng.integers(POOL_WALLS))]
        floor = self.floors[int(self.rng.integers(POOL_FLOORS))]
        v = self.rng.uniform(-0.03, 0.03)
        wall = tuple(min(max(c * (1.0 + v), 0.0), 1.0) for c in wall)
        return replace(floor, wall_rgb=wall)

    def object_colours(self, kind: str) -> tuple[RGB, RGB, RGB]:
        """(main, accent, trim) RGB of one object of a kind: the house's, its value jittered."""
        dv = self.rng.uniform(-0.04, 0.04)
        return tuple(hsv(h, s, v + dv) for h, s, v in self.kinds[kind])  # type: ignore[return-value]
