"""The worlds of the embedded houses: classic unchanged, contents told by furniture, not paint."""

from __future__ import annotations

import argparse
import hashlib
import math
from pathlib import Path

import numpy as np
import pytest

from sim_runner.commands.common import add_sim_options, sim_options
from sim_runner.embedded import EmbeddedEnv, generate_house
from sim_runner.embedded import furniture_shapes as shapes
from sim_runner.embedded.house import (
    ROOM_TYPES,
    SURFACE_ACCENT,
    SURFACE_MAIN,
    SURFACE_TRIM,
    House,
    split_seeds,
)
from sim_runner.embedded.looks import KIND_LOOK, KINDS, POOL_FLOORS, POOL_WALLS, ContentsLooks
from sim_runner.embedded.render import render, render_surfaces
from sim_runner.embedded.textures import STYLES
from sim_runner.embedded.world_controls import recolour_target, repaint
from sim_runner.episodes import generate_episodes
from sim_runner.nav_env import SimCamera
from sim_runner.simulators import SimulatorUnavailable, env_factory

SEEDS = split_seeds("train", 12)

# sha256 of the classic world's frames (rgb, depth, semantic, instance) at 12 random poses
# and two cameras in three houses, computed before the contents world was added: the classic
# world must keep giving the same pixels.
CLASSIC_FRAMES = {
    1_000_000: "38c61b5bfc257eead9fb362d6e02a94af9b0b558105e25ced619fb66dfeaa7f0",
    4_000_003: "e06b8a4e7ecd2e1e5f654333f48b20cfa73f2f844cc0315ee1de89011189ec4a",
    2_000_007: "6091117dc0b3dd59fe67bda490b884b6c467b380e173f60530451c35c8a81851",
}


@pytest.fixture(scope="module")
def pairs() -> list[tuple[House, House]]:
    """(classic, contents) houses of the same seeds."""
    return [(generate_house(s), generate_house(s, world="contents")) for s in SEEDS]


def _frames_digest(house: House, seed: int) -> str:
    env = EmbeddedEnv()
    env.load_house(house, "x")
    rng = np.random.default_rng(seed)
    digest = hashlib.sha256()
    cameras = (SimCamera(width=96, height=96), SimCamera(width=128, height=128, hfov_deg=79.0))
    for _ in range(12):
        x, y = env.sample_navigable(rng)
        for camera in cameras:
            obs = render(house, x, y, rng.uniform(-math.pi, math.pi), camera)
            for a in (obs.rgb, obs.depth, obs.semantic, obs.instance):
                digest.update(np.ascontiguousarray(a).tobytes())
    return digest.hexdigest()


@pytest.mark.parametrize("seed", sorted(CLASSIC_FRAMES))
def test_the_classic_world_renders_the_pixels_it_did(seed: int) -> None:
    assert _frames_digest(generate_house(seed), seed) == CLASSIC_FRAMES[seed]


def test_both_worlds_occupy_the_same_cells(pairs: list[tuple[House, House]]) -> None:
    for classic, contents in pairs:
        assert classic.world == "classic" and contents.world == "contents"
        assert np.array_equal(classic.height > 0, contents.height > 0)
        for name in ("semantic", "instance", "room"):
            assert np.array_equal(getattr(classic, name), getattr(contents, name))
        assert [o.bbox_rc for o in classic.objects] == [o.bbox_rc for o in contents.objects]
        assert [o.kind for o in classic.objects] == [o.kind for o in contents.objects]
        assert [r.bbox_rc for r in classic.rooms] == [r.bbox_rc for r in contents.rooms]
        assert not np.array_equal(classic.height, contents.height)  # the shapes differ


def test_the_same_episodes_in_both_worlds() -> None:
    cam = SimCamera(width=32, height=32)
    classic = generate_episodes(EmbeddedEnv(camera=cam), "val", 6, progress=False)
    contents = generate_episodes(
        EmbeddedEnv(camera=cam, world="contents"), "val", 6, progress=False
    )
    assert classic == contents


def test_contents_houses_are_deterministic_by_seed() -> None:
    a, b = generate_house(SEEDS[0], world="contents"), generate_house(SEEDS[0], world="contents")
    assert np.array_equal(a.height, b.height) and np.array_equal(a.surface, b.surface)
    assert a.rooms == b.rooms and a.objects == b.objects
    assert _frames_digest(a, 5) == _frames_digest(b, 5)
    assert _frames_digest(a, 5) != _frames_digest(generate_house(SEEDS[0]), 5)


def test_contents_walls_and_floors_do_not_follow_the_room_type(
    pairs: list[tuple[House, House]],
) -> None:
    patterns: dict[str, set[int]] = {kind: set() for kind in ROOM_TYPES}
    classic_patterns: dict[str, set[int]] = {kind: set() for kind in ROOM_TYPES}
    shared = 0
    for classic, contents in pairs:
        # One pool per house (a room's wall is a pool colour, brightened or dimmed a little)...
        paints = {
            tuple(np.round(np.array(r.look.wall_rgb) / sum(r.look.wall_rgb), 5))
            for r in contents.rooms
        }
        floors = {(r.look.floor_pattern_id, r.look.floor_rgb) for r in contents.rooms}
        assert len(paints) <= POOL_WALLS and len(floors) <= POOL_FLOORS
        for room, twin in zip(contents.rooms, classic.rooms, strict=True):
            patterns[room.kind].add(room.look.floor_pattern_id)
            classic_patterns[twin.kind].add(twin.look.floor_pattern_id)
        by_type = {}
        for room in contents.rooms:
            by_type.setdefault(room.look.floor_rgb, set()).add(room.kind)
        shared += any(len(kinds) > 1 for kinds in by_type.values())
    # ...that every room type draws from: several floor patterns per type, floors shared across
    # types within a house; in the classic world each type has its one pattern.
    for kind in ("bedroom", "bathroom", "kitchen", "living"):
        assert len(patterns[kind]) >= 3, (kind, patterns[kind])
        assert len(classic_patterns[kind]) == 1
    assert shared >= len(pairs) // 2


def test_a_contents_bed_has_a_headboard_and_pillows(pairs: list[tuple[House, House]]) -> None:
    beds = [(h, o) for _, h in pairs for o in h.objects if o.kind == "bed"]
    assert beds
    for house, bed in beds:
        r0, c0, r1, c1 = bed.bbox_rc
        cells = house.height[r0:r1, c0:c1]
        assert (cells > 0).all()
        # The headboard is the tallest part, along the wall the bed's back is against.
        head = {"S": cells[0], "N": cells[-1], "W": cells[:, 0], "E": cells[:, -1]}[bed.facing]
        foot = {"S": cells[-1], "N": cells[0], "W": cells[:, -1], "E": cells[:, 0]}[bed.facing]
        assert np.allclose(head, 1.0) and head.max() == cells.max()
        assert np.allclose(foot, 0.55)  # the mattress
        assert np.isclose(cells, 0.66).any()  # pillows
        surfaces = set(np.unique(house.surface[r0:r1, c0:c1]).tolist())
        assert surfaces == {SURFACE_MAIN, SURFACE_ACCENT, SURFACE_TRIM}


def test_couches_and_toilets_have_their_profiles() -> None:
    res = 0.05
    couch = shapes.detail_parts("couch", shapes.Rect(0, 0, 40, 18), "S", res)
    grid = np.zeros((18, 40))
    for rect, h, _ in couch:
        grid[rect.y0 : rect.y1, rect.x0 : rect.x1] = h
    assert grid[0].min() == pytest.approx(0.85)  # the back along the wall (S: row 0)
    assert grid[-1, 0] == pytest.approx(0.62) and grid[-1, -1] == pytest.approx(0.62)  # arms
    assert grid[-1, 20] == pytest.approx(0.45)  # the seat
    toilet = shapes.detail_parts("toilet", shapes.Rect(0, 0, 9, 14), "W", res)
    grid = np.zeros((9, 14))
    for rect, h, _ in toilet:
        grid[rect.y0 : rect.y1, rect.x0 : rect.x1] = h
    assert grid[4, 0] == pytest.approx(0.78) and grid[4, 8] == pytest.approx(0.42)  # tank, bowl


def test_every_kind_has_a_shape_and_a_style() -> None:
    assert (shapes.MAIN, shapes.ACCENT, shapes.TRIM) == (SURFACE_MAIN, SURFACE_ACCENT, SURFACE_TRIM)
    rect = shapes.Rect(10, 20, 34, 36)
    for kind in KINDS:
        assert kind in STYLES
        for side in ("N", "S", "E", "W", ""):
            parts = shapes.detail_parts(kind, rect, side, 0.05)
            assert parts[0][0] == rect  # the first part covers the footprint
            for part, height, surface in parts:
                assert height > 0 and surface in (SURFACE_MAIN, SURFACE_ACCENT, SURFACE_TRIM)
                assert rect.x0 <= part.x0 and part.x1 <= rect.x1
                assert rect.y0 <= part.y0 and part.y1 <= rect.y1


def test_a_contents_table_shows_its_legs_and_the_floor_beneath() -> None:
    house = House.empty_room(4.0, 4.0)
    house.world = "contents"
    table = house.add_object("dining_table", (1.2, 3.0, 2.8, 3.9))
    cam = SimCamera(width=128, height=128)
    obs = render(house, 2.0, 1.2, math.pi / 2, cam)
    surface, objects = render_surfaces(house, 2.0, 1.2, math.pi / 2, cam)
    mine = objects == table.id
    assert (obs.semantic[mine] == obs.semantic[mine][0]).all()
    rows = np.flatnonzero(mine.any(axis=1))
    low = rows[-3]  # a row beneath the table top: legs at the ends, the floor between
    cols = np.flatnonzero(mine[low])
    legs = obs.rgb[low, cols[:2]].astype(int)
    between = obs.rgb[low, cols[len(cols) // 2]].astype(int)
    floor = obs.rgb[-1, cam.width // 2].astype(int)
    assert np.abs(legs - between).max() > 20
    assert np.abs(between - floor).sum() < np.abs(legs[0] - floor).sum()
    top = obs.rgb[rows[0] + 1, cols[len(cols) // 2]].astype(int)  # the top's edge: the wood
    assert np.abs(top - legs[0]).max() <= 25
    assert set(np.unique(surface[mine]).tolist()) == {SURFACE_MAIN}


def test_the_world_option_reaches_the_env() -> None:
    parser = argparse.ArgumentParser()
    add_sim_options(parser)
    args = parser.parse_args(["--world", "contents", "--resolution", "32"])
    env = env_factory(sim_options(args))()
    assert isinstance(env, EmbeddedEnv) and env.world == "contents"
    env.load(env.scenes("val")[0])
    assert env.house.world == "contents"
    assert parser.parse_args([]).world == "classic"
    assert env_factory(sim_options(parser.parse_args([])))().world == "classic"
    noisy = parser.parse_args(["--world", "contents", "--look-noise", "0.5"])
    with pytest.raises(SimulatorUnavailable, match="classic"):
        env_factory(sim_options(noisy))
    # paint-swap in the contents world: its walls and floors drawn again (repaint).
    swapped = env_factory(sim_options(args, world_control="paint-swap"))()
    swapped.load(swapped.scenes("val")[0])
    assert swapped.house.rooms == repaint(env.house).rooms
    with pytest.raises(ValueError, match="unknown world"):
        EmbeddedEnv(world="painted")


def test_recolour_target_works_in_the_contents_world() -> None:
    house = generate_house(SEEDS[0], world="contents")
    recoloured = recolour_target(house, "bed")
    donor = next(o for o in house.objects if o.category == "chair")
    for before, after in zip(house.objects, recoloured.objects, strict=True):
        if before.category == "bed":
            assert (after.rgb, after.accent_rgb, after.trim_rgb) == (
                donor.rgb,
                donor.accent_rgb,
                donor.trim_rgb,
            )
        else:
            assert after == before
    assert recoloured.world == "contents"


TOUR_CAMERA = SimCamera(width=32, height=32)


def contents_tours(tmp_path: Path) -> Path:
    """One short tour of the first video house in the contents world, in tmp_path/tours."""
    from sim_runner.learning.tours.walker import generate_tours

    out = tmp_path / "tours"
    generate_tours(
        out, houses=1, tours_per_house=1, max_steps=5, camera=TOUR_CAMERA,
        house_world="contents", progress=False,
    )  # fmt: skip
    return out


def test_tours_record_the_world_and_walk_in_it(tmp_path: Path) -> None:
    from sim_runner.learning.tours.data import load_tours

    cam, out = TOUR_CAMERA, contents_tours(tmp_path)
    data = load_tours(out)
    assert data.manifest["config"]["world"] == "contents"
    env = EmbeddedEnv(camera=cam, world="contents")
    env.load(data.manifest["scenes"][int(data.scene[0])])
    view = env.view(tuple(data.xy[0]), float(data.heading[0]))
    assert np.array_equal(data.rgb(np.arange(1))[0, 0], view.rgb)


def test_contents_kinds_draw_their_colours_from_one_pool() -> None:
    """Over many houses every kind's main colour is as bright and as saturated on average as
    any other's (in the classic world toilets are white and chairs black)."""
    draws = [ContentsLooks(np.random.default_rng(s)).kinds for s in range(400)]
    for channel in (1, 2):  # saturation, value
        means = [np.mean([d[kind][0][channel] for d in draws]) for kind in KINDS]
        assert max(means) - min(means) < 0.1
    classic_values = [KIND_LOOK[kind][0][2] for kind in KINDS]
    assert max(classic_values) - min(classic_values) > 0.5


def test_tours_of_the_contents_world_export_in_that_world(tmp_path: Path) -> None:
    av = pytest.importorskip("av")
    from sim_runner.learning.tours.data import load_tours
    from sim_runner.learning.videos.export import export_tours

    out = contents_tours(tmp_path)
    manifest = export_tours(out, tmp_path / "mp4", substeps=1, progress=False)
    assert manifest["world"] == "contents"
    with av.open(str(tmp_path / "mp4" / manifest["videos"][0]["video"])) as c:
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    data = load_tours(out)
    recorded = data.rgb(np.arange(len(data)))[:, 0]
    assert len(frames) == len(recorded)
    assert max(np.abs(a.astype(int) - b).max() for a, b in zip(frames, recorded, strict=True)) <= 2
