"""The raycaster: exact depths in known rooms, occlusion, semantics, turning, determinism."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from client.vocabulary import CATEGORIES
from sim_runner.embedded.generate import generate_house
from sim_runner.embedded.house import WALL_HEIGHT_M, House, split_seeds
from sim_runner.embedded.render import render
from sim_runner.nav_env import SimCamera

CAM = SimCamera(width=128, height=128, hfov_deg=90.0, height_m=0.88)


def _room() -> House:
    """A 6 m x 12 m room; a camera at (1, 6) facing +x sees the far wall (x = 6) across the
    whole field of view (the side walls are 6 m away, beyond the 45 degree edge rays)."""
    return House.empty_room(6.0, 12.0)


def _floor_depth(v: int, cam: SimCamera = CAM) -> float:
    """z-depth of the floor at pixel row v (below the horizon), the same in every column."""
    return cam.height_m * cam.focal_px / (v + 0.5 - cam.height / 2)


def test_output_types_and_shapes() -> None:
    cam = SimCamera(width=96, height=64, hfov_deg=79.0)
    obs = render(_room(), 1.0, 6.0, 0.0, cam)
    assert obs.rgb.shape == (64, 96, 3) and obs.rgb.dtype == np.uint8
    assert obs.depth.shape == (64, 96) and obs.depth.dtype == np.float32
    assert obs.semantic.shape == (64, 96) and obs.semantic.dtype == np.int16
    assert obs.instance.shape == (64, 96) and obs.instance.dtype == np.int32
    assert (obs.depth > 0).all()  # a closed room: every pixel sees something in range
    assert (obs.semantic == -1).all() and (obs.instance == -1).all()


def test_fronto_parallel_wall_has_constant_z_depth() -> None:
    obs = render(_room(), 1.0, 6.0, 0.0, CAM)
    # Rows near the horizon see the wall in every column, at z-depth 5 m.
    for v in range(CAM.height // 2 - 8, CAM.height // 2 + 8):
        np.testing.assert_allclose(obs.depth[v], 5.0, atol=1e-4)
    # Facing -y from (3, 2): the wall at y = 0 is 2 m away.
    obs = render(_room(), 3.0, 2.0, -math.pi / 2, CAM)
    np.testing.assert_allclose(obs.depth[CAM.height // 2], 2.0, atol=1e-4)


def test_floor_and_ceiling_rows_at_the_expected_depth() -> None:
    obs = render(_room(), 1.0, 6.0, 0.0, CAM)
    for v in range(CAM.height - 20, CAM.height):  # floor within 5 m
        np.testing.assert_allclose(obs.depth[v], _floor_depth(v), rtol=1e-4)
    f = CAM.focal_px
    for v in range(0, 20):  # the ceiling, 2.5 m up
        want = (WALL_HEIGHT_M - CAM.height_m) * f / (CAM.height / 2 - v - 0.5)
        np.testing.assert_allclose(obs.depth[v], want, rtol=1e-4)
    # Floor, walls and ceiling look different.
    floor, wall, ceiling = obs.rgb[-1, 64], obs.rgb[64, 64], obs.rgb[0, 64]
    assert np.abs(floor.astype(int) - wall).max() > 20
    assert np.abs(ceiling.astype(int) - wall).max() > 20


def test_box_in_front_shows_its_category_and_instance() -> None:
    house = _room()
    chair = house.add_object("chair", (3.0, 5.75, 3.5, 6.25))  # 0.9 m: above the camera
    obs = render(house, 1.0, 6.0, 0.0, CAM)
    centre = CAM.width // 2
    for v in (CAM.height // 2 - 1, CAM.height // 2 + 5):
        assert obs.semantic[v, centre] == CATEGORIES.index("chair")
        assert obs.instance[v, centre] == chair.id
        assert obs.depth[v, centre] == pytest.approx(2.0, abs=1e-4)
    # Its half-width of 0.25 m at 2 m spans about 2 * 0.25 / 2 * f = 16 columns.
    row = obs.semantic[CAM.height // 2 + 5]
    assert 14 <= (row == CATEGORIES.index("chair")).sum() <= 18
    # Far above the box: the wall behind.
    assert obs.semantic[5, centre] == -1 and obs.instance[5, centre] == -1


def test_tall_object_hides_the_wall_up_to_its_top_edge() -> None:
    house = _room()
    house.add_object("wardrobe", (3.0, 5.0, 3.6, 7.0))  # 2.0 m tall, front face 2 m away
    obs = render(house, 1.0, 6.0, 0.0, CAM)
    centre, horizon, f = CAM.width // 2, CAM.height // 2, CAM.focal_px
    slope = (horizon - np.arange(CAM.height) - 0.5) * (f / np.hypot(f, 0.5)) / f
    front = (slope > -CAM.height_m / 2.0) & (slope < (2.0 - CAM.height_m) / 2.0 - 1e-3)
    above = (slope > (2.0 - CAM.height_m) / 2.0 + 1e-3) & (slope < (2.5 - CAM.height_m) / 5.0)
    np.testing.assert_allclose(obs.depth[front, centre], 2.0, atol=1e-4)
    np.testing.assert_allclose(obs.depth[above, centre], 5.0, atol=1e-4)


def test_low_object_does_not_hide_the_wall_above_it() -> None:
    house = _room()
    bed = house.add_object("bed", (2.0, 5.0, 4.0, 7.0))  # 0.6 m, below the 0.88 m camera
    obs = render(house, 1.0, 6.0, 0.0, CAM)
    centre = CAM.width // 2
    horizon = CAM.height // 2
    # Just below the horizon the ray passes over the bed and reaches the wall.
    assert obs.semantic[horizon, centre] == -1
    assert obs.depth[horizon, centre] == pytest.approx(5.0, abs=1e-4)
    # The bed's top and front face, lower down.
    top_rows = np.nonzero(obs.semantic[:, centre] == CATEGORIES.index("bed"))[0]
    assert len(top_rows) > 5 and (obs.instance[top_rows, centre] == bed.id).all()
    # The top surface: depth grows toward the horizon up to the far edge (x = 4, 3 m away).
    d = obs.depth[top_rows, centre]
    assert d.max() <= 3.0 + 1e-4 and d.min() >= 1.0 - 1e-4
    # The front face at x = 2 (1 m) for rows whose ray is below 0.6 m there.
    face = [v for v in top_rows if CAM.height_m + (horizon - v - 0.5) / CAM.focal_px < 0.6]
    np.testing.assert_allclose(obs.depth[face, centre], 1.0, atol=1e-4)
    # Rows below the bed's front edge see the floor again.
    assert obs.depth[-1, centre] == pytest.approx(_floor_depth(CAM.height - 1), rel=1e-4)


def test_turning_30_degrees_shifts_the_view_consistently() -> None:
    house = _room()
    house.add_object("wardrobe", (4.5, 7.0, 5.5, 7.6))
    cam = SimCamera(width=256, height=8)
    f, w = cam.focal_px, cam.width
    du = np.arange(w) + 0.5 - w / 2
    row = cam.height // 2 - 1  # just above the horizon: walls and the wardrobe

    def horizontal(heading: float) -> tuple[np.ndarray, np.ndarray]:
        obs = render(house, 2.0, 6.0, heading, cam)
        angle = heading - np.arctan2(du, f)
        return angle, obs.depth[row] * np.hypot(f, du) / f

    a0, r0 = horizontal(0.0)
    a1, r1 = horizontal(math.radians(30.0))
    # The same world directions, seen before and after the turn, are equally far.
    overlap = (a0 >= a1.min()) & (a0 <= a1.max())
    r1_at_a0 = np.interp(a0[overlap], a1[::-1], r1[::-1])
    close = np.isclose(r1_at_a0, r0[overlap], rtol=0.02)
    assert close.mean() > 0.95  # all but the few columns at the wardrobe's edges
    assert overlap.sum() > w // 2


def test_twelve_turns_give_the_same_image_and_renders_are_deterministic() -> None:
    house = generate_house(split_seeds("test", 1)[0])
    x, y = house.rooms[0].bbox_xy[0] + 1.0, house.rooms[0].bbox_xy[1] + 1.0
    a = render(house, x, y, 0.3, CAM)
    b = render(house, x, y, 0.3 + 12 * math.radians(30.0), CAM)
    c = render(generate_house(house.seed), x, y, 0.3, CAM)  # same seed, a fresh house
    for name in ("rgb", "depth", "semantic", "instance"):
        np.testing.assert_array_equal(getattr(a, name), getattr(c, name))
        # 2 pi added to the heading moves rays by float rounding only: at most a pixel on a
        # boundary may flip.
        same = np.isclose(getattr(a, name), getattr(b, name), atol=1e-3)
        assert same.mean() > 0.999
    assert len(np.unique(a.rgb.reshape(-1, 3), axis=0)) > 50  # textured, shaded


def test_doorway_shows_the_room_beyond() -> None:
    # In a generated house, a camera in a doorway's middle looking through it sees far.
    house = generate_house(split_seeds("test", 2)[1])
    door = next(d for d in house.doors if not d.open_plan)
    r0, c0, r1, c1 = door.bbox_rc
    x = house.origin_xy[0] + (c0 + c1) / 2 * house.resolution_m
    y = house.origin_xy[1] + (r0 + r1) / 2 * house.resolution_m
    heading = 0.0 if (r1 - r0) > (c1 - c0) else math.pi / 2  # across the wall
    for h in (heading, heading + math.pi):
        obs = render(house, x, y, h, CAM)
        assert obs.depth[CAM.height // 2, CAM.width // 2] > 0.5


def test_a_deferred_colour_image_is_the_one_an_immediate_read_gives() -> None:
    house = generate_house(split_seeds("val", 1)[0])
    rng = np.random.default_rng(3)
    poses = [
        (5.0 + rng.uniform(-2, 2), 5.0 + rng.uniform(-2, 2), rng.uniform(-3, 3)) for _ in range(6)
    ]
    deferred = [render(house, *pose, CAM) for pose in poses]
    assert not any(obs.rgb_made for obs in deferred)
    # Other frames in between: a deferred image depends on its own pose only.
    for obs, pose in zip(reversed(deferred), reversed(poses), strict=True):
        now = render(house, *pose, CAM)
        assert np.array_equal(now.rgb, obs.rgb)
        assert obs.rgb_made and obs.rgb is obs.rgb  # made once
    copy = pickle.loads(pickle.dumps(render(house, *poses[0], CAM)))
    assert copy.rgb_made and np.array_equal(copy.rgb, deferred[0].rgb)
    with pytest.raises(AttributeError, match="read-only"):
        deferred[0].depth = np.zeros(1)
