"""Tests for client.mapping: depth frames rendered analytically, maps checked in world metres."""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence

import numpy as np
import pytest

from client.grid import OccupancyGrid
from client.mapping import (
    CameraIntrinsics,
    MapperConfig,
    OccupancyMapper,
)

CAM_H = 0.88
RES = 0.05
INTR = CameraIntrinsics(128, 128)  # HFOV 90, f = 64


def render(
    intr: CameraIntrinsics,
    walls: Sequence[tuple[float, tuple[float, float], tuple[float, float]]] = (),
    floor: bool = True,
    pitch: float = 0.0,
    cam_h: float = CAM_H,
) -> np.ndarray:
    """Ray-cast a z-depth image (H, W) float32 of a floor and upright walls facing the camera.

    A wall is (ahead_m, (left_min, left_max), (height_min, height_max)) in the agent's frame:
    the plane `ahead_m` in front of the camera, bounded laterally (+ = left) and in height above
    the floor. Pixels that hit nothing read 0 (no return).
    """
    f = intr.focal_px
    u = (np.arange(intr.width) + 0.5 - intr.width / 2) / f
    v = (np.arange(intr.height) + 0.5 - intr.height / 2) / f
    a, b = np.meshgrid(u, v)
    # Ray per unit z-depth in the camera frame (x right, y down, z forward), then rotated into
    # the level frame (ahead, left, up) by the pitch (positive = optical axis tilted up).
    rays = np.stack([a, b, np.ones_like(a)], axis=-1)
    cp, sp = math.cos(pitch), math.sin(pitch)
    to_level = np.array(
        [
            [0.0, sp, cp],  # ahead
            [-1.0, 0.0, 0.0],  # left
            [0.0, -cp, sp],  # up
        ]
    )
    ahead, left, up = np.moveaxis(rays @ to_level.T, -1, 0)
    depth = np.full(a.shape, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        if floor:
            z = np.where(up < 0, -cam_h / up, np.inf)
            depth = np.minimum(depth, z)
        for d, (l0, l1), (h0, h1) in walls:
            z = np.where(ahead > 0, d / ahead, np.inf)
            lat, h = left * z, cam_h + up * z
            hit = (lat >= l0) & (lat <= l1) & (h >= h0) & (h <= h1)
            depth = np.minimum(depth, np.where(hit, z, np.inf))
    depth[~np.isfinite(depth)] = 0.0
    return depth.astype(np.float32)


def cell_value(grid: OccupancyGrid, x: float, y: float) -> int:
    r, c = grid.world_to_cell(x, y)
    return int(grid.data[r, c])


def obstacle_xy(grid: OccupancyGrid) -> np.ndarray:
    """(N, 2) world centres of the obstacle cells."""
    rows, cols = np.nonzero(grid.data == 100)
    return np.stack(
        [grid.origin_xy[0] + (cols + 0.5) * RES, grid.origin_xy[1] + (rows + 0.5) * RES], axis=1
    )


def to_world(pose: tuple[float, float, float], ahead: float, left: float) -> tuple[float, float]:
    x, y, h = pose
    return (
        x + ahead * math.cos(h) - left * math.sin(h),
        y + ahead * math.sin(h) + left * math.cos(h),
    )


def mapped(depth: np.ndarray, pose=(0.0, 0.0, 0.0), pitch: float = 0.0, **cfg) -> OccupancyGrid:
    m = OccupancyMapper(INTR, MapperConfig(**cfg))
    m.integrate(depth, pose, camera_pitch_rad=pitch)
    return m.grid()


FULL_WALL = (2.02, (-10.0, 10.0), (0.0, 2.5))


def test_focal_length() -> None:
    assert INTR.focal_px == pytest.approx(64.0)
    assert CameraIntrinsics(100, 40, math.radians(60)).focal_px == pytest.approx(
        50.0 / math.tan(math.radians(30))
    )


def test_grid_format_and_geometry() -> None:
    m = OccupancyMapper(INTR, center_xy=(3.0, -1.0))
    m.integrate(render(INTR, [FULL_WALL]), (3.0, -1.0, 0.0))
    g = m.grid()
    assert isinstance(g, OccupancyGrid)
    assert g.data.dtype == np.int8
    assert g.shape == (800, 800) == m.shape
    assert set(np.unique(g.data).tolist()) == {-1, 0, 100}
    assert g.resolution_m == RES
    assert g.origin_xy == pytest.approx((3.0 - 20.0, -1.0 - 20.0))


def test_flat_wall_heading_zero() -> None:
    g = mapped(render(INTR, [FULL_WALL]))
    obs = obstacle_xy(g)
    # z-depth, not ray length: the wall is straight, at x = 2.02, even at the image's edges.
    assert np.all(np.abs(obs[:, 0] - 2.02) <= RES)
    assert obs[:, 1].min() < -1.8 and obs[:, 1].max() > 1.8
    for y in (-1.5, -0.5, 0.0, 0.7, 1.5):
        assert cell_value(g, 2.02, y) == 100
    # Free between the camera and the wall (the blind zone under the camera included) ...
    for x in (0.1, 0.5, 1.0, 1.5, 1.9):
        for slope in (-0.6, 0.0, 0.6):  # inside the +-45 degree field of view
            assert cell_value(g, x, slope * x) == 0, (x, slope)
    # ... unknown behind it, from the very next cell on, and outside the field of view.
    for y in np.linspace(-1.9, 1.9, 39):
        assert cell_value(g, 2.08, y) == -1, y
    for x, y in ((2.2, 0.0), (3.0, 0.5), (4.5, -1.0), (-0.5, 0.0), (1.0, 1.5), (1.0, -1.5)):
        assert cell_value(g, x, y) == -1, (x, y)


@pytest.mark.parametrize("heading", [0.0, math.pi / 2, 2.0, -2.7])
def test_pillar_lands_at_world_position(heading: float) -> None:
    pose = (1.3, -0.7, heading)
    pillar = (2.0, (0.45, 0.55), (0.0, 2.0))  # 2 m ahead, 0.5 m to the left
    g = mapped(render(INTR, [pillar]), pose)
    obs = obstacle_xy(g)
    assert len(obs) > 0
    ex, ey = to_world(pose, 2.0, 0.5)
    dist = np.hypot(obs[:, 0] - ex, obs[:, 1] - ey)
    # Every obstacle cell is on the 10 cm pillar face, within one cell.
    assert dist.max() <= 0.05 + RES * math.sqrt(2)
    assert cell_value(g, ex, ey) == 100
    # Floor beside the pillar is seen free; the floor in its shadow is not.
    assert cell_value(g, *to_world(pose, 3.0, -0.5)) == 0
    assert cell_value(g, *to_world(pose, 3.0, 0.75)) == -1


def test_carving_stops_at_the_nearest_obstacle() -> None:
    # A low box 1 m ahead; the wall behind it shows above it, the floor between them doesn't.
    box = (1.02, (-0.3, 0.3), (0.0, 0.5))
    g = mapped(render(INTR, [box, FULL_WALL]))
    assert cell_value(g, 1.02, 0.0) == 100
    assert cell_value(g, 2.02, 0.0) == 100
    assert cell_value(g, 0.6, 0.0) == 0
    for x in (1.2, 1.5, 1.9):
        assert cell_value(g, x, 0.0) == -1, x
    assert cell_value(g, 1.5, 0.8) == 0  # beside the box the floor is seen


def test_image_right_side_is_negative_lateral() -> None:
    # A post seen only in the right half of the image.
    depth = render(INTR, [(1.5, (-10.0, 10.0), (0.0, 2.0))], floor=False)
    depth[:, : INTR.width // 2 + 20] = 0.0
    g0 = mapped(depth, (0.0, 0.0, 0.0))
    obs0 = obstacle_xy(g0)
    assert len(obs0) > 0 and np.all(obs0[:, 1] < 0)  # right of an agent facing +x: y < 0
    g90 = mapped(depth, (0.0, 0.0, math.pi / 2))
    obs90 = obstacle_xy(g90)
    assert len(obs90) > 0 and np.all(obs90[:, 0] > 0)  # right of an agent facing +y: x > 0
    assert np.all(np.abs(obs90[:, 1] - 1.5) <= RES)


def test_floor_is_not_obstacle() -> None:
    g = mapped(render(INTR))
    assert not np.any(g.data == 100)
    assert cell_value(g, 1.0, 0.0) == 0 and cell_value(g, 4.5, 0.0) == 0
    assert cell_value(g, 5.5, 0.0) == -1  # beyond max_depth_m


@pytest.mark.parametrize(
    ("heights", "is_obstacle"),
    [
        ((0.0, 0.15), False),  # a threshold or a rug: floor
        ((1.1, 2.5), False),  # a shelf above camera height + margin: overhead
        ((0.3, 0.9), True),
    ],
)
def test_height_band(heights: tuple[float, float], is_obstacle: bool) -> None:
    g = mapped(render(INTR, [(2.02, (-0.5, 0.5), heights)]))
    assert bool(np.any(g.data == 100)) is is_obstacle
    assert cell_value(g, 2.02, 0.0) == (100 if is_obstacle else 0)


def test_overhead_points_alone_carve_nothing() -> None:
    # Rays that only hit something above the obstacle band prove nothing about the floor.
    g = mapped(render(INTR, [(2.02, (-10.0, 10.0), (1.1, 2.5))], floor=False))
    assert np.all(g.data == -1)


def test_stray_point_needs_a_second_observation() -> None:
    depth = np.zeros((INTR.height, INTR.width), np.float32)
    depth[64, 80] = 2.0  # 2 m ahead, at about camera height, right of centre
    m = OccupancyMapper(INTR)
    m.integrate(depth, (0.0, 0.0, 0.0))
    assert not np.any(m.grid().data == 100)
    m.integrate(depth, (0.0, 0.0, 0.0))  # counts accumulate over frames
    obs = obstacle_xy(m.grid())
    assert len(obs) == 1
    assert obs[0] == pytest.approx([2.0, -(80 + 0.5 - 64) * 2.0 / 64], abs=RES)


def test_threshold_is_configurable() -> None:
    depth = np.zeros((INTR.height, INTR.width), np.float32)
    depth[64, 80] = 2.0
    assert np.any(mapped(depth, obstacle_points=1).data == 100)


def test_pitched_camera() -> None:
    pitch = -0.35  # looking down
    depth = render(INTR, [FULL_WALL], pitch=pitch)
    g = mapped(depth, pitch=pitch)
    obs = obstacle_xy(g)
    assert len(obs) > 0 and np.all(np.abs(obs[:, 0] - 2.02) <= RES)
    assert cell_value(g, 1.0, 0.0) == 0
    # The test can fail: ignoring the pitch misplaces the wall and raises floor points.
    wrong = obstacle_xy(mapped(depth, pitch=0.0))
    assert np.abs(wrong[:, 0] - 2.02).max() > 0.5


def test_invalid_depth_is_ignored() -> None:
    depth = render(INTR, [FULL_WALL])
    bad = depth.copy()
    rng = np.random.default_rng(0)
    rows, cols = rng.integers(0, 128, (2, 400))
    bad[rows[:100], cols[:100]] = 0.0
    bad[rows[100:200], cols[100:200]] = np.nan
    bad[rows[200:300], cols[200:300]] = np.inf
    bad[rows[300:350], cols[300:350]] = -np.inf
    bad[rows[350:], cols[350:]] = 0.05  # nearer than min_depth_m
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        g = mapped(bad)
        empty = mapped(np.full((128, 128), np.nan, np.float32))
    assert np.all(np.abs(obstacle_xy(g)[:, 0] - 2.02) <= RES)
    assert np.all(empty.data == -1)


def test_depth_shape() -> None:
    m = OccupancyMapper(INTR)
    m.integrate(render(INTR, [FULL_WALL])[:, :, None], (0.0, 0.0, 0.0))  # Habitat's (H, W, 1)
    assert np.any(m.grid().data == 100)
    with pytest.raises(ValueError, match="shape"):
        m.integrate(np.ones((64, 128), np.float32), (0.0, 0.0, 0.0))


def test_non_finite_pose_is_rejected() -> None:
    m = OccupancyMapper(INTR)
    depth = render(INTR, [FULL_WALL])
    with pytest.raises(ValueError, match="finite"):
        m.integrate(depth, (0.0, math.nan, 0.0))
    with pytest.raises(ValueError, match="finite"):
        m.integrate(depth, (0.0, 0.0, 0.0), camera_pitch_rad=math.inf)
    with pytest.raises(ValueError, match="finite"):
        m.mark_visited(math.inf, 0.0)
    with pytest.raises(ValueError, match="finite"):
        m.mark_collision(0.0, 0.0, math.nan)
    assert np.all(m.grid().data == -1)


def test_points_off_the_map_are_dropped() -> None:
    m = OccupancyMapper(INTR, MapperConfig(size_m=3.0))  # x, y in [-1.5, 1.5]
    m.integrate(render(INTR, [FULL_WALL]), (0.0, 0.0, 0.0))  # the wall is off the map
    g = m.grid()
    assert g.shape == (60, 60)
    assert not np.any(g.data == 100) and cell_value(g, 1.4, 0.0) == 0
    m.integrate(render(INTR, [FULL_WALL]), (30.0, 30.0, 1.0))  # the agent itself off the map
    m.integrate(render(INTR, [FULL_WALL]), (-4.0e9, 1.0e12, 1.0))
    assert not np.any(m.grid().data == 100)
    m.integrate(render(INTR, [(1.02, (-10.0, 10.0), (0.0, 2.5))]), (0.0, 0.0, 0.0))
    assert np.all(np.abs(obstacle_xy(m.grid())[:, 0] - 1.02) <= RES)


def test_mark_visited_clears_obstacles() -> None:
    m = OccupancyMapper(INTR)
    depth = render(INTR, [FULL_WALL])
    m.integrate(depth, (0.0, 0.0, 0.0))
    assert cell_value(m.grid(), 2.02, 0.0) == 100
    m.mark_visited(2.02, 0.0)
    g = m.grid()
    assert cell_value(g, 2.02, 0.0) == 0
    assert cell_value(g, 2.02, 0.08) == 0  # within agent_radius_m
    assert cell_value(g, 2.02, 0.3) == 100
    m.integrate(depth, (0.0, 0.0, 0.0))  # the agent stood there: later frames don't undo it
    assert cell_value(m.grid(), 2.02, 0.0) == 0
    m.mark_visited(-5.0, 7.0)  # unseen cells become free too
    assert cell_value(m.grid(), -5.0, 7.0) == 0


@pytest.mark.parametrize("heading", [0.0, math.pi / 2, 0.6])
def test_mark_collision_marks_cells_ahead(heading: float) -> None:
    m = OccupancyMapper(INTR, MapperConfig(agent_radius_m=0.18))
    pose = (0.4, -0.3, heading)
    m.mark_collision(*pose)
    g = m.grid()
    for lat in (-0.09, 0.0, 0.09):
        for ahead in (0.22, 0.245):
            assert cell_value(g, *to_world(pose, ahead, lat)) == 100, (ahead, lat)
    obs = obstacle_xy(g)
    # Local coordinates of the marked cells: only the band from the radius to 10 cm beyond
    # it, 20 cm wide, and none within the agent's radius.
    dx, dy = obs[:, 0] - pose[0], obs[:, 1] - pose[1]
    ahead = dx * math.cos(heading) + dy * math.sin(heading)
    lat = -dx * math.sin(heading) + dy * math.cos(heading)
    slack = RES * math.sqrt(2) / 2
    assert ahead.min() >= 0.18 - slack and ahead.max() <= 0.28 + slack
    assert np.abs(lat).max() <= 0.10 + slack
    assert np.hypot(dx, dy).min() > 0.18
    assert cell_value(g, *to_world(pose, 0.35, 0.0)) == -1
    m.mark_visited(*to_world(pose, 0.22, 0.0))  # later evidence wins
    assert cell_value(m.grid(), *to_world(pose, 0.22, 0.0)) == 0


@pytest.mark.parametrize("heading", [0.0, 0.6, 2.3])
def test_collision_marks_survive_the_visit_where_the_agent_stands(heading: float) -> None:
    """A blocked agent marks the band beyond its disk; marking its footprint visited (as
    after every action) keeps every mark, and its own cell stays plannable."""
    from service.planning import traversible_mask

    m = OccupancyMapper(INTR, MapperConfig(agent_radius_m=0.18))
    x, y = 0.43, -0.27
    m.mark_visited(x, y)
    m.mark_collision(x, y, heading)
    marked = int((m.grid().data == 100).sum())
    assert marked >= 8
    for _ in range(3):  # it stays there, turning
        m.mark_visited(x, y)
    g = m.grid()
    assert int((g.data == 100).sum()) == marked
    i, j = g.world_to_cell(x, y)
    assert traversible_mask(g, 0.15)[i, j]


def test_reset() -> None:
    m = OccupancyMapper(INTR)
    m.integrate(render(INTR, [FULL_WALL]), (0.0, 0.0, 0.0))
    m.mark_visited(0.0, 0.0)
    m.mark_collision(0.0, 0.0, 0.0)
    m.reset()
    assert np.all(m.grid().data == -1)


def test_frames_accumulate_across_poses() -> None:
    m = OccupancyMapper(INTR)
    # A square room 4 m wide seen from its centre in four directions.
    for k in range(4):
        m.integrate(render(INTR, [(2.02, (-10.0, 10.0), (0.0, 2.5))]), (0.0, 0.0, k * math.pi / 2))
    g = m.grid()
    for x, y in ((2.02, 0.0), (-2.02, 0.5), (0.3, 2.02), (-0.7, -2.02)):
        assert cell_value(g, x, y) == 100, (x, y)
    for x, y in ((1.0, 1.0), (-1.5, 0.3), (0.0, -1.9)):
        assert cell_value(g, x, y) == 0, (x, y)


def test_crop_to_known_equals_cropping_the_whole_grid() -> None:
    """The incremental known box gives exactly grid().crop_to_known(), at every step."""
    rng = np.random.default_rng(7)
    m = OccupancyMapper(INTR, MapperConfig(size_m=16.0))
    assert m.crop_to_known().shape == m.grid().shape  # nothing known: the whole grid
    walls = [
        (2.02, (-10.0, 10.0), (0.0, 2.5)),
        (0.9, (-0.3, 0.2), (0.1, 0.6)),  # a low box, partly below the obstacle band
        (1.4, (0.4, 1.5), (0.0, 2.5)),
    ]
    for step in range(30):
        pose = (*rng.uniform(-2.0, 2.0, 2), rng.uniform(-math.pi, math.pi))
        m.integrate(render(INTR, walls[: 1 + step % 3]), pose)
        if step % 4 == 1:
            m.mark_visited(*pose[:2])
        if step % 5 == 2:
            m.mark_collision(*pose)
        full = m.grid()
        for margin, include in ((1.0, []), (0.3, [(7.9, -7.9)]), (0.0, [(30.0, 30.0)])):
            want = full.crop_to_known(margin, include_xy=include)
            got = m.crop_to_known(margin, include_xy=include)
            assert got.origin_xy == pytest.approx(want.origin_xy, abs=1e-12)
            np.testing.assert_array_equal(got.data, want.data)
        r0, c0 = rng.integers(-20, 300, 2)
        np.testing.assert_array_equal(
            m.window(r0, r0 + 50, c0, c0 + 70).data, full.crop(r0, r0 + 50, c0, c0 + 70).data
        )
    h, w = m.crop_to_known(0.0).shape
    assert h < full.shape[0] and w < full.shape[1]  # the box is not the whole map
