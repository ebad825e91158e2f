"""The test double of habitat_sim (tests/fakes/habitat_sim) keeps habitat-sim 0.3.x's contract.

What the adapter's tests rely on the double for, checked on the double itself: fixed
attributes and the real constructors, quaternion rotations, allow_sliding, snap_point's search
box, two floors, and a geodesic of its own (not the project's planner) within its stated
accuracy.
"""

from __future__ import annotations

import ast
import json
import math
from pathlib import Path

import numpy as np
import pytest

from sim_runner.nav_env import AgentState, SimCamera
from tests.sim_runner.test_habitat_fake import SCENE_A, SCENE_B

FAKE = Path(__file__).resolve().parents[1] / "fakes" / "habitat_sim"


def sim_of(habitat_sim, scene: str, **cfg):
    from sim_runner.habitat_config import simulator_configuration

    config = simulator_configuration(
        habitat_sim, scene, None, SimCamera(width=8, height=8), (0.1, 0.9),
        allow_sliding=cfg.get("allow_sliding", False), gpu_device_id=0,
    )  # fmt: skip
    return habitat_sim.Simulator(config)


@pytest.mark.parametrize(
    "make",
    [
        lambda hs: hs.SimulatorConfiguration(),
        lambda hs: hs.CameraSensorSpec(),
        lambda hs: hs.agent.AgentConfiguration(),
        lambda hs: hs.agent.ActionSpec("move_forward"),
        lambda hs: hs.agent.ActuationSpec(amount=0.25),
        lambda hs: hs.AgentState(),
        lambda hs: hs.NavMeshSettings(),
        lambda hs: hs.MultiGoalShortestPath(),
    ],
)
def test_a_misspelt_attribute_raises(habitat_sim, make) -> None:
    record = make(habitat_sim)
    with pytest.raises(AttributeError):
        record.alow_sliding = False
    with pytest.raises(AttributeError):
        _ = record.alow_sliding


def test_the_real_constructors(habitat_sim) -> None:
    hs = habitat_sim
    with pytest.raises(TypeError):
        hs.SimulatorConfiguration(scene_id="x")  # pybind11 create<>(): no arguments
    cfg = hs.SimulatorConfiguration()
    assert (cfg.scene_dataset_config_file, cfg.allow_sliding, cfg.enable_physics) == (
        "default", True, False,
    )  # fmt: skip
    assert hs.agent.ActionSpec("turn_left").actuation is None
    assert hs.agent.ActuationSpec(0.25).constraint is None
    agent = hs.agent.AgentConfiguration()
    assert (agent.height, agent.radius, agent.body_type) == (1.5, 0.1, "cylinder")
    assert sorted(agent.action_space) == ["move_forward", "turn_left", "turn_right"]
    assert agent.action_space["turn_left"].actuation.amount == 10.0
    state = hs.AgentState()
    assert np.all(state.position == 0) and state.rotation.components.tolist() == [1, 0, 0, 0]
    with pytest.raises(ValueError, match="unit length"):
        hs.AgentState(rotation=[0.0, 0.0, 0.0, 2.0])
    with pytest.raises(ValueError, match="non-finite"):
        hs.AgentState(position=[0.0, math.nan, 0.0])


def test_rotations_are_quaternions_and_coefficients_convert_in_place(habitat_sim) -> None:
    from habitat_sim.utils.common import quat_rotate_vector, quat_to_coeffs

    sim = sim_of(habitat_sim, SCENE_A)
    agent = sim.get_agent(0)
    half = math.radians(30) / 2
    state = habitat_sim.AgentState([1.0, 0.1, -2.0], [0.0, math.sin(half), 0.0, math.cos(half)])
    agent.set_state(state)
    assert type(state.rotation).__name__ == "quaternion"  # converted in place, as the real one
    got = agent.get_state().rotation
    assert not isinstance(got, np.ndarray)
    assert np.allclose(quat_to_coeffs(got), [0.0, math.sin(half), 0.0, math.cos(half)])
    # turn_left is +amount about +y: looking along -z, a left turn looks towards -x.
    agent.set_state(habitat_sim.AgentState([1.0, 0.1, -2.0], [0.0, 0.0, 0.0, 1.0]))
    for _ in range(9):  # by the adapter's configuration's turn amount each
        sim.step("turn_left")
    forward = quat_rotate_vector(agent.get_state().rotation, [0.0, 0.0, -1.0])
    turn = math.atan2(-forward[0], -forward[2])
    amount = sim.config.agents[0].action_space["turn_left"].actuation.amount
    assert turn == pytest.approx(math.remainder(math.radians(9 * amount), 2 * math.pi))


def walk_into_the_wall(habitat_sim, sliding: bool) -> list[tuple[float, float, bool]]:
    """From (4.0, 1.0) facing 30 degrees off +x towards +y (sceneA's wall is at x = 4.5)."""
    from sim_runner.habitat_env import HabitatEnv

    env = HabitatEnv({"t": [SCENE_A]}, camera=SimCamera(width=8, height=8), allow_sliding=sliding)
    env.load(SCENE_A)
    assert env._sim.config.sim_cfg.allow_sliding is sliding
    env.reset(AgentState(4.0, 1.0, math.radians(30)))
    out = []
    for _ in range(6):
        r = env.step("move_forward")
        out.append((r.state.x, r.state.y, r.collided))
    return out


def test_allow_sliding_is_honoured(habitat_sim) -> None:
    stuck = walk_into_the_wall(habitat_sim, sliding=False)
    slid = walk_into_the_wall(habitat_sim, sliding=True)
    assert stuck[-1][2] and slid[-1][2]  # both collide with the wall
    # Without sliding a blocked step stops at the edge: the last steps do not move at all.
    assert stuck[-1][:2] == stuck[-2][:2] == stuck[-3][:2]
    # With sliding the blocked steps go on along the wall (+y), the agent's x held at the edge.
    assert slid[-1][1] > slid[-2][1] > slid[-3][1] > stuck[-1][1]
    assert slid[-1][0] == pytest.approx(stuck[-1][0], abs=0.01)


def test_snap_point_searches_detours_box(habitat_sim) -> None:
    pf = sim_of(habitat_sim, SCENE_A).pathfinder
    lo, _ = pf.get_bounds()
    edge_x = float(lo[0])  # the navmesh's west edge
    assert np.isfinite(pf.snap_point([edge_x - 1.9, 0.1, -2.0])).all()  # within +-2 m in x
    assert np.isnan(pf.snap_point([edge_x - 2.1, 0.1, -2.0])).all()
    assert pf.snap_point([1.0, 4.0, -2.0])[1] == pytest.approx(0.1)  # within +-4 m in y
    assert np.isnan(pf.snap_point([1.0, 4.2, -2.0])).all()
    assert pf.is_navigable([1.0, 0.5, -2.0]) and not pf.is_navigable([1.0, 0.7, -2.0])
    assert pf.is_navigable([1.0, 0.7, -2.0], max_y_delta=1.0)
    assert not pf.is_navigable([3.0, 0.1, -2.0])  # in the armchair: snaps beside it


def test_a_scene_has_two_floors(habitat_sim) -> None:
    pf = sim_of(habitat_sim, SCENE_B).pathfinder
    assert pf.num_islands == 2
    lo, hi = pf.get_bounds()
    assert (lo[1], hi[1]) == pytest.approx((0.1, 3.1))
    heights = set()
    for island in range(2):
        pf.seed(island)
        p = pf.get_random_navigable_point(island_index=island)
        heights.add(round(float(p[1]), 3))
        assert pf.is_navigable(p)
    assert heights == {0.1, 3.1}
    assert pf.snap_point([1.0, 1.0, 1.0])[1] == pytest.approx(0.1)  # the nearer floor
    assert pf.snap_point([1.0, 2.0, 1.0])[1] == pytest.approx(3.1)
    down, up = (pf.get_topdown_view(0.05, h) for h in (0.1, 3.1))
    assert down.sum() > 100 and up.sum() > 100 and not pf.get_topdown_view(0.05, 1.6).any()
    path = habitat_sim.MultiGoalShortestPath()
    path.requested_start = np.array([1.0, 0.1, 1.0], np.float32)
    path.requested_ends = np.array([[1.0, 3.1, 1.0]], np.float32)
    assert not pf.find_path(path) and path.geodesic_distance == math.inf  # no stairs


def test_the_double_uses_none_of_the_projects_planner() -> None:
    for path in FAKE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                assert not (node.module or "").startswith("service"), path
            elif isinstance(node, ast.Import):
                assert not any(a.name.startswith("service") for a in node.names), path


def test_the_geodesic_field_is_within_its_stated_accuracy(habitat_sim) -> None:
    from habitat_sim import _geodesic

    open_floor = np.ones((81, 81), bool)
    goal = np.array([40.5, 40.5])  # the centre cell's centre
    field = _geodesic.distance_field(open_floor, [goal])
    rows, cols = np.mgrid[0:81, 0:81]
    euclid = np.hypot(rows + 0.5 - goal[0], cols + 0.5 - goal[1])
    ratio = field[euclid > 5] / euclid[euclid > 5]
    assert ratio.min() >= 1.0 - 1e-9  # never shorter than the straight line
    assert ratio.max() <= 1.0 / math.cos(math.atan(1 / 3) / 2) + 1e-9  # 1.3 %
    assert ratio.max() > 1.01  # the bound is reached, so the test would see a worse method


def around_a_wall(tmp_path: Path) -> str:
    """A 6 x 4 m room split by a wall from its south side to y = 3, open above."""
    scene = {
        "floors": [{"height": 0.0, "x": [0, 6], "y": [0, 4], "walls": [[2.95, 0.0, 3.05, 3.0]]}]
    }
    path = tmp_path / "wall.glb"
    path.write_text(json.dumps(scene))
    return str(path)


def test_the_geodesic_goes_around_a_wall(habitat_sim, tmp_path: Path) -> None:
    sim = sim_of(habitat_sim, around_a_wall(tmp_path))  # agent radius 0.1 m
    path = habitat_sim.MultiGoalShortestPath()
    path.requested_start = np.array([1.0, 0.0, -1.0], np.float32)
    path.requested_ends = np.array([[5.0, 0.0, -1.0]], np.float32)
    assert sim.pathfinder.find_path(path)
    # Bounds: through the wall's end with no clearance; through a point clearing it by the
    # radius and a cell on every side, straight to it and on (1.3 % on top).
    lower = 2 * math.hypot(1.95, 2.0)
    upper = 2 * (math.hypot(1.9, 2.2) + 0.1) * 1.0132
    assert lower < path.geodesic_distance < upper
    path.requested_start = np.array([1.0, 0.0, -3.5], np.float32)  # sees (5, 3.5): straight
    path.requested_ends = np.array([[5.0, 0.0, -3.5]], np.float32)
    assert sim.pathfinder.find_path(path) and path.geodesic_distance == pytest.approx(4.0)
