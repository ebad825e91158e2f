"""Furnishing of the embedded houses: furniture placed room by room on the house grid.

Furnisher puts each room's furniture (by room type: beds and nightstands, toilets and baths,
counters and tables with chairs, couches...) against walls or free-standing, off the door
approaches, keeping each room's navigable floor one piece and every target object reachable by
an agent of DESIGN_AGENT_RADIUS_M. Each house jitters the colour families of the kinds. In
the contents world (given its ContentsLooks) a piece takes the same footprint but is built from
the parts of its kind (sim_runner.embedded.furniture_shapes) in colours of the shared pool.
"""

from __future__ import annotations

import cv2
import numpy as np

from client.vocabulary import CATEGORIES
from service.planning import inflation_kernel
from sim_runner.embedded.furniture_shapes import detail_parts
from sim_runner.embedded.house import (
    DESIGN_AGENT_RADIUS_M,
    KIND_HEIGHT_M,
    SURFACE_ACCENT,
    SURFACE_FLOOR,
    SURFACE_MAIN,
    TARGET_MARGIN_M,
    Door,
    House,
    paint,
)
from sim_runner.embedded.layout import OPPOSITE, CellUnits, Rect
from sim_runner.embedded.looks import KIND_LOOK, ContentsLooks, hsv


class Furnisher(CellUnits):
    """Places furniture room by room, keeping door approaches clear and each room connected."""

    def __init__(
        self,
        house: House,
        rects: list[Rect],
        rng: np.random.Generator,
        contents: ContentsLooks | None = None,
    ) -> None:
        self.house = house
        self.contents = contents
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
        for kind, (main, accent) in KIND_LOOK.items():
            dh, ds, dv = rng.uniform(-10, 10), rng.uniform(-0.08, 0.08), rng.uniform(-0.06, 0.06)
            self.kind_hsv[kind] = (
                (main[0] + dh, main[1] + ds, main[2] + dv),
                (accent[0] + dh, accent[1] + ds, accent[2] + dv),
            )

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
        parts: list[tuple[Rect, float, int]],
        category: str | None = None,
        side: str = "",
    ) -> bool:
        """Put an object made of (rect, height_m, surface) parts into room ri, if it fits
        inside the room, on bare floor, off the door approaches, and leaves the room's
        navigable floor one piece (and a target reachable). side: the wall its back is
        against ("" when free-standing)."""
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
        x0 = min(p[0].x0 for p in parts)
        y0 = min(p[0].y0 for p in parts)
        x1 = max(p[0].x1 for p in parts)
        y1 = max(p[0].y1 for p in parts)
        if self.contents is not None:  # the same cells, built from the kind's parts
            parts = detail_parts(kind, Rect(x0, y0, x1, y1), side, self.res)
        for rect, height, surface in parts:
            paint(h, (rect.y0, rect.x0, rect.y1, rect.x1), height, surface, oid, category)
        if not self._room_ok(ri, oid if category is not None else None):
            for rect, _, _ in parts:
                paint(h, (rect.y0, rect.x0, rect.y1, rect.x1), 0.0, SURFACE_FLOOR, -1, None)
            return False
        bbox = (y0, x0, y1, x1)
        main, accent = self.kind_hsv[kind]
        dv = self.rng.uniform(-0.03, 0.03)
        colours = (hsv(main[0], main[1], main[2] + dv), hsv(accent[0], accent[1], accent[2] + dv))
        if self.contents is not None:
            colours = self.contents.object_colours(kind)
        h.append_object(kind, category, ri, bbox, max(p[1] for p in parts), colours, side)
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

    def against(self, ri: int, side: str, along: int, depth: int, where: str = "any") -> Rect:
        """A footprint flush against the room's wall on side; where: "any", "corner", "middle"."""
        room = self.rects[ri]
        a, b = room.span(side)
        if b - a < along:
            return Rect(0, 0, 0, 0)
        if where == "corner":
            start = a if self.rng.random() < 0.5 else b - along
        elif where == "middle":
            mid = (a + b - along) // 2
            jitter = (b - a - along) // 4
            start = mid + int(self.rng.integers(-jitter, jitter + 1))
        else:
            start = int(self.rng.integers(a, b - along + 1))
        if side == "S":
            return Rect(start, room.y0, start + along, room.y0 + depth)
        if side == "N":
            return Rect(start, room.y1 - depth, start + along, room.y1)
        if side == "W":
            return Rect(room.x0, start, room.x0 + depth, start + along)
        return Rect(room.x1 - depth, start, room.x1, start + along)

    @staticmethod
    def strip(rect: Rect, side: str, th: int) -> tuple[Rect, Rect]:
        """(the th-cell strip of rect along its side, the rest)."""
        x0, y0, x1, y1 = rect.x0, rect.y0, rect.x1, rect.y1
        if side == "S":
            return Rect(x0, y0, x1, y0 + th), Rect(x0, y0 + th, x1, y1)
        if side == "N":
            return Rect(x0, y1 - th, x1, y1), Rect(x0, y0, x1, y1 - th)
        if side == "W":
            return Rect(x0, y0, x0 + th, y1), Rect(x0 + th, y0, x1, y1)
        return Rect(x1 - th, y0, x1, y1), Rect(x0, y0, x1 - th, y1)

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
    ) -> tuple[Rect, str] | None:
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
            if self.place(ri, kind, parts, category, side):
                return rect, side
        return None

    def chair(self, ri: int, rect: Rect, back_side: str) -> bool:
        """A chair with its backrest on back_side, placed at rect (already sized)."""
        strip, rest = self.strip(rect, back_side, self.c(0.1))
        parts = [(strip, KIND_HEIGHT_M["chair"], SURFACE_ACCENT), (rest, 0.45, SURFACE_MAIN)]
        return self.place(ri, "chair", parts, "chair", back_side)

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

    def nightstand(self, ri: int, bed: Rect, side: str, offset: int) -> None:
        s, gap = self.c(0.45), self.c(0.05)
        depth = self.c(0.4)
        if side in "NS":
            x0 = bed.x0 - gap - s if offset < 0 else bed.x1 + gap
            y0 = bed.y0 if side == "S" else bed.y1 - depth
            rect = Rect(x0, y0, x0 + s, y0 + depth)
        else:
            y0 = bed.y0 - gap - s if offset < 0 else bed.y1 + gap
            x0 = bed.x0 if side == "W" else bed.x1 - depth
            rect = Rect(x0, y0, x0 + depth, y0 + s)
        parts = [(rect, KIND_HEIGHT_M["nightstand"], SURFACE_MAIN)]
        self.place(ri, "nightstand", parts, None, side)

    def desk(self, ri: int) -> None:
        placed = self.wall_item(ri, "desk", (1.0, 1.4), (0.55, 0.65))
        if placed is None:
            return
        desk, side = placed
        s, gap = self.c(0.45), self.c(0.1)
        mid_x, mid_y = (desk.x0 + desk.x1 - s) // 2, (desk.y0 + desk.y1 - s) // 2
        if side == "S":
            rect = Rect(mid_x, desk.y1 + gap, mid_x + s, desk.y1 + gap + s)
        elif side == "N":
            rect = Rect(mid_x, desk.y0 - gap - s, mid_x + s, desk.y0 - gap)
        elif side == "W":
            rect = Rect(desk.x1 + gap, mid_y, desk.x1 + gap + s, mid_y + s)
        else:
            rect = Rect(desk.x0 - gap - s, mid_y, desk.x0 - gap, mid_y + s)
        self.chair(ri, rect, OPPOSITE[side])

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
        front = OPPOSITE[wall]
        length = table.w if wall in "NS" else table.h
        n = 1 + int(length >= self.c(0.85) and self.rng.random() < 0.7)
        for k in range(n):
            lo = (table.x0 if wall in "NS" else table.y0) + (2 * k + 1) * length // (2 * n) - s // 2
            self.chair(ri, _chair_rect(table, front, lo, s, gap), front)

    def free_item(
        self,
        ri: int,
        kind: str,
        long_m: tuple[float, float],
        short_m: tuple[float, float],
        tries: int = 16,
    ) -> Rect | None:
        """A free-standing object near the room's centre, its long side along the room's."""
        rect = self.rects[ri]
        for _ in range(tries):
            long, short = self.u(*long_m), self.u(*short_m)
            w, h = (long, short) if rect.w >= rect.h else (short, long)
            jx, jy = max((rect.w - w) // 6, 0), max((rect.h - h) // 6, 0)
            x0 = (rect.x0 + rect.x1 - w) // 2 + int(self.rng.integers(-jx, jx + 1))
            y0 = (rect.y0 + rect.y1 - h) // 2 + int(self.rng.integers(-jy, jy + 1))
            box = Rect(x0, y0, x0 + w, y0 + h)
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
                ri, "tv_stand", (1.2, 1.6), (0.4, 0.45), "middle", sides=[OPPOSITE[side]]
            )
            if self.rng.random() < 0.25:
                others = [s for s in "NSEW" if s not in (side, OPPOSITE[side])]
                self.wall_item(
                    ri, "couch", (1.6, 2.0), (0.85, 0.95), category="couch", sides=others, **seat
                )
        if self.rng.random() < 0.55:  # an armchair
            self.wall_item(ri, "chair", (0.75, 0.85), (0.75, 0.85), category="chair", **seat)
        if self.rng.random() < 0.5:
            self.wall_item(ri, "bookshelf", (0.8, 1.2), (0.3, 0.38), "corner")

    def coffee_table(self, ri: int, couch: Rect, side: str) -> None:
        gap, depth = self.c(0.45), self.c(0.55)
        length = min(self.c(1.1), (couch.w if side in "NS" else couch.h) - self.c(0.4))
        if side in "NS":
            x0 = (couch.x0 + couch.x1 - length) // 2
            y0 = couch.y1 + gap if side == "S" else couch.y0 - gap - depth
            rect = Rect(x0, y0, x0 + length, y0 + depth)
        else:
            y0 = (couch.y0 + couch.y1 - length) // 2
            x0 = couch.x1 + gap if side == "W" else couch.x0 - gap - depth
            rect = Rect(x0, y0, x0 + depth, y0 + length)
        self.place(ri, "coffee_table", [(rect, KIND_HEIGHT_M["coffee_table"], SURFACE_MAIN)])


def _chair_rect(table: Rect, side: str, lo: int, s: int, gap: int) -> Rect:
    """An s-cell chair gap cells off the given side of a table, starting at lo along it."""
    if side == "S":
        return Rect(lo, table.y0 - gap - s, lo + s, table.y0 - gap)
    if side == "N":
        return Rect(lo, table.y1 + gap, lo + s, table.y1 + gap + s)
    if side == "W":
        return Rect(table.x0 - gap - s, lo, table.x0 - gap, lo + s)
    return Rect(table.x1 + gap, lo, table.x1 + gap + s, lo + s)
