"""The spare world: the contents world's looks, and rooms whose type does not promise the target."""

from __future__ import annotations

import argparse
import dataclasses
import hashlib

import numpy as np
import pytest

from sim_runner.commands.common import add_sim_options, sim_options
from sim_runner.embedded import EmbeddedEnv, generate_house
from sim_runner.embedded.house import SURFACE_TRIM, House, split_seeds
from sim_runner.embedded.looks import POOL_FLOORS, POOL_WALLS
from sim_runner.embedded.render import render
from sim_runner.embedded.spare import SPARE_TAGS, spare_rooms
from sim_runner.embedded.world_controls import repaint
from sim_runner.nav_env import SimCamera
from sim_runner.simulators import env_factory

SEEDS = split_seeds("train", 40)
# The categories a room of each kind holds in the contents world, and loses when spare.
OWN_TARGET = {"bedroom": "bed", "bathroom": "toilet", "living": "couch"}

# sha256 of the contents world's houses (every grid, the rooms and the objects) of three seeds,
# computed before the spare world was added: the contents world must stay the same houses.
CONTENTS_HOUSES = {
    1_000_000: "3a04f47903adc27e9f93a23b06cc92539b4a3ab287595e6f808d3544533fbb16",
    4_000_003: "3b42ffa336e62701e8ffd22ffdf5cc771ec6b1b883f91999a904eb6fb5b87820",
    2_000_007: "36689290750548c17596d5c7e033f67a1e37131acbfe7b03181aa9ffcbbb4130",
}


def _house_digest(house: House) -> str:
    digest = hashlib.sha256()
    for grid in (house.height, house.semantic, house.instance, house.room, house.surface):
        digest.update(np.ascontiguousarray(grid).tobytes())
    digest.update(repr((house.rooms, house.objects)).encode())
    return digest.hexdigest()


@pytest.fixture(scope="module")
def houses() -> list[tuple[House, House]]:
    """(contents, spare) houses of the same seeds."""
    return [(generate_house(s, world="contents"), generate_house(s, world="spare")) for s in SEEDS]


def _targets_in(house: House, room: int) -> set[str]:
    return {o.category for o in house.objects if o.room == room and o.category is not None}


@pytest.mark.parametrize("seed", sorted(CONTENTS_HOUSES))
def test_the_contents_world_is_the_same_houses(seed: int) -> None:
    assert _house_digest(generate_house(seed, world="contents")) == CONTENTS_HOUSES[seed]


def test_in_the_contents_world_a_room_type_promises_its_target(houses) -> None:
    """The premise: every bedroom has a bed, every bathroom a toilet, every living room a couch
    (where one fits); a value need not look at the target to know it is there."""
    rooms = with_target = 0
    for contents, _ in houses:
        for room in contents.rooms:
            if room.kind in OWN_TARGET:
                rooms += 1
                with_target += OWN_TARGET[room.kind] in _targets_in(contents, room.index)
    assert with_target / rooms > 0.97, (with_target, rooms)


def test_spare_rooms_lack_their_target_and_the_others_keep_it(houses) -> None:
    counts = {kind: [0, 0] for kind in OWN_TARGET}  # [rooms, spare]
    for _, spare in houses:
        assert spare.world == "spare"
        for room in spare.rooms:
            if room.kind not in OWN_TARGET:
                assert room.tag not in SPARE_TAGS.values()
                continue
            counts[room.kind][0] += 1
            targets = _targets_in(spare, room.index)
            if room.tag == SPARE_TAGS[room.kind]:
                counts[room.kind][1] += 1
                assert OWN_TARGET[room.kind] not in targets, (spare.seed, room)
                if room.kind == "bedroom":  # a study: no nightstand either
                    kinds = {o.kind for o in spare.objects if o.room == room.index}
                    assert "nightstand" not in kinds
            elif room.kind != "living":  # a couch may not fit; a bed and a toilet always do
                assert OWN_TARGET[room.kind] in targets, (spare.seed, room)
        # Every house keeps a bed and a toilet.
        assert {"bed", "toilet"} <= set(spare.categories_present()), spare.seed
    for kind, (rooms, spare_count) in counts.items():
        # Studies and lounges are common, wet rooms rarer (a house needs two bathrooms).
        assert 0 < spare_count < rooms, (kind, counts)
    beds = counts["bedroom"]
    assert 0.15 < beds[1] / beds[0] < 0.5, counts


def test_the_spare_world_has_the_contents_worlds_looks(houses) -> None:
    for _, spare in houses[:8]:
        paints = {
            tuple(np.round(np.array(r.look.wall_rgb) / sum(r.look.wall_rgb), 5))
            for r in spare.rooms
        }
        floors = {(r.look.floor_pattern_id, r.look.floor_rgb) for r in spare.rooms}
        assert len(paints) <= POOL_WALLS and len(floors) <= POOL_FLOORS
        assert (spare.surface == SURFACE_TRIM).any()  # pieces built from their kind's parts
        assert repaint(spare).rooms != spare.rooms  # paint-swap draws its walls again


def test_spare_furniture_is_textured_as_in_the_contents_world(houses) -> None:
    spare = houses[2][1]
    env = EmbeddedEnv()
    env.load_house(spare, "x")
    plain = dataclasses.replace(spare, world="classic", render_cache=None)
    camera, rng = SimCamera(width=64, height=64), np.random.default_rng(0)
    for _ in range(8):
        (x, y), heading = env.sample_navigable(rng), rng.uniform(-np.pi, np.pi)
        seen = render(spare, x, y, heading, camera), render(plain, x, y, heading, camera)
        if not np.array_equal(seen[0].rgb, seen[1].rgb):
            return
    pytest.fail("the spare world's furniture rendered without its textures")


def test_which_rooms_are_spare_follows_the_rules(houses) -> None:
    for _, spare in houses:
        bedrooms = [r for r in spare.rooms if r.kind == "bedroom"]
        largest = max(bedrooms, key=lambda r: (r.area_m2, -r.index))
        assert largest.tag != "study"
        baths = [r for r in spare.rooms if r.kind == "bathroom"]
        if len(baths) == 1:
            assert baths[0].tag != "wet room"
        assert all(r.tag != "wet room" for r in baths if r.tag == "powder")
    # The draw is the house's own: the same seed, the same spare rooms.
    house = houses[0][1]
    rng = np.random.default_rng(0)
    assert spare_rooms(house, rng) == spare_rooms(house, np.random.default_rng(0))


def test_spare_houses_are_deterministic_and_other_houses() -> None:
    a, b = generate_house(SEEDS[1], world="spare"), generate_house(SEEDS[1], world="spare")
    assert _house_digest(a) == _house_digest(b)
    assert _house_digest(a) != _house_digest(generate_house(SEEDS[1], world="contents"))


def test_the_spare_world_reaches_the_env() -> None:
    parser = argparse.ArgumentParser()
    add_sim_options(parser)
    env = env_factory(sim_options(parser.parse_args(["--world", "spare", "--resolution", "32"])))()
    assert isinstance(env, EmbeddedEnv) and env.world == "spare"
    env.load(env.scenes("val")[0])
    assert env.house.world == "spare"
