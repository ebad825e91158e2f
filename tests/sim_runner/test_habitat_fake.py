"""HabitatEnv's contract with habitat-sim, through a test double of habitat_sim (tests/fakes).

habitat-sim cannot be installed here (conda only), so tests/fakes/habitat_sim implements the
API surface the adapter uses, with habitat's conventions, over the JSON scenes of
tests/data/objectnav/scenes: sceneA (one floor, a wall, HM3D-style raw labels, habitat-sim
0.3.3's Range3D boxes) and sceneB (two floors, 3 m apart, the older BBox boxes). What these
tests check is the adapter's side of the contract; the real library's tests stay in
test_habitat_env.py and skip without it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from client.vocabulary import FORWARD_STEP_M, TURN_RAD
from sim_runner.habitat_categories import read_category_table
from sim_runner.habitat_geometry import heading_to_quaternion
from sim_runner.nav_env import AgentState, NavEnv, SimCamera
from sim_runner.objectnav import read_objectnav

TESTS = Path(__file__).resolve().parents[1]
DATA = TESTS / "data"
SCENES = DATA / "objectnav" / "scenes"
SCENE_A = str(SCENES / "hm3d/val/00800-sceneA/sceneA.basis.glb")
SCENE_B = str(SCENES / "mp3d/sceneB/sceneB.glb")
HM3D_TABLE = DATA / "category_tables" / "hm3dsem_category_mappings.tsv"


def make_env(habitat_sim, **kw):
    from sim_runner.habitat_env import HabitatEnv

    split = read_objectnav(DATA / "objectnav/val/val.json.gz", scenes_dir=SCENES)
    options = dict(
        camera=SimCamera(width=48, height=32, hfov_deg=79.0),
        category_map=read_category_table(HM3D_TABLE),
        view_points=split.view_points,
    )
    return HabitatEnv({"test": [SCENE_A, SCENE_B]}, **{**options, **kw})


def test_is_a_nav_env_before_any_scene(habitat_sim) -> None:
    env = make_env(habitat_sim)
    assert isinstance(env, NavEnv)  # reads every attribute, state included: must not raise
    assert env.state == AgentState(0.0, 0.0, 0.0)
    assert env.success.distance_m == 0.1 and env.success.max_steps == 500


def test_the_built_configuration(habitat_sim) -> None:
    env = make_env(habitat_sim)
    env.load(SCENE_A)
    config = habitat_sim.LOG[-1]
    assert config.sim_cfg.scene_id == SCENE_A
    assert config.sim_cfg.allow_sliding is False and config.sim_cfg.enable_physics is False
    (agent,) = config.agents
    assert (agent.radius, agent.height) == (0.18, 0.88)
    for spec in agent.sensor_specifications:
        assert spec.resolution == [32, 48]  # [rows, cols]
        assert spec.position == [0.0, 0.88, 0.0] and spec.hfov == 79.0
    amounts = {k: a.actuation.amount for k, a in agent.action_space.items()}
    assert amounts == {
        "move_forward": FORWARD_STEP_M,
        "turn_left": pytest.approx(math.degrees(TURN_RAD)),
        "turn_right": pytest.approx(math.degrees(TURN_RAD)),
    }


def test_reset_writes_xyzw_quaternions_and_reads_them_back(habitat_sim) -> None:
    env = make_env(habitat_sim)
    env.load(SCENE_A)
    for heading in (0.0, 1.0, -2.5):
        obs = env.reset(AgentState(1.0, 2.0, heading))
        rotation = env._sim.get_agent(0).get_state().rotation  # a quaternion, as habitat's
        assert not isinstance(rotation, np.ndarray)
        coeffs = habitat_sim.utils.common.quat_to_coeffs(rotation)
        assert np.allclose(coeffs, heading_to_quaternion(heading))
        s = env.state
        assert (s.x, s.y) == pytest.approx((1.0, 2.0), abs=1e-6)
        assert math.remainder(s.heading_rad - heading, 2 * math.pi) == pytest.approx(0, abs=1e-9)
        assert obs.rgb.shape == (32, 48, 3) and obs.depth.shape == (32, 48)


def test_collisions_pass_through_and_walls_stop(habitat_sim) -> None:
    env = make_env(habitat_sim)
    env.load(SCENE_A)
    env.reset(AgentState(3.9, 1.0, 0.0))  # facing +x, the wall at x = 4.5
    results = [env.step("move_forward") for _ in range(4)]
    assert not results[0].collided and results[0].moved_m == pytest.approx(0.25, abs=1e-5)
    assert any(r.collided for r in results)
    assert env.state.x < 4.5 - 0.18 + 1e-6  # the navmesh holds the agent's centre off the wall


def value_at(grid, x: float, y: float) -> int:
    return int(grid.data[grid.world_to_cell(x, y)])


def test_top_down_map_is_occupancy_the_right_way_up(habitat_sim) -> None:
    env = make_env(habitat_sim)
    env.load(SCENE_A)
    grid = env.top_down_map()
    assert value_at(grid, 1.0, 2.0) == 0  # free floor
    assert value_at(grid, 4.55, 1.0) == 100  # the wall, at its world y (not mirrored)
    assert value_at(grid, 4.55, 5.0) == 0  # the doorway beyond its end
    # Occupancy, not the navmesh: free right up to the wall, not a radius short of it.
    assert value_at(grid, 4.4, 1.0) == 0


def test_starts_off_the_navmesh_are_refused(habitat_sim) -> None:
    env = make_env(habitat_sim)
    env.load(SCENE_A)
    with pytest.raises(ValueError, match="not navigable"):
        env.reset(AgentState(3.0, 2.0, 0.0))  # inside the armchair
    with pytest.raises(ValueError, match="not navigable"):
        env.reset(AgentState(50.0, 50.0, 0.0))


def test_the_floor_of_the_start_is_kept_in_a_fresh_env(habitat_sim) -> None:
    upper = AgentState(1.0, -1.0, 0.0, floor_height_m=3.1)
    env = make_env(habitat_sim)  # fresh: no sampled heights remembered
    env.load(SCENE_B)
    env.reset(upper)
    assert env.state.floor_height_m == pytest.approx(3.1)
    assert math.isfinite(env.geodesic_distance(upper.xy, "bed"))  # the bed is upstairs
    fresh = make_env(habitat_sim)
    fresh.load(SCENE_B)
    fresh.reset(AgentState(1.0, -1.0, 0.0))  # no floor named: the lowest one
    assert fresh.state.floor_height_m == pytest.approx(0.1)
    assert fresh.geodesic_distance((1.0, -1.0), "bed") == math.inf


def test_raw_labels_map_through_the_category_table(habitat_sim) -> None:
    env = make_env(habitat_sim)
    env.load(SCENE_A)
    found = {o.instance_id: o.category for o in env.objects()}
    assert found == {11: "chair", 12: "chair", 21: "couch", 41: "toilet"}  # flowers: none
    exact = make_env(habitat_sim, category_map=None)
    exact.load(SCENE_A)
    assert {o.instance_id for o in exact.objects()} == {21}  # only "couch" is a plain name
    env.load(SCENE_B)  # BBox boxes (habitat-sim < 0.3.3)
    assert {(o.instance_id, o.category) for o in env.objects()} == {(5, "bed")}


def test_success_is_measured_to_the_view_points(habitat_sim) -> None:
    env = make_env(habitat_sim)
    env.load(SCENE_A)
    env.reset(AgentState(2.5, 2.0, 0.0))  # on the armchair's first view point
    assert env.geodesic_distance((2.5, 2.0), "chair") == pytest.approx(0.0, abs=0.06)
    d = env.geodesic_distance((1.0, 2.0), "chair")
    assert d == pytest.approx(1.5, abs=0.1)
    frame = env.step("stop").observation
    seen = set(np.unique(frame.instance)) - {-1}
    assert seen <= {11, 12, 21, 41}
    assert 11 in seen  # the armchair it stands at (facing +x towards it) fills part of the view
