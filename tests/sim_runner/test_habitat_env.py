"""The Habitat backend: frame conversions always; the simulator itself when habitat-sim is there.

The tests that need habitat_sim run against a real scene named by HABITAT_TEST_SCENE (a .glb such
as habitat's test scene skokloster-castle.glb, or a Gibson / MP3D scene; HABITAT_TEST_DATASET_CONFIG
optionally names its scene dataset config). habitat_sim is never faked.
"""

from __future__ import annotations

import importlib.util
import itertools
import math
import os

import numpy as np
import pytest

from client.vocabulary import CATEGORIES, FORWARD_STEP_M, TURN_RAD
from sim_runner.habitat_categories import DEFAULT_CATEGORY_MAP, target_category
from sim_runner.habitat_env import HabitatEnv
from sim_runner.habitat_geometry import (
    footprint_candidates,
    habitat_to_world,
    heading_to_quaternion,
    lookup_ids,
    nearest_ring,
    quaternion_to_heading,
    rotate_by_quaternion,
    topdown_view_to_grid,
    world_to_habitat,
)
from sim_runner.nav_env import AgentState, NavEnv

HABITAT_MISSING = "habitat-sim is not installed (conda only); the Habitat backend is untested here"
HAS_HABITAT = importlib.util.find_spec("habitat_sim") is not None


# ---- an independent quaternion algebra (Hamilton product), [x, y, z, w] ---------------------


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


def qrotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    conj = np.array([-q[0], -q[1], -q[2], q[3]])
    return qmul(qmul(q, np.array([*v, 0.0])), conj)[:3]


def about_y(angle: float) -> np.ndarray:
    return np.array([0.0, math.sin(angle / 2), 0.0, math.cos(angle / 2)])


def world_direction_in_habitat(dx: float, dy: float) -> np.ndarray:
    return world_to_habitat(dx, dy, 0.0) - world_to_habitat(0.0, 0.0, 0.0)


def angle_diff(a: float, b: float) -> float:
    return abs(math.remainder(a - b, 2 * math.pi))


HABITAT_FORWARD = np.array([0.0, 0.0, -1.0])  # the agent's and cameras' local forward


# ---- frames -----------------------------------------------------------------------------------


@pytest.mark.parametrize("x, y, h", [(0.0, 0.0, 0.0), (1.5, -2.25, 0.1), (-7.0, 3.0, 3.2)])
def test_position_round_trip(x: float, y: float, h: float) -> None:
    p = world_to_habitat(x, y, h)
    assert p.shape == (3,)
    assert p[1] == pytest.approx(h)  # y_h is up
    assert habitat_to_world(p) == pytest.approx((x, y))
    assert world_to_habitat(*habitat_to_world((x, h, -y)), h) == pytest.approx([x, h, -y])


def test_world_axes_in_habitat() -> None:
    assert world_direction_in_habitat(1.0, 0.0) == pytest.approx([1.0, 0.0, 0.0])  # +x = +x_h
    assert world_direction_in_habitat(0.0, 1.0) == pytest.approx([0.0, 0.0, -1.0])  # +y = -z_h
    # Right-handed both ways: x_world x y_world = up, i.e. +x_h x -z_h = +y_h.
    up = np.cross(world_direction_in_habitat(1.0, 0.0), world_direction_in_habitat(0.0, 1.0))
    assert up == pytest.approx([0.0, 1.0, 0.0])


def test_heading_zero_faces_world_x() -> None:
    q = heading_to_quaternion(0.0)
    assert np.linalg.norm(q) == pytest.approx(1.0)
    assert qrotate(q, HABITAT_FORWARD) == pytest.approx(world_direction_in_habitat(1.0, 0.0))
    # heading 0 is a rotation of -90 degrees about +y_h.
    assert q == pytest.approx(about_y(-math.pi / 2))


def test_heading_half_pi_faces_world_y() -> None:
    q = heading_to_quaternion(math.pi / 2)
    assert q == pytest.approx([0.0, 0.0, 0.0, 1.0])  # Habitat's identity faces -z_h
    assert qrotate(q, HABITAT_FORWARD) == pytest.approx(world_direction_in_habitat(0.0, 1.0))


@pytest.mark.parametrize("heading", np.linspace(-math.pi, math.pi, 13))
def test_heading_forward_vector(heading: float) -> None:
    f = qrotate(heading_to_quaternion(heading), HABITAT_FORWARD)
    want = world_direction_in_habitat(math.cos(heading), math.sin(heading))
    assert f == pytest.approx(want, abs=1e-12)


@pytest.mark.parametrize("heading", np.linspace(-3.1, 3.1, 25))
def test_heading_round_trip(heading: float) -> None:
    q = heading_to_quaternion(heading)
    assert angle_diff(quaternion_to_heading(q), heading) < 1e-9
    assert angle_diff(quaternion_to_heading(-q), heading) < 1e-9  # -q is the same rotation


def test_turn_left_is_ccw() -> None:
    """habitat's turn_left rotates the body about its local +y by +amount: heading grows."""
    for heading in (0.0, 1.0, -2.5):
        turned = qmul(heading_to_quaternion(heading), about_y(TURN_RAD))
        assert angle_diff(quaternion_to_heading(turned), heading + TURN_RAD) < 1e-9
        turned = qmul(heading_to_quaternion(heading), about_y(-TURN_RAD))
        assert angle_diff(quaternion_to_heading(turned), heading - TURN_RAD) < 1e-9


def test_rotate_by_quaternion_matches_hamilton_product() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        v = rng.normal(size=3)
        assert rotate_by_quaternion(q, v) == pytest.approx(qrotate(q, v), abs=1e-12)


def test_heading_ignores_tilt() -> None:
    pitch = np.array([math.sin(0.1), 0.0, 0.0, math.cos(0.1)])  # a small look-down about x
    q = qmul(heading_to_quaternion(0.7), pitch)
    assert angle_diff(quaternion_to_heading(q), 0.7) < 1e-9


# ---- top-down map -----------------------------------------------------------------------------


def test_topdown_view_to_grid_rows_and_origin() -> None:
    res = 0.5
    bounds_min = (-1.0, 0.0, 2.0)  # Habitat (x, y, z)
    view = np.zeros((3, 4), dtype=bool)
    view[0, 1] = True  # sampled at x = -1 + 1 * 0.5, z = 2 + 0 * 0.5 (the lowest z_h)
    view[2, 3] = True  # x = 0.5, z = 3
    grid = topdown_view_to_grid(view, bounds_min, res)
    assert grid.shape == (3, 4) and grid.data.dtype == np.int8
    assert int((grid.data == 0).sum()) == 2 and int((grid.data == 100).sum()) == 10
    for r, c in ((0, 1), (2, 3)):
        x_h, z_h = bounds_min[0] + c * res, bounds_min[2] + r * res
        x, y = habitat_to_world((x_h, 0.0, z_h))
        row, col = grid.world_to_cell(x, y)
        assert grid.data[row, col] == 0
        assert grid.cell_to_world(row, col) == pytest.approx((x, y))  # the sample is the centre
    # Lowest z_h is the highest y_world: Habitat's row 0 is our last row.
    assert grid.data[2, 1] == 0 and grid.data[0, 3] == 0


# ---- goal points ------------------------------------------------------------------------------


def test_footprint_candidates() -> None:
    points, dist = footprint_candidates((1.0, -2.0), (0.6, 1.0), radius_m=1.0, step_m=0.1)
    assert points.shape == (dist.shape[0], 2) and dist.shape[0] > 0
    assert dist.max() <= 1.0 + 1e-9 and dist.min() == 0.0
    inside = (np.abs(points[:, 0] - 1.0) <= 0.3 + 1e-9) & (np.abs(points[:, 1] + 2.0) <= 0.5 + 1e-9)
    assert np.all(dist[inside] < 1e-9) and np.all(dist[~inside] > 0.0)
    # A point 0.5 m beyond the +x side, and one diagonally off a corner.
    i = np.argmin(np.hypot(points[:, 0] - 1.8, points[:, 1] + 2.0))
    assert dist[i] == pytest.approx(0.5)
    j = np.argmin(np.hypot(points[:, 0] - 1.6, points[:, 1] + 1.1))
    assert dist[j] == pytest.approx(math.hypot(0.3, 0.4))


def test_nearest_ring() -> None:
    assert nearest_ring(np.array([0.5, 0.3, 0.9, 0.55]), ring_m=0.25).tolist() == [
        True,
        True,
        False,
        True,
    ]
    assert nearest_ring(np.array([])).shape == (0,)


def test_lookup_ids() -> None:
    table = np.array([-1, 3, -1, 0], dtype=np.int16)
    ids = np.array([[0, 1, 3], [2, 7, -4]])
    out = lookup_ids(table, ids)
    assert out.dtype == np.int16 and out.shape == ids.shape
    assert out.tolist() == [[-1, 3, 0], [-1, -1, -1]]
    assert lookup_ids(table, np.array([1], dtype=np.uint32)).tolist() == [3]


def test_target_category() -> None:
    assert target_category("Sofa", DEFAULT_CATEGORY_MAP) == "couch"
    assert target_category(" dining  Table ", DEFAULT_CATEGORY_MAP) == "dining_table"
    assert target_category("table", DEFAULT_CATEGORY_MAP) is None  # mpcat40's: any table
    assert target_category("lamp", DEFAULT_CATEGORY_MAP) is None
    assert target_category(None, DEFAULT_CATEGORY_MAP) is None
    assert set(DEFAULT_CATEGORY_MAP.values()) == set(CATEGORIES)


# ---- the constructor --------------------------------------------------------------------------


def test_constructor_validates_arguments() -> None:
    with pytest.raises(ValueError, match="splits"):
        HabitatEnv({"train": ["a.glb"], "test": ["a.glb"]})
    with pytest.raises(ValueError, match="category_map"):
        HabitatEnv({"test": ["a.glb"]}, category_map={"sofa": "sofa"})


@pytest.mark.skipif(HAS_HABITAT, reason="habitat-sim is installed")
def test_constructor_says_how_to_install_habitat() -> None:
    with pytest.raises(RuntimeError, match=r"habitat-sim is not installed.*conda"):
        HabitatEnv({"test": ["a.glb"]})


# ---- with habitat-sim and a real scene ----------------------------------------------------------


@pytest.fixture(scope="module")
def env():
    pytest.importorskip("habitat_sim", reason=HABITAT_MISSING)
    scene = os.environ.get("HABITAT_TEST_SCENE")
    if not scene:
        pytest.skip("HABITAT_TEST_SCENE is not set (e.g. to habitat's skokloster-castle.glb)")
    e = HabitatEnv({"test": [scene]}, os.environ.get("HABITAT_TEST_DATASET_CONFIG"))
    e.load(scene)
    yield e
    e.close()


def _start(env: HabitatEnv, seed: int, heading: float = 0.3) -> AgentState:
    x, y = env.sample_navigable(np.random.default_rng(seed))
    return AgentState(x, y, heading)


def test_is_a_nav_env(env: HabitatEnv) -> None:
    assert isinstance(env, NavEnv)
    assert env.scenes("test") == [os.environ["HABITAT_TEST_SCENE"]] and env.scenes("train") == []


def test_reset_places_agent_and_frames_have_shapes(env: HabitatEnv) -> None:
    start = _start(env, 1)
    obs = env.reset(start)
    h, w = env.camera.height, env.camera.width
    assert obs.rgb.shape == (h, w, 3) and obs.rgb.dtype == np.uint8
    assert obs.depth.shape == (h, w) and obs.depth.dtype == np.float32
    assert np.all(np.isfinite(obs.depth)) and obs.depth.min() >= 0.0 and obs.depth.max() > 0.0
    assert obs.semantic.shape == (h, w) and obs.semantic.dtype == np.int16
    assert obs.semantic.min() >= -1 and obs.semantic.max() < len(CATEGORIES)
    assert obs.instance.shape == (h, w) and obs.instance.dtype == np.int32
    assert np.array_equal(obs.instance < 0, obs.semantic < 0)
    s = env.state
    assert s.xy == pytest.approx(start.xy, abs=1e-3)
    assert angle_diff(s.heading_rad, start.heading_rad) < 1e-4


def test_turns_and_stop(env: HabitatEnv) -> None:
    env.reset(_start(env, 2, heading=0.0))
    left = env.step("turn_left")
    assert not left.collided and left.moved_m == pytest.approx(0.0, abs=1e-6)
    assert angle_diff(left.state.heading_rad, TURN_RAD) < 1e-4
    right = env.step("turn_right")
    assert angle_diff(right.state.heading_rad, 0.0) < 1e-4
    stop = env.step("stop")
    assert stop.moved_m == 0.0 and not stop.collided and stop.state == right.state
    with pytest.raises(ValueError, match="unknown action 'jump'"):
        env.step("jump")


def test_forward_follows_heading_until_a_collision(env: HabitatEnv) -> None:
    env.reset(_start(env, 3, heading=1.0))
    collided = False
    for _ in range(400):  # 100 m: any scene's wall is nearer
        before = env.state
        r = env.step("move_forward")
        if r.collided:
            collided = True
            assert r.moved_m < FORWARD_STEP_M
            break
        assert r.moved_m == pytest.approx(FORWARD_STEP_M, abs=0.02)
        dx, dy = r.state.x - before.x, r.state.y - before.y
        assert math.atan2(dy, dx) == pytest.approx(before.heading_rad, abs=0.02)
    assert collided


def test_sample_navigable_is_deterministic(env: HabitatEnv) -> None:
    a = env.sample_navigable(np.random.default_rng(7))
    b = env.sample_navigable(np.random.default_rng(7))
    c = env.sample_navigable(np.random.default_rng(8))
    assert a == b and a != c


def test_top_down_map_is_free_under_the_agent(env: HabitatEnv) -> None:
    env.reset(_start(env, 4))
    grid = env.top_down_map()
    r, c = grid.world_to_cell(*env.state.xy)
    assert 0 in grid.data[max(r - 1, 0) : r + 2, max(c - 1, 0) : c + 2]
    assert set(np.unique(grid.data).tolist()) <= {0, 100}


def test_geodesic_decreases_along_the_shortest_path(env: HabitatEnv) -> None:
    import habitat_sim

    present = sorted({o.category for o in env.objects()})
    absent = [c for c in CATEGORIES if c not in present]
    rng = np.random.default_rng(5)
    if absent:
        assert env.geodesic_distance(env.sample_navigable(rng), absent[0]) == math.inf
    if not present:
        pytest.skip("the scene has no semantic objects of the five categories")
    category = present[0]
    for _ in range(100):
        xy = env.sample_navigable(rng)
        d0 = env.geodesic_distance(xy, category)
        if 2.0 < d0 < math.inf:
            break
    else:
        pytest.skip(f"no start 2 m or more from a reachable {category}")
    path = habitat_sim.MultiGoalShortestPath()
    path.requested_start = env._navmesh_point(xy).astype(np.float32)
    path.requested_ends = env._goals(category)
    assert env._sim.pathfinder.find_path(path)
    assert path.geodesic_distance == pytest.approx(d0, abs=1e-3)
    points = [np.asarray(p, dtype=np.float64) for p in path.points]
    previous = d0
    for a, b in itertools.pairwise(points):
        for t in np.linspace(0.0, 1.0, 5)[1:]:
            p = a + t * (b - a)
            d = env.geodesic_distance(habitat_to_world(p), category)
            assert d <= previous + 0.05
            previous = min(previous, d)
    assert previous < 0.1
