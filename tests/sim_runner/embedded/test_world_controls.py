"""World controls (sim_runner.embedded.world_controls): the same geometry, other colours.

paint-swap changes room looks and no geometry; recolour-target changes the target's pixels and
nothing else; remove_objects takes an object out of a view and leaves every other pixel as it
was; the simulator applies them as asked, and its labels carry them.
"""

from __future__ import annotations

import numpy as np
import pytest

from client.vocabulary import CATEGORIES, DIRECTION_STEP_RAD, DIRECTIONS
from sim_runner.embedded import EmbeddedEnv, House, generate_house
from sim_runner.embedded.house import ROOM_TYPES, split_seeds
from sim_runner.embedded.render import render
from sim_runner.embedded.world_controls import (
    RECOLOUR_AS,
    base_method,
    paint_swap,
    recolour_target,
    remove_objects,
    repaint,
    room_type_derangement,
    world_label,
)
from sim_runner.nav_env import SimCamera

CAM = SimCamera(width=96, height=96)
SEED = split_seeds("val", 3)[2]


@pytest.fixture(scope="module")
def house() -> House:
    return generate_house(SEED)


def views_of(house: House, count: int, seed: int = 0) -> list[tuple[float, float, float]]:
    """count poses (x, y, heading) at random navigable points of house, all 12 headings."""
    env = EmbeddedEnv(camera=CAM)
    env.load_house(house)
    rng = np.random.default_rng(seed)
    poses = []
    while len(poses) < count:
        x, y = env.sample_navigable(rng)
        poses += [(x, y, k * DIRECTION_STEP_RAD) for k in range(DIRECTIONS)]
    return poses[:count]


def view_showing(house: House, category: str, min_pixels: int = 30) -> tuple[float, float, float]:
    """A pose whose view shows at least min_pixels of category."""
    index = CATEGORIES.index(category)
    for pose in views_of(house, 600):
        if (render(house, *pose, CAM).semantic == index).sum() >= min_pixels:
            return pose
    raise AssertionError(f"no view of {category} found")


def test_the_paint_swap_is_a_derangement_drawn_per_house() -> None:
    swaps = [room_type_derangement(s) for s in split_seeds("val", 12)]
    for swap in swaps:
        assert sorted(swap) == sorted(ROOM_TYPES) == sorted(swap.values())
        assert all(a != b for a, b in swap.items())
    assert swaps[0] == room_type_derangement(split_seeds("val", 1)[0])
    assert len({tuple(s.values()) for s in swaps}) > 3


def test_paint_swap_changes_the_looks_and_no_geometry(house: House) -> None:
    looks = [r.look for r in house.rooms]
    swapped = paint_swap(house)
    assert [r.look for r in house.rooms] == looks  # the original is untouched
    assert all(a.look != b.look for a, b in zip(house.rooms, swapped.rooms, strict=True))
    assert [r.kind for r in swapped.rooms] == [r.kind for r in house.rooms]
    changed = 0
    for pose in views_of(house, 24):
        a, b = render(house, *pose, CAM), render(swapped, *pose, CAM)
        for name in ("depth", "semantic", "instance"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        changed += int((a.rgb != b.rgb).any(axis=2).sum())
        # The furniture keeps its colours.
        furniture = a.instance >= 0
        np.testing.assert_array_equal(a.rgb[furniture], b.rgb[furniture])
    assert changed > 24 * CAM.width * CAM.height // 4


@pytest.mark.parametrize("category", ["bed", "toilet"])
def test_recolour_target_changes_the_targets_pixels_only(house: House, category: str) -> None:
    pose = view_showing(house, category)
    a = render(house, *pose, CAM)
    b = render(recolour_target(house, category), *pose, CAM)
    target = a.semantic == CATEGORIES.index(category)
    differ = (a.rgb != b.rgb).any(axis=2)
    assert differ[target].mean() > 0.9
    assert not differ[~target].any()
    # In the colours of the class it is drawn as.
    donor = next(o for o in house.objects if o.category == RECOLOUR_AS[category])
    recoloured = next(o for o in recolour_target(house, category).objects if o.category == category)
    assert recoloured.rgb == donor.rgb


def test_removing_an_object_leaves_every_other_pixel(house: House) -> None:
    pose = view_showing(house, "bed", min_pixels=200)
    a = render(house, *pose, CAM)
    ids = set(np.unique(a.instance[a.semantic == CATEGORIES.index("bed")]).tolist())
    b = render(remove_objects(house, frozenset(ids)), *pose, CAM)
    shown = np.isin(a.instance, list(ids))
    assert not np.isin(b.instance, list(ids)).any()
    assert (b.semantic != CATEGORIES.index("bed")).all()
    assert (a.rgb != b.rgb).any(axis=2)[shown].mean() > 0.5
    np.testing.assert_array_equal(a.rgb[~shown], b.rgb[~shown])
    np.testing.assert_array_equal(a.depth[~shown], b.depth[~shown])
    assert (b.depth[shown] >= a.depth[shown] - 1e-5).all()  # what was behind it shows


def test_the_simulator_applies_the_controls() -> None:
    scene = "embedded/val/0002"
    plain, swapped = EmbeddedEnv(camera=CAM), EmbeddedEnv(camera=CAM, world_control="paint-swap")
    plain.load(scene)
    swapped.load(scene)
    assert [r.look for r in swapped.house.rooms] == [r.look for r in paint_swap(plain.house).rooms]
    swapped.set_episode_target("bed")  # paint-swap has nothing per episode
    assert swapped.house.objects == plain.house.objects

    env = EmbeddedEnv(camera=CAM, world_control="recolour-target")
    env.load(scene)
    base = {o.id: o.rgb for o in env.house.objects}
    env.set_episode_target("bed")
    beds = {o.id for o in env.house.objects if o.category == "bed"}
    assert {o.id for o in env.house.objects if o.rgb != base[o.id]} == beds
    env.set_episode_target("chair")  # the next episode: the bed is itself again
    assert all(o.rgb == base[o.id] for o in env.house.objects if o.id in beds)
    assert any(o.rgb != base[o.id] for o in env.house.objects if o.category == "chair")
    with pytest.raises(ValueError, match="world control"):
        EmbeddedEnv(world_control="repaint")


def test_labels_carry_the_world_control() -> None:
    assert world_label("vlv", None) == "vlv"
    assert world_label("detection_seeker", "paint-swap") == "detection_seeker@paint-swap"
    assert base_method(world_label("vlv+shuffled", "recolour-target")) == "vlv+shuffled"
    assert base_method("vlv") == "vlv"
    with pytest.raises(ValueError, match="unknown world control 'sideways'"):
        base_method("vlv@sideways")


def test_repaint_in_the_contents_world_changes_walls_and_floors_only() -> None:
    """The contents world's paint counterfactual: new wall and floor pools, the same furniture
    pixels and geometry; in the classic world repaint is the paint swap."""
    contents = generate_house(SEED, world="contents")
    painted = repaint(contents)
    assert repaint(contents).rooms == painted.rooms  # drawn from the house's own stream
    assert {r.look.wall_rgb for r in painted.rooms}.isdisjoint(
        r.look.wall_rgb for r in contents.rooms
    )
    assert painted.objects == contents.objects  # every piece keeps its colours and parts
    changed = 0
    for pose in views_of(contents, 24):
        a, b = render(contents, *pose, CAM), render(painted, *pose, CAM)
        for name in ("depth", "semantic", "instance"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        # (A piece's own pixels may change where they show the floor between its legs.)
        changed += int((a.rgb != b.rgb).any(axis=2)[a.instance < 0].sum())
    assert changed > 24 * CAM.width * CAM.height // 4
    classic = generate_house(SEED)
    assert [r.look for r in repaint(classic).rooms] == [r.look for r in paint_swap(classic).rooms]


@pytest.mark.parametrize("world", ["classic", "spare"])
def test_each_paint_draw_is_another_repaint_of_the_same_house(world: str) -> None:
    """Draw 0 is the evaluation's paint-swap; every other draw other walls and floors, the
    same each time it is drawn, the furniture and geometry untouched; a simulator draws the
    repaint it was given and refuses one without paint-swap or below zero."""
    base = generate_house(SEED, world=world)
    first, second, third = repaint(base), repaint(base, 1), repaint(base, 2)
    assert repaint(base, 0).rooms == first.rooms and repaint(base, 1).rooms == second.rooms
    looks = [{r.look for r in h.rooms} for h in (base, first, second, third)]
    assert all(a.isdisjoint(b) for k, a in enumerate(looks) for b in looks[k + 1 :])
    assert second.objects == base.objects
    np.testing.assert_array_equal(second.height, base.height)
    env = EmbeddedEnv(camera=CAM, world=world, world_control="paint-swap", paint_draw=1)
    env.load("embedded/val/0002")
    plain = EmbeddedEnv(camera=CAM, world=world)
    plain.load("embedded/val/0002")
    assert env.house.rooms == repaint(plain.house, 1).rooms != repaint(plain.house).rooms
    with pytest.raises(ValueError, match="needs world_control 'paint-swap'"):
        EmbeddedEnv(paint_draw=1)
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="paint draw"):
            repaint(base, bad)  # type: ignore[arg-type]
