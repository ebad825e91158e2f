"""The spare world's furnishing: rooms whose type makes their target likely, not certain.

In the contents world every bedroom has a bed, every bathroom a toilet and every living room a
couch, so a view of a wardrobe says "bed" as surely as the bed itself does, and a value has no
reason to look at the bed. Real homes are less certain: a second bedroom is often a study, a
family bathroom's toilet is often in a room of its own, a living room may have armchairs and no
couch. The spare world (``--world spare``) has the contents world's looks and furnishes some
rooms that way; which ones is drawn from a stream of its own (generate_house):

- a bedroom other than the largest is a **study** with chance STUDY_SHARE: no bed and no
  nightstands; a desk and its chair, a wardrobe, a dresser, a bookshelf, a couch (chance
  STUDY_COUCH_SHARE) or an armchair;
- where a house has more than one bathroom, each bathroom but one that keeps its toilet (the
  powder room if there is one, else the first) is a **wet room** with chance WET_ROOM_SHARE: a
  sink and a bath or a shower, no toilet;
- a living room is a **lounge** with chance LOUNGE_SHARE: a TV stand, armchairs, perhaps a
  coffee table and a bookshelf, no couch.

Every house keeps a bed and a toilet; a house may have no couch. A spare room's tag
("study", "wet room", "lounge") says what it is; its kind stays the layout's.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from sim_runner.embedded.furnish import Furnisher
from sim_runner.embedded.house import House
from sim_runner.embedded.layout import Rect
from sim_runner.embedded.looks import ContentsLooks

STUDY_SHARE = 0.5
WET_ROOM_SHARE = 0.5
LOUNGE_SHARE = 0.3
#: The chance that a study has a couch: a target where the room's type does not say it.
STUDY_COUCH_SHARE = 0.35
#: The tag of a spare room, by its kind.
SPARE_TAGS = {"bedroom": "study", "bathroom": "wet room", "living": "lounge"}


def spare_rooms(house: House, rng: np.random.Generator) -> frozenset[int]:
    """The indices of the rooms of house that are spare (see the module doc), drawn from rng:
    one draw per room whatever its kind, so a room's draw does not depend on the others'."""
    draws = rng.random(len(house.rooms))
    beds = [r for r in house.rooms if r.kind == "bedroom"]
    baths = [r for r in house.rooms if r.kind == "bathroom"]
    spare: set[int] = set()
    if beds:
        largest = max(beds, key=lambda r: (r.area_m2, -r.index))
        spare |= {r.index for r in beds if r is not largest and draws[r.index] < STUDY_SHARE}
    if len(baths) > 1:
        keeper = next((r for r in baths if r.tag == "powder"), baths[0])
        spare |= {r.index for r in baths if r is not keeper and draws[r.index] < WET_ROOM_SHARE}
    spare |= {r.index for r in house.rooms if r.kind == "living" and draws[r.index] < LOUNGE_SHARE}
    return frozenset(spare)


class SpareFurnisher(Furnisher):
    """Furnisher of the spare world: the rooms spare_rooms picks get no target of their type."""

    def __init__(
        self,
        house: House,
        rects: list[Rect],
        rng: np.random.Generator,
        contents: ContentsLooks | None,
        spare: np.random.Generator,
    ) -> None:
        super().__init__(house, rects, rng, contents)
        self.spare = spare_rooms(house, spare)
        for ri in self.spare:
            room = house.rooms[ri]
            house.rooms[ri] = dataclasses.replace(room, tag=SPARE_TAGS[room.kind])

    def bedroom(self, ri: int) -> bool:
        if ri not in self.spare:
            return super().bedroom(ri)
        self.desk(ri)
        if self.rng.random() < 0.7:
            self.wall_item(ri, "wardrobe", (1.2, 2.0), (0.55, 0.65), "corner")
        if self.rng.random() < 0.35:
            self.wall_item(ri, "dresser", (0.9, 1.2), (0.45, 0.5))
        if self.rng.random() < 0.6:
            self.wall_item(ri, "bookshelf", (0.8, 1.2), (0.3, 0.38), "corner")
        if self.rng.random() < STUDY_COUCH_SHARE:  # a couch where a room type does not say it
            seat = {"back": (0.2, 0.9), "height_m": 0.45}
            self.wall_item(ri, "couch", (1.4, 1.8), (0.8, 0.9), category="couch", **seat)
        elif self.rng.random() < 0.3:
            self.armchair(ri)
        return True

    def bathroom(self, ri: int) -> bool:
        if ri not in self.spare:
            return super().bathroom(ri)
        self.wall_item(ri, "sink", (0.6, 1.0), (0.45, 0.55), "corner")
        rect = self.rects[ri]
        if max(rect.w, rect.h) >= self.c(2.3) and self.rng.random() < 0.7:
            self.wall_item(ri, "bathtub", (1.6, 1.7), (0.72, 0.8), "corner")
        else:
            self.wall_item(ri, "shower", (0.85, 0.95), (0.85, 0.95), "corner")
        return True

    def living(self, ri: int) -> None:
        if ri not in self.spare:
            return super().living(ri)
        self.wall_item(ri, "tv_stand", (1.2, 1.6), (0.4, 0.45), "middle")
        for _ in range(1 + int(self.rng.random() < 0.6)):
            self.armchair(ri)
        if self.rng.random() < 0.6:
            self.free_item(ri, "coffee_table", (0.9, 1.1), (0.5, 0.6))
        if self.rng.random() < 0.5:
            self.wall_item(ri, "bookshelf", (0.8, 1.2), (0.3, 0.38), "corner")
        return None

    def armchair(self, ri: int) -> None:
        """An armchair (a chair, a target) against a wall, as the living room's."""
        seat = {"back": (0.2, 0.9), "height_m": 0.45}
        self.wall_item(ri, "chair", (0.75, 0.85), (0.75, 0.85), category="chair", **seat)
