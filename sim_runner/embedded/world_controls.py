"""World controls: the same house, drawn differently, to ask what a value reads.

Each control turns a generated House into a new House with the same geometry (heights, rooms,
doors, objects, ids: so the same episodes, the same detections and the same geodesic distances)
and other colours; generation itself is untouched.

- ``paint-swap``: room looks permuted across room types, consistently within a house: every room
  of type A takes a look of type B's family (wall colour family, floor pattern), with B = s(A)
  for a derangement s of the room types drawn once per house from its seed (every bedroom, say,
  looks like a kitchen). A value that reads paint is misled; one that reads furniture is not.
  The swap goes by room type, whatever look the room had: under look noise a room's noisy look
  is replaced too. In the contents world, where walls and floors say nothing of the room, the
  control draws the house's wall and floor pools again (repaint): a value that reads paint
  there is misled all the same.
- ``recolour-target``: the episode's target drawn in another target kind's looks. Per episode,
  not per house: for an episode whose target is X, X's objects take the main and accent colours
  of RECOLOUR_AS[X] (the next class in class order, as the value control ``wrong-category``
  picks heads), and nothing else changes; the next episode in the same house recolours its own
  target. A value that finds X by its look loses it.

Helpers of the semantic checks live here too: ``remove_objects`` (the same house without some
objects: their cells become floor of their room) and ``repaint`` (paint-swap's house in either
world, the checks' paint counterfactual); ``random_paint`` (any walls and floors, from a given
random stream) serves perception pretraining.

The records of a run under a world control carry it in the method label, ``vlv@paint-swap``
(world_label), beside a value control's ``vlv+shuffled`` (``vlv+shuffled@paint-swap``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from client.vocabulary import CATEGORIES
from sim_runner.embedded.house import ROOM_TYPES, SURFACE_FLOOR, House, HouseObject
from sim_runner.embedded.looks import (
    CONTENTS_WORLDS,
    ContentsLooks,
    house_tints,
    kind_rgb,
    room_look,
)

WORLD_CONTROLS: tuple[str, ...] = ("paint-swap", "recolour-target")
#: eval --world-control's help.
WORLD_HELP = (
    "draw the houses differently, with the same geometry and episodes; recorded as "
    "method METHOD@CONTROL. paint-swap: each room type takes another type's looks (walls, "
    "floors), one swap per house (contents world: walls and floors drawn again); "
    "recolour-target: each episode's target drawn in another target class's colours"
)
#: The kind whose looks each target class is drawn in under ``recolour-target``.
RECOLOUR_AS: dict[str, str] = {
    c: CATEGORIES[(i + 1) % len(CATEGORIES)] for i, c in enumerate(CATEGORIES)
}
# The random stream of a house's paint swap: (seed, _PAINT_STREAM), apart from generation's.
_PAINT_STREAM = 0x5EED_0C01


def check_world_control(control: str | None) -> str | None:
    """control if it is one of WORLD_CONTROLS (or None); ValueError otherwise."""
    if control is not None and control not in WORLD_CONTROLS:
        raise ValueError(f"unknown world control {control!r}; expected one of {WORLD_CONTROLS}")
    return control


def world_label(method: str, control: str | None) -> str:
    """The records' method label of a method run under a world control (None: the method)."""
    return method if control is None else f"{method}@{check_world_control(control)}"


def base_method(label: str) -> str:
    """The method of a label, its world control dropped: ``vlv+shuffled@paint-swap`` ->
    ``vlv+shuffled``; ValueError for an unknown control."""
    method, sep, control = label.partition("@")
    if sep:
        check_world_control(control)
    return method


def room_type_derangement(seed: int | None, draw: int = 0) -> dict[str, str]:
    """The paint swap of a house seed: room type -> the type whose look it takes, no type
    keeping its own (a uniformly drawn derangement of ROOM_TYPES); draw > 0: another one."""
    words = [0 if seed is None else int(seed), _PAINT_STREAM]
    rng = np.random.default_rng(words if draw == 0 else [*words, check_paint_draw(draw)])
    types = list(ROOM_TYPES)
    while True:
        order = rng.permutation(len(types))
        if all(int(k) != i for i, k in enumerate(order)):
            return {t: types[int(k)] for t, k in zip(types, order)}


def _copy(house: House, **changes: object) -> House:
    """A new House: house's fields with changes, its own lists, no renderer cache."""
    fields = {
        "doors": list(house.doors),
        "objects": list(house.objects),
        "rooms": list(house.rooms),
        **changes,
        "render_cache": None,
        "version": house.version + 1,
    }
    return dataclasses.replace(house, **fields)


def _paint_stream(house: House, part: int, draw: int) -> list[int]:
    """The seed words of a control's random stream: draw 0 is the evaluation's paint-swap."""
    words = [0 if house.seed is None else int(house.seed), _PAINT_STREAM, part]
    return words if draw == 0 else [*words, check_paint_draw(draw)]


def check_paint_draw(draw: int) -> int:
    """draw if it is a whole number >= 0 (which repaint; 0: eval's paint-swap); else ValueError."""
    if isinstance(draw, bool) or not isinstance(draw, (int, np.integer)) or draw < 0:
        raise ValueError(f"paint draw must be a whole number >= 0, got {draw!r}")
    return int(draw)


def paint_swap(house: House, draw: int = 0) -> House:
    """The house with every room of type A in a look of type s(A) (room_type_derangement of
    its seed): looks drawn as generation draws them (that family, one tint per house, jittered
    per room), from the control's own random stream. Geometry arrays are shared, not copied.
    draw > 0: another swap and other looks, from a stream of their own (repainted twins)."""
    swap = room_type_derangement(house.seed, draw)
    rng = np.random.default_rng(_paint_stream(house, 1, draw))
    tints = house_tints(rng)
    rooms = [dataclasses.replace(r, look=room_look(rng, swap[r.kind], tints)) for r in house.rooms]
    return _copy(house, rooms=rooms)


def repaint(house: House, draw: int = 0) -> House:
    """The house with other walls and floors, furniture untouched: paint_swap in the classic
    world; in the contents world new wall and floor pools (ContentsLooks, from the control's
    own stream), each room taking one of each at random as generation does. draw: which
    repaint (0: the evaluation's paint-swap; each other number another paint of the house)."""
    if house.world not in CONTENTS_WORLDS:
        return paint_swap(house, draw)
    looks = ContentsLooks(np.random.default_rng(_paint_stream(house, 2, draw)))
    return _copy(house, rooms=[dataclasses.replace(r, look=looks.room_look()) for r in house.rooms])


def random_paint(house: House, rng: np.random.Generator) -> House:
    """The house with walls and floors drawn from rng, furniture untouched: a fresh pool of
    contents-world wall and floor looks (ContentsLooks), each room taking one of each, in
    either world. Perception pretraining renders a view again in such a house to learn what
    does not change with the paint."""
    looks = ContentsLooks(rng)
    return _copy(house, rooms=[dataclasses.replace(r, look=looks.room_look()) for r in house.rooms])


def recolour_target(house: House, category: str) -> House:
    """The house with the objects of category drawn in RECOLOUR_AS[category]'s colours: those
    of the house's first object of that class, else the class's base family (KIND_LOOK)."""
    if category not in CATEGORIES:
        raise ValueError(f"unknown category {category!r}; expected one of {CATEGORIES}")
    other = RECOLOUR_AS[category]
    donor = next((o for o in house.objects if o.category == other), None)
    if donor is not None:  # the contents world's pieces have a third colour, their trim
        rgb, accent, trim = donor.rgb, donor.accent_rgb, donor.trim_rgb
    else:
        (rgb, accent), trim = kind_rgb(other), None
    looks = {"rgb": rgb, "accent_rgb": accent, "trim_rgb": trim}
    objects: list[HouseObject] = [
        dataclasses.replace(o, **looks) if o.category == category else o for o in house.objects
    ]
    return _copy(house, objects=objects)


def remove_objects(house: House, object_ids: set[int] | frozenset[int]) -> House:
    """The house without these objects: their cells become floor (height 0, no instance or
    category) of the room they stand in, so a view shows the floor and whatever was behind
    them. The object list keeps them (ids index the renderer's palette)."""
    gone = np.isin(house.instance, np.fromiter(object_ids, np.int64, len(object_ids)))
    height, surface = house.height.copy(), house.surface.copy()
    instance, semantic = house.instance.copy(), house.semantic.copy()
    height[gone], surface[gone], instance[gone], semantic[gone] = 0.0, SURFACE_FLOOR, -1, -1
    return _copy(house, height=height, surface=surface, instance=instance, semantic=semantic)


def apply_world_control(house: House, control: str | None, draw: int = 0) -> House:
    """The house a simulator under control loads: repainted for ``paint-swap`` (repaint: the
    paint swap, or new wall and floor pools in the contents world; draw: which repaint); as it
    is otherwise (``recolour-target`` recolours per episode: recolour_target)."""
    return repaint(house, draw) if check_world_control(control) == "paint-swap" else house
