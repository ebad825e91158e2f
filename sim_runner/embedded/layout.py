"""Floor-plan growth for the embedded houses: rooms as rectangles of cells, and their links.

Layouts are zoned like real homes: a public wing (living room, kitchen beside the dining room,
often open-plan, usually an entry) and one or two private wings of bedrooms and bathrooms off
hallways, with bathrooms beside bedrooms or hallways. Layout grows the plan room by room from the
living room, closes small gaps (compact), adds a few more doors (extra_doors), then rotates or
mirrors it (transformed), so wings point every way. Rect, OPPOSITE and shared_wall are the cell
geometry the furnisher and the generator share; CellUnits turns metres into cells.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class CellUnits:
    """Metres to whole cells (at least one) at res, and sizes drawn uniformly from rng."""

    rng: np.random.Generator
    res: float

    def c(self, metres: float) -> int:
        """A length in whole cells, at least one."""
        return max(1, round(metres / self.res))

    def u(self, lo: float, hi: float) -> int:
        """A length drawn uniformly from [lo, hi] metres, in cells."""
        return self.c(self.rng.uniform(lo, hi))


@dataclass(frozen=True)
class Rect:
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


OPPOSITE = {"N": "S", "S": "N", "E": "W", "W": "E"}


def _beside(p: Rect, side: str, start: int, along: int, depth: int, t: int) -> Rect:
    """A rectangle on the given side of p, one wall (t cells) away."""
    if side == "N":
        return Rect(start, p.y1 + t, start + along, p.y1 + t + depth)
    if side == "S":
        return Rect(start, p.y0 - t - depth, start + along, p.y0 - t)
    if side == "E":
        return Rect(p.x1 + t, start, p.x1 + t + depth, start + along)
    return Rect(p.x0 - t - depth, start, p.x0 - t, start + along)


def shared_wall(a: Rect, b: Rect, t: int) -> tuple[str, int, int, int, int] | None:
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


class Layout(CellUnits):
    """Grows a zoned floor plan: public wing first, then private wings off hallways."""

    def __init__(self, rng: np.random.Generator, res: float) -> None:
        self.rng = rng
        self.res = res
        self.t = max(1, round(rng.uniform(0.1, 0.15) / res))  # wall thickness, cells
        self.frame = max(1, round(0.1 / res))  # door frame width, cells
        self.door_need = self.c(0.9) + 2 * self.frame  # shared wall needed for a door
        self.max_extent = self.c(24.0)
        # Homes differ in size as a whole: every room (not hallway widths, not doors) scales.
        self.scale = rng.uniform(0.9, 1.25)
        self.rects: list[Rect] = []
        self.kinds: list[str] = []
        self.tags: list[str] = []
        self.parent_side: list[str | None] = []  # side of the parent a room was attached on
        self.links: list[tuple[int, int, str]] = []  # (a, b, "door" | "open")

    def room_u(self, lo: float, hi: float) -> int:
        """A room dimension drawn from [lo, hi] metres at this home's scale, in cells."""
        return self.c(self.rng.uniform(lo, hi) * self.scale)

    def fits(self, r: Rect) -> bool:
        """Whether a new room r keeps a wall's distance from every room, within the extent."""
        return self.fits_except(r, -1)

    def add(self, kind: str, rect: Rect, tag: str = "", side: str | None = None) -> int:
        self.rects.append(rect)
        self.kinds.append(kind)
        self.tags.append(tag)
        self.parent_side.append(side)
        return len(self.rects) - 1

    def free_sides(self, i: int) -> list[str]:
        """Sides of room i not used by its own attachment."""
        side = self.parent_side[i]
        return [s for s in "NSEW" if side is None or s != OPPOSITE[side]]

    def starts(self, parent: Rect, side: str, along: int) -> list[int]:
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
            entry = self.add("hallway", Rect(0, 0, self.u(1.8, 2.8), self.u(2.6, 4.2)), "entry")
            living = self.attach(entry, "living", (4.2, 6.5), (3.8, 6.0))
            if living is None:
                return []
        else:
            living = self.add("living", Rect(0, 0, self.room_u(4.2, 6.5), self.room_u(3.8, 6.0)))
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
        facing = OPPOSITE[far] if far else None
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
                rect = Rect(
                    rect.x0,
                    rect.y0,
                    rect.x1,
                    max(rect.y0 + shortest, min(rect.y1, max(reached) + margin)),
                )
            elif far == "S":
                rect = Rect(
                    rect.x0,
                    min(rect.y1 - shortest, max(rect.y0, min(reached) - margin)),
                    rect.x1,
                    rect.y1,
                )
            elif far == "E":
                rect = Rect(
                    rect.x0,
                    rect.y0,
                    max(rect.x0 + shortest, min(rect.x1, max(reached) + margin)),
                    rect.y1,
                )
            else:
                rect = Rect(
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

    def fits_except(self, r: Rect, skip: int) -> bool:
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
                        targets.add(_edge(o, OPPOSITE[side]) - sign * t)  # touch it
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
                wall = shared_wall(self.rects[a], self.rects[b], self.t)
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

    def transformed(self) -> list[Rect]:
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
            out.append(Rect(x0, y0, x1, y1))
        pad = self.t + self.c(0.3)
        mx, my = min(r.x0 for r in out) - pad, min(r.y0 for r in out) - pad
        return [Rect(r.x0 - mx, r.y0 - my, r.x1 - mx, r.y1 - my) for r in out]


# (along, depth) ranges in metres for rooms off a hallway, and at its end.
_ROOM_SIZE = {
    "bedroom": ((2.9, 4.2), (3.0, 4.4)),
    "bathroom": ((1.8, 2.6), (2.0, 2.9)),
}
_END_ROOM_SIZE = {"bedroom": ((3.2, 4.6), (3.2, 4.6))}
# The longest side compact() may grow a room to, metres.
_MAX_SIDE_M = {"bedroom": 6.0, "bathroom": 4.0, "kitchen": 5.8, "dining": 5.8, "living": 9.0}


def _edge(r: Rect, side: str) -> int:
    return {"N": r.y1, "S": r.y0, "E": r.x1, "W": r.x0}[side]


def _with_edge(r: Rect, side: str, value: int) -> Rect:
    if side == "N":
        return Rect(r.x0, r.y0, r.x1, value)
    if side == "S":
        return Rect(r.x0, value, r.x1, r.y1)
    if side == "E":
        return Rect(r.x0, r.y0, value, r.y1)
    return Rect(value, r.y0, r.x1, r.y1)
