"""Synthetic tours in Habitat scenes, through the test double of habitat_sim (tests/fakes).

habitat-sim cannot be installed here (conda only): tests/fakes/habitat_sim implements the API
surface the adapter uses (``try_step_no_sliding``, ``get_topdown_view``, the navmesh geodesics)
over the JSON scenes of tests/data/objectnav/scenes. The walker, the dataset writer and reader,
and the adapter are the real ones.
"""

from __future__ import annotations

import functools
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sim_runner.habitat_categories import read_category_table
from sim_runner.learning.analysis.value_map import read_value_map
from sim_runner.learning.tours.data import load_tours
from sim_runner.learning.tours.walker import generate_tours, planning_mask
from sim_runner.learning.tours.worlds import TourWorld, habitat_world, main_floor_height
from sim_runner.nav_env import AgentState, SimCamera
from sim_runner.objectnav import read_objectnav

TESTS = Path(__file__).resolve().parents[3]
FAKES = TESTS / "fakes"
DATA = TESTS / "data"
SCENES = DATA / "objectnav" / "scenes"
SCENE_A = str(SCENES / "hm3d/val/00800-sceneA/sceneA.basis.glb")
SCENE_B = str(SCENES / "mp3d/sceneB/sceneB.glb")
CAMERA = SimCamera(width=32, height=32, hfov_deg=79.0)


def env_factory(habitat_sim) -> functools.partial:
    from sim_runner.habitat_env import HabitatEnv

    split = read_objectnav(DATA / "objectnav/val/val.json.gz", scenes_dir=SCENES)
    table = read_category_table(DATA / "category_tables/hm3dsem_category_mappings.tsv")
    return functools.partial(
        HabitatEnv,
        {"train": [SCENE_A, SCENE_B]},
        camera=CAMERA,
        category_map=table,
        view_points=split.view_points,
    )


@pytest.fixture(scope="module")
def tours(habitat_sim, tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("tours-habitat")
    world = functools.partial(habitat_world, env_factory(habitat_sim))
    manifest = generate_tours(
        out,
        split="train",
        tours_per_house=2,
        min_dist_m=1.0,
        max_dist_m=8.0,
        max_steps=25,
        camera=CAMERA,
        seed=3,
        progress=False,
        world=world,
        world_info={"simulator": "habitat", "dataset": "val.json.gz"},
    )
    return manifest, load_tours(out)


def test_main_floor_is_where_most_points_lie() -> None:
    heights = np.array([0.1] * 40 + [3.1] * 20 + [0.12, 1.5])
    assert main_floor_height(heights) == pytest.approx(0.1, abs=0.02)
    assert main_floor_height(np.array([3.1] * 5 + [0.1] * 2)) == pytest.approx(3.1)


def test_the_world_is_a_tour_world_with_habitats_geometry(habitat_sim) -> None:
    world = habitat_world(env_factory(habitat_sim))
    assert isinstance(world, TourWorld)
    world.load(SCENE_A)
    mask = world.navigable_mask()
    ox, oy = world.mask_origin_xy()
    r = world.resolution_m
    # The fake's floor spans x in [-1, 7], y in [-1, 6], a wall at x in [4.5, 4.6], y < 3.5.
    rows, cols = np.nonzero(mask)
    xs, ys = ox + (cols + 0.5) * r, oy + (rows + 0.5) * r
    assert xs.min() > -1.0 and xs.max() < 7.0 and ys.min() > -1.0 and ys.max() < 6.0
    near_wall = (np.abs(xs - 4.55) < 0.2) & (ys < 3.0)
    assert not near_wall.any()  # the navmesh keeps the agent's centre off the wall
    assert planning_mask(world).sum() > 0.8 * mask.sum()


def test_reach_stops_at_the_wall_and_view_leaves_the_agent_be(habitat_sim) -> None:
    world = habitat_world(env_factory(habitat_sim))
    world.load(SCENE_A)
    world.reset(AgentState(3.0, 1.0, 0.0))
    to_wall = world.reach((3.0, 1.0), 0.0, 3.0)  # +x: the wall's face is 1.5 m away
    assert 1.5 - 0.18 - 0.06 < to_wall < 1.5 - 0.18 + 0.01
    # +y: the armchair's box starts at y = 1.8; -y: the couch's ends at 0.2; -x: open floor.
    assert world.reach((3.0, 1.0), math.pi / 2, 1.0) == pytest.approx(0.8 - 0.18, abs=0.06)
    assert world.reach((3.0, 1.0), -math.pi / 2, 1.0) == pytest.approx(0.8 - 0.18, abs=0.06)
    assert world.reach((3.0, 1.0), math.pi, 1.0) == pytest.approx(1.0, abs=0.011)
    before = world.state
    obs = world.view((2.0, 3.0), 1.0)
    assert obs.rgb.shape == (32, 32, 3)
    assert world.state == before


def test_tours_in_habitat_scenes_are_recorded_with_their_simulator(tours) -> None:
    manifest, data = tours
    assert manifest["config"]["simulator"] == "habitat"
    assert manifest["scenes"] == [SCENE_A, SCENE_B]
    assert manifest["tours"] >= 3 and len(data) == manifest["steps"]
    frames = data.rgb(np.arange(len(data)))
    assert frames.shape[1:] == (4, 32, 32, 3)
    assert frames.std() > 0  # rendered views, not blank frames


def test_tour_steps_move_as_the_body_does(tours) -> None:
    _, data = tours
    for tour in np.unique(data.tour):
        at = np.flatnonzero(data.tour == tour)
        xy, action = data.xy[at], data.action[at]
        step = np.hypot(*np.diff(xy, axis=0).T)
        assert (step <= 0.25 + 1e-4).all()
        turned = action[:-1] != 0  # turns do not move the agent
        assert (step[turned] < 1e-4).all()
        assert action[-1] == -1


def test_ground_truth_comes_from_the_navmesh(tours) -> None:
    _, data = tours
    # sceneA holds a chair (armchair) on the walked floor: its geodesic is finite everywhere.
    chair = data.geodesic[:, 1]
    first_scene = data.tour < 2
    assert np.isfinite(chair[first_scene]).all()
    assert (chair[first_scene] < 12.0).all()
    # A view's distance (its straight reach, then the geodesic from there) is never shorter
    # than the geodesic from the pose itself (the triangle inequality, up to the grid's 5 cm).
    view = data.geodesic_view[first_scene][..., 1]
    assert (view >= chair[first_scene][:, None] - 0.1).all()
    assert (view <= chair[first_scene][:, None] + 2 * 1.5 + 0.1).all()


def test_value_map_in_a_habitat_scene(tmp_path: Path) -> None:
    """`value-map --sim habitat` from the command line, in a process of its own."""
    root = TESTS.parent
    out = tmp_path / "vm"
    cmd = [
        sys.executable, "-m", "sim_runner", "value-map", "--sim", "habitat",
        "--episodes-file", str(DATA / "objectnav/val/val.json.gz"),
        "--scenes-dir", str(SCENES),
        "--category-table", str(DATA / "category_tables/hm3dsem_category_mappings.tsv"),
        "--untrained", "--untrained-input-size", "32", "--resolution", "32",
        "--spacing", "1.0", "--directions", "4", "--category", "chair", "--out", str(out),
    ]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(FAKES), str(root)])}
    done = subprocess.run(
        cmd, cwd=root, env=env, capture_output=True, text=True, timeout=600, check=False
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert {"chair.png", "chair.json", "chair.csv"} <= {p.name for p in out.iterdir()}
    vm = read_value_map(out / "chair.json")
    assert vm.scene_id == SCENE_A  # the dataset's first scene
    assert len(vm.values) > 20 and np.isfinite(vm.geodesic_m).all()
    # The ground truth is the navmesh geodesic: largest beyond the wall, from the chairs.
    far = vm.points_xy[:, 0] > 4.6
    assert vm.geodesic_m[far].min() > vm.geodesic_m[~far].min()
