"""Procedural houses: determinism, Gibson-like statistics, zoning, furniture by room semantics."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from client.vocabulary import CATEGORIES
from service.planning import inflation_kernel
from sim_runner.embedded.generate import generate_house
from sim_runner.embedded.house import (
    DESIGN_AGENT_RADIUS_M,
    ROOM_TYPES,
    SPLIT_BASES,
    SURFACE_FRAME,
    TARGET_MARGIN_M,
    WALL_HEIGHT_M,
    House,
    split_seeds,
)

SEEDS = split_seeds("train", 20)


@pytest.fixture(scope="module")
def houses() -> list[House]:
    return [generate_house(s) for s in SEEDS]


def _arrays(house: House) -> list[np.ndarray]:
    return [house.height, house.semantic, house.instance, house.room, house.surface]


def test_same_seed_same_house_and_different_seeds_differ() -> None:
    a, b, c = generate_house(SEEDS[0]), generate_house(SEEDS[0]), generate_house(SEEDS[1])
    for x, y in zip(_arrays(a), _arrays(b), strict=True):
        assert x.dtype == y.dtype and np.array_equal(x, y)
    assert a.rooms == b.rooms and a.objects == b.objects and a.doors == b.doors
    assert a.shape != c.shape or not np.array_equal(a.height, c.height)


def test_grid_dtypes_and_frame(houses: list[House]) -> None:
    h = houses[0]
    assert h.height.dtype == np.float32 and h.semantic.dtype == np.int16
    assert h.instance.dtype == np.int32 and h.room.dtype == np.int16
    assert h.surface.dtype == np.uint8
    assert all(a.shape == h.shape for a in _arrays(h))
    # Room boxes are where their cells are: row = y, column = x.
    for room in h.rooms:
        r0, c0, r1, c1 = room.bbox_rc
        assert (h.room[r0:r1, c0:c1] == room.index).all()
        x0, _, _, y1 = room.bbox_xy
        assert x0 == pytest.approx(h.origin_xy[0] + c0 * h.resolution_m)
        assert y1 == pytest.approx(h.origin_xy[1] + r1 * h.resolution_m)


def test_sizes_like_gibson(houses: list[House]) -> None:
    for h in houses:
        assert 5 <= len(h.rooms) <= 12
        assert 60.0 <= h.area_m2 <= 250.0
        assert {r.kind for r in h.rooms} <= set(ROOM_TYPES)
        assert {"living", "kitchen", "bedroom", "bathroom"} <= {r.kind for r in h.rooms}
    # Long enough for hard (5-15 m) episodes: the houses span well over 10 m.
    extents = [max(h.shape) * h.resolution_m for h in houses]
    assert np.median(extents) > 12.0


def test_categories_and_where_they_stand(houses: list[House]) -> None:
    for h in houses:
        assert len(h.categories_present()) >= 3
        kinds = {r.index: r.kind for r in h.rooms}
        for o in h.objects:
            if o.category == "bed":
                assert kinds[o.room] == "bedroom"
            if o.category == "toilet":
                assert kinds[o.room] == "bathroom"
            if o.category == "couch":
                assert kinds[o.room] == "living"
            if o.category == "dining_table":
                assert kinds[o.room] in ("dining", "kitchen")
        # Every bedroom has a bed and every bathroom a toilet.
        for r in h.rooms:
            inside = {o.category for o in h.objects if o.room == r.index}
            if r.kind == "bedroom":
                assert "bed" in inside
            if r.kind == "bathroom":
                assert "toilet" in inside
        # The semantic grid matches the object list cell by cell.
        for o in h.objects:
            r0, c0, r1, c1 = o.bbox_rc
            mine = h.instance[r0:r1, c0:c1] == o.id
            assert mine.any()
            want = -1 if o.category is None else CATEGORIES.index(o.category)
            assert (h.semantic[r0:r1, c0:c1][mine] == want).all()
    # Chairs stand elsewhere too, not only at dining tables.
    chair_rooms = {h.rooms[o.room].kind for h in houses for o in h.objects if o.category == "chair"}
    assert {"bedroom", "living"} & chair_rooms and {"dining", "kitchen"} & chair_rooms


def test_heights(houses: list[House]) -> None:
    h = houses[0]
    assert h.height.max() == pytest.approx(WALL_HEIGHT_M)
    heights = {o.kind: o.height_m for hh in houses for o in hh.objects}
    assert heights["bed"] == pytest.approx(0.9)  # headboard; the mattress is 0.6
    assert heights["toilet"] == pytest.approx(0.8)  # tank; the bowl is 0.45
    assert heights["couch"] == pytest.approx(0.9)
    assert heights["chair"] == pytest.approx(0.9)
    assert heights["dining_table"] == pytest.approx(0.75)
    assert heights["wardrobe"] == pytest.approx(2.0)
    for hh in houses:
        for o in hh.objects:
            if o.category == "bed":
                r0, c0, r1, c1 = o.bbox_rc
                assert (hh.height[r0:r1, c0:c1] == np.float32(0.6)).any()


def test_doors(houses: list[House]) -> None:
    for h in houses:
        assert h.doors
        for d in h.doors:
            if not d.open_plan:
                assert 0.9 - 1e-6 <= d.width_m <= 1.5 + 1e-6
            r0, c0, r1, c1 = d.bbox_rc
            assert (h.height[r0:r1, c0:c1] == 0).all()  # the gap is open floor
            assert set(np.unique(h.room[r0:r1, c0:c1])) == set(d.rooms)  # split at midline
        assert (h.surface == SURFACE_FRAME).any()


def test_zoning(houses: list[House]) -> None:
    linked_kitchen_dining, with_dining = 0, 0
    for h in houses:
        kinds = [r.kind for r in h.rooms]
        pairs = [tuple(sorted((kinds[a], kinds[b]))) for a, b in (d.rooms for d in h.doors)]
        for a, b in pairs:
            # Private rooms never open onto the kitchen or dining room.
            assert not ({a, b} & {"bedroom", "bathroom"} and {a, b} & {"kitchen", "dining"})
        if "dining" in kinds:
            with_dining += 1
            linked_kitchen_dining += ("dining", "kitchen") in pairs
        # Bedrooms open onto hallways (or, in small homes, the living room); bathrooms onto
        # bedrooms, hallways or the living room.
        for a, b in pairs:
            if "bathroom" in (a, b):
                other = b if a == "bathroom" else a
                assert other in ("bedroom", "hallway", "living")
    assert linked_kitchen_dining >= 0.7 * with_dining


def test_navigable_space_is_one_piece_and_targets_reachable(houses: list[House]) -> None:
    kernel = inflation_kernel(DESIGN_AGENT_RADIUS_M / houses[0].resolution_m)
    reach = inflation_kernel((DESIGN_AGENT_RADIUS_M + TARGET_MARGIN_M) / houses[0].resolution_m)
    for h in houses:
        blocked = cv2.dilate((h.height > 0).astype(np.uint8), kernel)
        navigable = (blocked == 0) & (h.room >= 0)
        n, _ = cv2.connectedComponents(navigable.astype(np.uint8), connectivity=4)
        assert n == 2  # background + one piece
        for o in h.target_objects():
            near = cv2.dilate((h.instance == o.id).astype(np.uint8), reach).astype(bool)
            assert (near & navigable).any(), o


def test_walls_enclose_the_house(houses: list[House]) -> None:
    # The outside never touches a room: every floor cell's 4 neighbours are floor or solid.
    for h in houses:
        inside = h.room >= 0
        outside = (~inside) & (h.height == 0)
        touching = np.zeros_like(inside)
        touching[1:] |= outside[:-1]
        touching[:-1] |= outside[1:]
        touching[:, 1:] |= outside[:, :-1]
        touching[:, :-1] |= outside[:, 1:]
        assert not (touching & inside).any()


def test_looks_differ_by_room_type(houses: list[House]) -> None:
    h = houses[0]
    by_kind = {}
    for r in h.rooms:
        by_kind.setdefault(r.kind, r.look)
    walls = [np.array(look.wall_rgb) for look in by_kind.values()]
    for i in range(len(walls)):
        for j in range(i + 1, len(walls)):
            assert np.abs(walls[i] - walls[j]).max() > 0.08
    # Per-house variation: the same room type is tinted differently in another house.
    other = next(r.look for r in houses[1].rooms if r.kind == "bedroom")
    assert other.wall_rgb != next(r.look for r in h.rooms if r.kind == "bedroom").wall_rgb


def test_split_seeds_are_disjoint() -> None:
    splits = {s: set(split_seeds(s, 500)) for s in SPLIT_BASES}
    assert all(len(v) == 500 for v in splits.values())
    assert not (splits["train"] & splits["test"])
    assert not (splits["train"] & splits["video"])
    assert not (splits["test"] & splits["video"])
    assert not (splits["val"] & (splits["train"] | splits["test"] | splits["video"]))
    assert split_seeds("test", 3) == split_seeds("test", 5)[:3]
    with pytest.raises(ValueError, match="unknown split 'validation'"):
        split_seeds("validation", 3)


def test_empty_room_and_add_object() -> None:
    h = House.empty_room(4.0, 3.0)
    assert h.area_m2 == pytest.approx(12.0)
    assert h.height[h.world_to_cell(2.0, 1.5)] == 0
    assert h.height[h.world_to_cell(-0.05, 1.5)] == WALL_HEIGHT_M
    assert h.height[h.world_to_cell(4.05, 1.5)] == WALL_HEIGHT_M
    o = h.add_object("toilet", (3.0, 1.0, 3.4, 1.5))
    assert o.category == "toilet" and o.room == 0 and o.bbox_xy == pytest.approx((3, 1, 3.4, 1.5))
    i, j = h.world_to_cell(3.2, 1.2)
    assert h.semantic[i, j] == CATEGORIES.index("toilet") and h.instance[i, j] == o.id
    assert h.height[i, j] == pytest.approx(0.45)
    clutter = h.add_object("cabinet", (0.5, 0.5, 1.0, 1.0))
    assert clutter.category is None and h.semantic[h.world_to_cell(0.7, 0.7)] == -1


def test_look_noise_changes_only_the_looks(houses: list[House]) -> None:
    """At look_noise 1 a house has the same layout and furniture, and its rooms' looks no
    longer follow their types: a bedroom's floor is as often another type's pattern."""
    own = {r.kind: r.look.floor_pattern_id for h in houses for r in h.rooms}
    # Without noise each type has one floor pattern (bedroom planks, living carpet, ...).
    for h in houses:
        for r in h.rooms:
            assert r.look.floor_pattern_id == own[r.kind], (h.seed, r.kind)
    mismatched = total = 0
    for seed, plain in zip(SEEDS[:8], houses[:8], strict=True):
        noisy = generate_house(seed, look_noise=1.0)
        for x, y in zip(_arrays(plain), _arrays(noisy), strict=True):
            assert np.array_equal(x, y)
        assert plain.objects == noisy.objects and plain.doors == noisy.doors
        assert [r.kind for r in plain.rooms] == [r.kind for r in noisy.rooms]
        mismatched += sum(r.look.floor_pattern_id != own[r.kind] for r in noisy.rooms)
        total += len(noisy.rooms)
    # A random type's look: 5 of 6 draws are another type (some share a pattern: tiles).
    assert 0.35 < mismatched / total < 0.9, (mismatched, total)
    half = generate_house(SEEDS[0], look_noise=0.5)
    assert np.array_equal(half.height, houses[0].height)
    with pytest.raises(ValueError, match="look_noise"):
        generate_house(SEEDS[0], look_noise=1.5)
