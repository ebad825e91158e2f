"""EmbeddedEnv: scenes and splits, exact moves and turns, collisions, ground-truth geodesics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from client.vocabulary import CATEGORIES, FORWARD_STEP_M, TURN_RAD
from sim_runner.embedded import EmbeddedEnv, House
from sim_runner.embedded.render import render
from sim_runner.nav_env import AgentState, NavEnv, SimCamera

SMALL = SimCamera(width=16, height=16)


def _env(house: House | None = None, **kwargs) -> EmbeddedEnv:
    env = EmbeddedEnv(camera=kwargs.pop("camera", SMALL), **kwargs)
    if house is not None:
        env.load_house(house)
    return env


def _disk_touches(house: House, x: float, y: float, r: float) -> bool:
    """Brute force: does a disk of radius r at (x, y) overlap any occupied cell's square?"""
    res = house.resolution_m
    ii, jj = np.nonzero(house.height > 0)
    x0 = house.origin_xy[0] + jj * res
    y0 = house.origin_xy[1] + ii * res
    gx = np.maximum(np.maximum(x0 - x, x - (x0 + res)), 0.0)
    gy = np.maximum(np.maximum(y0 - y, y - (y0 + res)), 0.0)
    return bool((np.hypot(gx, gy) < r - 1e-6).any())


def test_is_a_nav_env_and_lists_disjoint_splits() -> None:
    env = _env()
    assert isinstance(env, NavEnv) and env.name == "embedded"
    assert len(env.scenes("train")) == 40
    assert len(env.scenes("test")) == 20
    assert len(env.scenes("video")) == 120
    assert len(env.scenes("val")) == 20
    assert env.scenes("test")[7] == "embedded/test/0007"
    names = ("train", "val", "test", "video")
    seeds = {s: {env.scene_seed(i) for i in env.scenes(s)} for s in names}
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            assert not (seeds[a] & seeds[b]), (a, b)
    assert len(_env(houses_per_split={"test": 3}).scenes("test")) == 3
    with pytest.raises(ValueError, match="unknown split 'validation'"):
        env.scenes("validation")
    with pytest.raises(ValueError, match="not an embedded scene id: 'habitat/test/0001'"):
        env.load("habitat/test/0001")


def test_houses_addressed_by_seed() -> None:
    env = _env()
    scenes = env.scenes("seeds:5000000:3")
    assert scenes == ["embedded/seed/5000000", "embedded/seed/5000001", "embedded/seed/5000002"]
    assert [env.scene_seed(s) for s in scenes] == [5_000_000, 5_000_001, 5_000_002]
    # A seed names the same house as the split index that has it.
    assert env.scene_seed("embedded/seed/2000007") == env.scene_seed("embedded/test/0007")
    env.load("embedded/seed/2000007")
    by_seed = env.house
    env.load("embedded/test/0007")
    assert np.array_equal(by_seed.height, env.house.height)
    for bad in ("seeds:5:0", "seeds:-1:3", "seeds:a:3", "seeds:5", "seeds:5:3:1"):
        with pytest.raises(ValueError, match="seeds:START:COUNT"):
            env.scenes(bad)
    for bad in ("embedded/seed/x", "embedded/seed/-4"):
        with pytest.raises(ValueError, match=f"not an embedded scene id: '{bad}'"):
            env.scene_seed(bad)
    with pytest.raises(ValueError, match="house seed out of range"):
        env.scene_seed("embedded/seed/4294967296")


def test_split_option_takes_names_and_seed_ranges() -> None:
    import argparse

    from sim_runner.nav_env import split_arg

    assert split_arg("val") == "val"
    assert split_arg("seeds:7:2") == "seeds:7:2"
    for bad in ("validation", "seeds:7", "seeds:7:0"):
        with pytest.raises(argparse.ArgumentTypeError, match=f"got '{bad}'|split '{bad}'"):
            split_arg(bad)


def test_load_caches_scenes() -> None:
    env = _env(cache_houses=2)
    env.load("embedded/test/0000")
    first = env.house
    env.load("embedded/test/0001")
    env.load("embedded/test/0000")
    assert env.house is first  # still cached
    env.load("embedded/test/0002")
    env.load("embedded/test/0001")  # evicted by 0002, regenerated identically
    again = env.house
    env.load("embedded/test/0002")
    env.load("embedded/test/0001")
    assert np.array_equal(again.height, env.house.height)


def test_forward_moves_exactly_in_free_space_and_turns_are_exact() -> None:
    env = _env(House.empty_room(6.0, 6.0))
    heading = 0.4
    env.reset(AgentState(2.0, 2.0, heading))
    result = env.step("move_forward")
    assert not result.collided and result.moved_m == pytest.approx(FORWARD_STEP_M, abs=1e-12)
    assert result.state.x == pytest.approx(2.0 + 0.25 * math.cos(heading), abs=1e-12)
    assert result.state.y == pytest.approx(2.0 + 0.25 * math.sin(heading), abs=1e-12)
    left = env.step("turn_left").state.heading_rad
    assert left == pytest.approx(heading + TURN_RAD, abs=1e-12)
    assert env.step("turn_right").state.heading_rad == pytest.approx(heading, abs=1e-12)
    for _ in range(12):
        env.step("turn_left")
    assert env.state.heading_rad == pytest.approx(heading, abs=1e-12)
    before = env.state
    result = env.step("stop")
    assert result.state == before and not result.collided and result.moved_m == 0.0
    assert result.state.xy == pytest.approx(
        (2.0 + 0.25 * math.cos(heading), 2.0 + 0.25 * math.sin(heading))
    )


def test_walking_into_a_wall_stops_at_contact() -> None:
    house = House.empty_room(6.0, 6.0)
    env = _env(house)
    env.reset(AgentState(5.3, 3.0, 0.0))  # 0.7 m from the wall at x = 6
    assert not env.step("move_forward").collided  # 0.45 m left
    r = env.step("move_forward")  # 0.27 m of free travel before the disk touches
    assert not r.collided and r.moved_m == pytest.approx(0.25)
    r = env.step("move_forward")
    assert r.collided and r.moved_m == pytest.approx(6.0 - 0.18 - 5.8, abs=1e-3)
    assert env.state.x == pytest.approx(6.0 - 0.18, abs=1e-3)
    r = env.step("move_forward")
    assert r.collided and r.moved_m < 1e-3
    assert not _disk_touches(house, env.state.x, env.state.y, env.agent_radius_m)


def test_reset_rejects_a_start_inside_an_obstacle() -> None:
    house = House.empty_room(6.0, 6.0)
    house.add_object("bed", (2.0, 2.0, 4.0, 4.0))
    env = _env(house)
    with pytest.raises(ValueError, match=r"start \(3\.000, 3\.000\) is not free"):
        env.reset(AgentState(3.0, 3.0, 0.0))
    with pytest.raises(ValueError, match=r"start \(0\.100, 3\.000\) is not free"):
        env.reset(AgentState(0.1, 3.0, 0.0))  # the disk would reach into the wall
    with pytest.raises(RuntimeError, match="not placed: call reset"):
        _env().step("move_forward")  # nothing loaded, nothing placed


def test_random_walk_never_enters_an_obstacle() -> None:
    env = _env()
    env.load("embedded/test/0003")
    house = env.house
    rng = np.random.default_rng(7)
    env.reset(AgentState(*env.sample_navigable(rng), 0.0))
    actions = rng.choice(["move_forward"] * 3 + ["turn_left", "turn_right"], size=2000)
    collisions = 0
    for action in actions:
        before = env.state
        r = env.step(str(action))
        if action == "move_forward":
            travelled = math.dist(before.xy, r.state.xy)
            assert travelled == pytest.approx(r.moved_m, abs=1e-9)
            if r.collided:
                collisions += 1
                assert r.moved_m < FORWARD_STEP_M
            else:
                assert r.moved_m == pytest.approx(FORWARD_STEP_M)
        assert not _disk_touches(house, r.state.x, r.state.y, env.agent_radius_m)
    assert collisions > 20  # the walk did press against things


def test_geodesic_is_the_straight_line_in_an_empty_room() -> None:
    house = House.empty_room(10.0, 6.0)
    house.add_object("toilet", (9.0, 2.8, 9.4, 3.2))
    env = _env(house)
    reach = env.agent_radius_m + 0.1  # "next to" the footprint
    for xy in [(1.0, 3.0), (3.0, 1.0), (5.0, 5.0), (8.0, 3.0), (2.0, 5.5)]:
        gx = max(9.0 - xy[0], 0.0, xy[0] - 9.4)
        gy = max(2.8 - xy[1], 0.0, xy[1] - 3.2)
        straight = math.hypot(gx, gy) - reach
        assert env.geodesic_distance(xy, "toilet") == pytest.approx(straight, rel=0.02)
    assert env.geodesic_distance((1.0, 3.0), "bed") == math.inf  # none in the room
    with pytest.raises(ValueError, match="unknown category 'sofa'"):
        env.geodesic_distance((1.0, 3.0), "sofa")


def test_geodesic_around_a_wall_is_longer_than_the_straight_line() -> None:
    house = House.empty_room(8.0, 6.0)
    house.add_object("cabinet", (3.9, 0.0, 4.1, 4.5), height_m=2.5)  # a partition
    house.add_object("bed", (6.0, 0.5, 7.5, 1.5))
    env = _env(house)
    start = (1.5, 1.0)
    straight = 6.0 - 1.5 - 0.28
    around = env.geodesic_distance(start, "bed")
    # Up past the partition's end (y = 4.5 + radius), then down to the bed.
    detour = math.hypot(4.0 - 1.5, 4.68 - 1.0) + math.hypot(6.0 - 4.0, 4.68 - 1.5) - 0.28
    assert around > 1.5 * straight
    assert around == pytest.approx(detour, rel=0.05)


def test_geodesic_in_a_generated_house() -> None:
    env = _env()
    env.load("embedded/test/0001")
    house, res = env.house, env.resolution_m
    navigable = env.navigable_mask()
    for c in house.categories_present():
        field = env.geodesic_field(c)
        assert np.array_equal(np.isfinite(field), navigable)  # every navigable cell reaches
    for obj in house.target_objects():
        # The navigable cell nearest the footprint is "next to" it: distance about 0.
        r0, c0, r1, c1 = obj.bbox_rc
        ii, jj = np.nonzero(navigable)
        gap = np.hypot(
            np.maximum(np.maximum(r0 - ii - 0.5, ii + 0.5 - r1), 0),
            np.maximum(np.maximum(c0 - jj - 0.5, jj + 0.5 - c1), 0),
        )
        k = int(np.argmin(gap))
        xy = (house.origin_xy[0] + (jj[k] + 0.5) * res, house.origin_xy[1] + (ii[k] + 0.5) * res)
        assert env.geodesic_distance(xy, obj.category) < 0.05
    rng = np.random.default_rng(3)
    for _ in range(20):
        p = env.sample_navigable(rng)
        for c in house.categories_present():
            d = env.geodesic_distance(p, c)
            near = min(
                math.hypot(
                    max(o.bbox_xy[0] - p[0], 0, p[0] - o.bbox_xy[2]),
                    max(o.bbox_xy[1] - p[1], 0, p[1] - o.bbox_xy[3]),
                )
                for o in house.target_objects()
                if o.category == c
            )
            # Never shorter than the straight line to the nearest footprint's ring.
            assert near - env.agent_radius_m - 0.1 - 0.05 <= d < 60.0


def test_sample_navigable_objects_and_map() -> None:
    env = _env()
    env.load("embedded/test/0002")
    house = env.house
    a = [env.sample_navigable(np.random.default_rng(5)) for _ in range(2)]
    assert a[0] == a[1]  # deterministic given the generator
    rng = np.random.default_rng(0)
    for _ in range(200):
        x, y = env.sample_navigable(rng)
        assert not _disk_touches(house, x, y, env.agent_radius_m)
        assert house.room[house.world_to_cell(x, y)] >= 0
    objects = env.objects()
    assert {o.category for o in objects} == set(house.categories_present())
    assert all(o.category in CATEGORIES for o in objects)
    grid = env.top_down_map()
    assert grid.resolution_m == house.resolution_m and grid.origin_xy == house.origin_xy
    assert set(np.unique(grid.data)) == {0, 100}
    assert np.array_equal(grid.data == 100, house.height > 0)


def test_observation_is_the_render_and_instances_match_objects() -> None:
    house = House.empty_room(6.0, 6.0)
    house.add_object("couch", (3.0, 2.0, 4.0, 4.0))
    cam = SimCamera(width=32, height=32)
    env = _env(house, camera=cam)
    obs = env.reset(AgentState(1.0, 3.0, 0.0))
    ref = render(house, 1.0, 3.0, 0.0, cam)
    np.testing.assert_array_equal(obs.rgb, ref.rgb)
    np.testing.assert_array_equal(obs.depth, ref.depth)
    (couch,) = env.objects()
    assert couch.category == "couch" and couch.center_xy == pytest.approx((3.5, 3.0))
    assert couch.instance_id in set(np.unique(obs.instance))
    assert env.step("turn_left").observation.rgb.shape == (32, 32, 3)


def test_look_noise_keeps_the_episodes_and_changes_the_views() -> None:
    from sim_runner.episodes import generate_episodes

    plain, noisy = (
        _env(houses_per_split={"val": 2}),
        _env(houses_per_split={"val": 2}, look_noise=1.0),
    )
    a, b = generate_episodes(plain, "val", 6, seed=2), generate_episodes(noisy, "val", 6, seed=2)
    assert a == b  # same layouts, same objects: the same episodes
    differ = 0
    for e in a:
        plain.load(e.scene_id)
        noisy.load(e.scene_id)
        state = AgentState(*e.start)
        differ += int(not np.array_equal(plain.reset(state).rgb, noisy.reset(state).rgb))
    assert differ >= 1
    with pytest.raises(ValueError, match="look_noise"):
        _env(look_noise=-0.1)
