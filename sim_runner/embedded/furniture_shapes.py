"""Shapes of the contents world's furniture: each kind's height profile and parts.

The furnisher decides where a piece stands (its footprint, the same cells in both worlds, so a
seed's occupancy, episodes and geodesic distances do not depend on the world); detail_parts
then builds the piece inside that footprint from parts of their own height and surface: a
bed's headboard and pillows, a couch's back and arms, a chair's backrest, a toilet's tank, a
bath's sunken tub, a basin's tap, a television on its stand, a lamp on a nightstand, a
monitor on a desk.
Every cell of the footprint stays taller than the floor. Kinds not named keep one box; their
faces and tops get their looks from the renderer's textures (sim_runner.embedded.textures).
"""

from __future__ import annotations

from collections.abc import Callable

from sim_runner.embedded.layout import Rect

#: Surface ids of the house grid (sim_runner.embedded.house.SURFACE_*): main, accent, trim.
MAIN, ACCENT, TRIM = 3, 4, 5

Part = tuple[Rect, float, int]


class Footprint:
    """A footprint in its own frame: ``across`` runs along the wall its back is against (its
    side, "N", "S", "E" or "W"; "" for a free-standing piece, whose back is taken on its long
    side), ``depth`` away from that wall. Lengths are in cells of res metres."""

    def __init__(self, rect: Rect, side: str, res: float) -> None:
        if side not in ("N", "S", "E", "W"):
            side = "S" if rect.w >= rect.h else "W"
        self.rect, self.side, self.res = rect, side, res
        self.across = rect.w if side in "NS" else rect.h
        self.depth = rect.h if side in "NS" else rect.w

    def c(self, metres: float) -> int:
        """A length in whole cells (at least one)."""
        return max(1, round(metres / self.res))

    def box(self, a0: int, a1: int, d0: int, d1: int) -> Rect:
        """The cells across [a0, a1) and depth [d0, d1) from the back (clipped to the piece)."""
        a0, a1 = max(a0, 0), min(a1, self.across)
        d0, d1 = max(d0, 0), min(d1, self.depth)
        r = self.rect
        if self.side == "S":
            return Rect(r.x0 + a0, r.y0 + d0, r.x0 + a1, r.y0 + d1)
        if self.side == "N":
            return Rect(r.x0 + a0, r.y1 - d1, r.x0 + a1, r.y1 - d0)
        if self.side == "W":
            return Rect(r.x0 + d0, r.y0 + a0, r.x0 + d1, r.y0 + a1)
        return Rect(r.x1 - d1, r.y0 + a0, r.x1 - d0, r.y0 + a1)

    def centred(self, width: int, d0: int, d1: int) -> Rect:
        """A box width cells across, centred, at depth [d0, d1)."""
        a0 = (self.across - width) // 2
        return self.box(a0, a0 + width, d0, d1)


def _bed(f: Footprint) -> list[Part]:
    head = f.c(0.08)
    parts = [(f.rect, 0.55, MAIN), (f.box(0, f.across, 0, head), 1.0, ACCENT)]
    pillow, margin, gap = f.c(0.35), f.c(0.1), f.c(0.1)
    if f.across >= f.c(1.3):  # a double bed: two pillows
        half = (f.across - gap) // 2
        for a0, a1 in ((margin, half), (f.across - half, f.across - margin)):
            parts.append((f.box(a0, a1, head, head + pillow), 0.66, TRIM))
    else:
        parts.append((f.box(margin, f.across - margin, head, head + pillow), 0.66, TRIM))
    return parts


def _seat(f: Footprint, back_m: float, back_h: float, arm_m: float, arm_h: float) -> list[Part]:
    """A seat with a backrest (back_m deep, back_h high) and arms (arm_m wide; 0: none)."""
    back = f.c(back_m)
    parts = [(f.rect, 0.45, MAIN), (f.box(0, f.across, 0, back), back_h, ACCENT)]
    if arm_m > 0:
        arm = f.c(arm_m)
        parts.append((f.box(0, arm, back, f.depth), arm_h, ACCENT))
        parts.append((f.box(f.across - arm, f.across, back, f.depth), arm_h, ACCENT))
    return parts


def _couch(f: Footprint) -> list[Part]:
    return _seat(f, 0.22, 0.85, 0.18, 0.62)


def _chair(f: Footprint) -> list[Part]:
    if min(f.across, f.depth) >= f.c(0.65):  # an armchair
        return _seat(f, 0.2, 0.9, 0.12, 0.62)
    return [(f.rect, 0.46, MAIN), (f.box(0, f.across, 0, f.c(0.08)), 0.92, ACCENT)]


def _toilet(f: Footprint) -> list[Part]:
    tank, corner = f.c(0.2), f.c(0.08)
    front = f.depth - f.c(0.12)
    return [
        (f.rect, 0.42, MAIN),
        (f.box(0, f.across, 0, tank), 0.78, ACCENT),
        (f.box(0, corner, front, f.depth), 0.3, MAIN),
        (f.box(f.across - corner, f.across, front, f.depth), 0.3, MAIN),
    ]


def _sink(f: Footprint) -> list[Part]:
    """A basin on a pedestal (drawn by its texture), a splashback and a tap."""
    return [
        (f.rect, 0.85, MAIN),
        (f.box(0, f.across, 0, 1), 1.05, ACCENT),
        (f.centred(f.c(0.05), 1, 1 + f.c(0.1)), 0.97, TRIM),
    ]


def _bathtub(f: Footprint) -> list[Part]:
    rim = f.c(0.08)
    tub = f.box(rim, f.across - rim, rim, f.depth - rim)
    return [(f.rect, 0.58, MAIN), (tub, 0.3, TRIM)]


def _tv_stand(f: Footprint) -> list[Part]:
    screen = f.centred(round(0.76 * f.across), 0, 1)
    return [(f.rect, 0.5, MAIN), (screen, 1.15, TRIM)]


def _desk(f: Footprint) -> list[Part]:
    return [(f.rect, 0.75, MAIN), (f.centred(f.c(0.5), 1, 2), 1.1, TRIM)]


def _nightstand(f: Footprint) -> list[Part]:
    lamp = f.c(0.15)
    d0 = (f.depth - lamp) // 2
    return [(f.rect, 0.55, MAIN), (f.centred(lamp, d0, d0 + lamp), 0.95, TRIM)]


def _counter(f: Footprint) -> list[Part]:
    return [(f.rect, 0.9, MAIN), (f.box(0, f.across, 0, 1), 0.97, ACCENT)]


def _box(height_m: float) -> Callable[[Footprint], list[Part]]:
    return lambda f: [(f.rect, height_m, MAIN)]


_SHAPES: dict[str, Callable[[Footprint], list[Part]]] = {
    "bed": _bed,
    "couch": _couch,
    "chair": _chair,
    "toilet": _toilet,
    "sink": _sink,
    "bathtub": _bathtub,
    "tv_stand": _tv_stand,
    "desk": _desk,
    "nightstand": _nightstand,
    "counter": _counter,
    "dining_table": _box(0.75),
    "coffee_table": _box(0.42),
    "island": _box(0.9),
    "wardrobe": _box(2.0),
    "dresser": _box(1.0),
    "bookshelf": _box(1.8),
    "fridge": _box(1.8),
    "shower": _box(2.0),
    "sideboard": _box(0.85),
    "cabinet": _box(1.0),
}


def detail_parts(kind: str, rect: Rect, side: str, res: float) -> list[Part]:
    """The parts (cells, top height m, surface id) of a kind's piece over the footprint rect,
    its back against side ("" when free-standing). Later parts are painted over earlier ones;
    the first covers the whole footprint."""
    return _SHAPES[kind](Footprint(rect, side, res))
