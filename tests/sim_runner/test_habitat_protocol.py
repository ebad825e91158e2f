"""habitat-lab's ObjectNav measures on the Habitat backend (through the test double of
habitat_sim, tests/fakes) and their summary: SPL's l at reset and p over the steps, soft_spl,
distance_to_goal, the episodes of unknown categories, non-square cameras and the depth range.

The hand-computed episodes walk sceneA (tests/data/objectnav/scenes): its chair episode starts
at world (1, 2); the chair's nearest view points, Habitat (2.5, 0.1, -2) = world (2.5, 2) and
world (1, 3.5), are both 1.5 m away in open floor, so l = 1.5 m (the dataset's hand-written
info.geodesic_distance says 2.5: l is what the simulator measures at reset, as habitat-lab's).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from client import Client
from client.mapping import CameraIntrinsics, MapperConfig, OccupancyMapper
from sim_runner.agent import AgentConfig, EpisodeController
from sim_runner.embedded import EmbeddedEnv
from sim_runner.episodes import Episode, generate_episodes
from sim_runner.habitat_categories import read_category_table
from sim_runner.habitat_config import UUID_DEPTH, UUID_RGB, UUID_SEMANTIC, observation
from sim_runner.metrics import path_length
from sim_runner.nav_env import AgentState, SimCamera
from sim_runner.objectnav import read_objectnav
from sim_runner.protocol_metrics import (
    coverage_line,
    format_protocol,
    protocol_summary,
    soft_spl,
)

DATA = Path(__file__).resolve().parents[1] / "data"
SCENES = DATA / "objectnav" / "scenes"
SCENE_A = str(SCENES / "hm3d/val/00800-sceneA/sceneA.basis.glb")
TABLE = DATA / "category_tables" / "hm3dsem_category_mappings.tsv"
#: FMM's error over 1.5 m on the double's 5 cm grid.
GEODESIC_TOL_M = 0.05


def habitat_env(habitat_sim, camera: SimCamera | None = None, **kw):
    from sim_runner.habitat_env import HabitatEnv

    split = read_objectnav(DATA / "objectnav/val/val.json.gz", scenes_dir=SCENES)
    return HabitatEnv(
        {"test": [SCENE_A]},
        camera=camera or SimCamera(width=32, height=32, hfov_deg=79.0),
        category_map=read_category_table(TABLE),
        view_points=split.view_points,
        **kw,
    )


def controller(env, episode: Episode) -> EpisodeController:
    # The client is never called: the test acts itself and asks for the record.
    client = Client("http://127.0.0.1:9")
    return EpisodeController(env, client, AgentConfig(stop="policy"), episode, seed=0)


CHAIR = Episode("sceneA-0", SCENE_A, "chair", (1.0, 2.0, math.pi), 2.5, "easy")


def test_spl_takes_l_at_reset_and_p_over_the_steps(habitat_sim) -> None:
    env = habitat_env(habitat_sim)
    e = controller(env, CHAIR)
    # Away from the chair 0.5 m, about turn, then 2 m to the view point at (2.5, 2).
    for action in ["move_forward"] * 2 + ["turn_left"] * 6 + ["move_forward"] * 8:
        e.act(action)
    assert env.state.xy == pytest.approx((2.5, 2.0), abs=1e-5)
    r = e.record(None)
    assert r.shortest_m == pytest.approx(1.5, abs=GEODESIC_TOL_M)  # l, not the file's 2.5
    assert r.goal_distance_m == r.shortest_m and r.difficulty == "easy"
    assert r.travelled_m == pytest.approx(2.5, abs=1e-6)  # p: 0.5 + 2.0
    assert r.spl == pytest.approx(r.shortest_m / 2.5) and r.spl == pytest.approx(0.6, abs=0.02)
    assert r.final_distance_m < 0.1  # distance_to_goal at the end
    assert soft_spl(r.shortest_m, r.travelled_m, r.final_distance_m) == pytest.approx(
        (1 - r.final_distance_m / r.shortest_m) * r.spl
    )


def test_a_failed_episode_keeps_its_soft_spl(habitat_sim) -> None:
    env = habitat_env(habitat_sim)
    e = controller(env, Episode("sceneA-0", SCENE_A, "chair", (1.0, 2.0, 0.0), 2.5, "easy"))
    for _ in range(4):  # 1 m toward the view point at (2.5, 2): 0.5 m short of it
        e.act("move_forward")
    r = e.record("stopped_too_far")
    assert r.spl == 0.0 and r.travelled_m == pytest.approx(1.0)
    assert r.final_distance_m == pytest.approx(0.5, abs=GEODESIC_TOL_M)
    # max(0, 1 - d / l) * l / max(l, p) = (1 - 0.5 / 1.5) * 1 = 2/3
    expected = (1 - r.final_distance_m / r.shortest_m) * 1.0
    assert soft_spl(r.shortest_m, r.travelled_m, r.final_distance_m) == pytest.approx(expected)
    assert expected == pytest.approx(2 / 3, abs=0.03)


def test_p_is_the_3d_length_of_the_steps(habitat_sim, monkeypatch) -> None:
    # A ramp: the double's floors are flat, so each forward move is followed by putting the
    # agent where a ramp climbing 0.1 m per 0.25 m step would have it (through the public
    # Agent.set_state), whatever the double's own step did.
    step = habitat_sim.Simulator.step
    start = np.array([1.0, 0.1, -2.0])  # world (1, 2), heading 0: forward is Habitat's +x
    moves = []

    def climbing(self, action):
        obs = step(self, action)
        if action == "move_forward":
            moves.append(action)
            agent = self.get_agent(0)
            state = agent.get_state()
            k = len(moves)
            state.position = (start + k * np.array([0.25, 0.1, 0.0])).astype(np.float32)
            agent.set_state(state)
        return obs

    monkeypatch.setattr(habitat_sim.Simulator, "step", climbing)
    env = habitat_env(habitat_sim)
    e = controller(env, Episode("sceneA-0", SCENE_A, "chair", (1.0, 2.0, 0.0), 2.5, "easy"))
    for _ in range(4):
        e.act("move_forward")
    r = e.record("stopped_too_far")
    assert r.travelled_m == pytest.approx(4 * math.hypot(0.25, 0.1), abs=1e-5)  # not 1.0
    assert path_length(np.asarray(r.path_xy)) == pytest.approx(1.0, abs=1e-5)


def test_the_embedded_simulator_keeps_its_spl() -> None:
    env = EmbeddedEnv()
    episode = generate_episodes(env, "test", 1, seed=0)[0]
    e = controller(env, episode)
    for action in ["turn_left", "move_forward", "move_forward", "turn_right", "move_forward"]:
        e.act(action)
    r = e.record("step_budget")
    assert not hasattr(env, "protocol_measures")
    # l: the goal distance less the 1 m success radius; p: the 2-D path's length.
    assert r.shortest_m == pytest.approx(max(episode.shortest_m - 1.0, 0.0))
    assert r.goal_distance_m == episode.shortest_m and r.difficulty == episode.difficulty
    assert r.travelled_m == pytest.approx(path_length(np.asarray(r.path_xy)))


def test_soft_spl_by_hand() -> None:
    assert soft_spl(4.0, 5.0, 1.0) == pytest.approx(0.75 * 0.8)
    assert soft_spl(4.0, 2.0, 1.0) == pytest.approx(0.75)  # p < l: the ratio caps at 1
    assert soft_spl(4.0, 9.0, 6.0) == 0.0  # ended farther than it started
    assert soft_spl(0.0, 0.0, 0.0) == 1.0 and soft_spl(0.0, 1.0, 0.5) == 0.0


def test_unknown_categories_count_as_failures_unless_skipped(habitat_sim) -> None:
    env = habitat_env(habitat_sim)
    e = controller(env, CHAIR)
    for action in ["turn_left"] * 6 + ["move_forward"] * 6:
        e.act(action)
    run = e.record(None)  # a success, spl ~ 1
    unknown = [
        {"episode_id": "sceneA-2", "category": "plant", "distance_m": 3.0},
        {"episode_id": "sceneB-1", "category": "tv_monitor", "distance_m": 2.0},
    ]
    scored = protocol_summary([run], unknown)["stops"]["policy"]["vlv"]
    assert scored["n"] == 3 and scored["run"] == 1
    assert scored["success"]["mean"] == pytest.approx(1 / 3)
    assert scored["spl"]["mean"] == pytest.approx(run.spl / 3)
    d = run.final_distance_m
    assert scored["distance_to_goal"]["mean"] == pytest.approx((d + 3.0 + 2.0) / 3)
    summary = protocol_summary([run], unknown, skip_unknown=True)
    skipped = summary["stops"]["policy"]["vlv"]
    assert skipped["n"] == 1 and skipped["success"]["mean"] == 1.0
    assert summary["episodes_run"] == 1
    assert coverage_line(summary) == (
        "coverage: 1 of 3 episodes run; 2 of categories the model does not know "
        "(plant 1, tv_monitor 1) left out"
    )
    text = format_protocol(protocol_summary([run], unknown), {"detector": {"privileged": True}})
    assert "success" in text and "soft_spl" in text and "distance_to_goal" in text
    text = " ".join(text.split())  # the notes are wrapped to the terminal's width
    assert "(privileged)" in text and "scored as failures" in text


def test_the_dataset_keeps_its_unknown_episodes_with_their_distances() -> None:
    split = read_objectnav(DATA / "objectnav/val/val.json.gz", scenes_dir=SCENES)
    assert [(u.episode_id, u.category, u.distance_m) for u in split.unknown] == [
        ("sceneA-2", "plant", 3.0),
        ("sceneB-1", "tv_monitor", 2.0),
    ]
    assert split.skipped == {"plant": 1, "tv_monitor": 1}


# ---- non-square cameras and the depth range ---------------------------------------------------


def test_habitat_renders_a_camera_that_is_not_square(habitat_sim) -> None:
    env = habitat_env(habitat_sim, SimCamera(width=64, height=48, hfov_deg=79.0))
    env.load(SCENE_A)
    obs = env.reset(AgentState(1.0, 2.0, 0.0))
    assert obs.rgb.shape == (48, 64, 3) and obs.depth.shape == (48, 64)
    assert obs.semantic.shape == obs.instance.shape == (48, 64)
    spec = habitat_sim.LOG[-1].agents[0].sensor_specifications[0]
    assert spec.resolution == [48, 64] and spec.hfov == 79.0


def test_the_depth_range_clips_near_readings_and_drops_far_ones() -> None:
    depth = np.array([[0.0, 0.2, 0.5, 2.0], [4.99, 5.0, 5.01, np.inf]], np.float32)
    obs = {
        UUID_RGB: np.zeros((2, 4, 4), np.uint8),
        UUID_DEPTH: depth,
        UUID_SEMANTIC: np.zeros((2, 4), np.uint32),
    }
    table = np.full(1, -1, np.int16)
    ranged = observation(obs, table, table.astype(np.int32), (0.5, 5.0)).depth
    np.testing.assert_array_equal(
        ranged, np.array([[0.0, 0.5, 0.5, 2.0], [4.99, 5.0, 0.0, 0.0]], np.float32)
    )
    raw = observation(obs, table, table.astype(np.int32)).depth  # no range: as given
    np.testing.assert_array_equal(
        raw, np.array([[0.0, 0.2, 0.5, 2.0], [4.99, 5.0, 5.01, 0.0]], np.float32)
    )


def test_the_mapper_takes_fy_equal_to_fx_for_a_wide_camera() -> None:
    # A 640 x 480 camera with HFOV 79: fx = 320 / tan(39.5 deg) and, square pixels, fy = fx.
    w, h, hfov = 640, 480, math.radians(79.0)
    f = (w / 2) / math.tan(hfov / 2)
    intr = CameraIntrinsics(w, h, hfov)
    assert intr.focal_px == pytest.approx(f)
    # What that camera sees of a level floor up to 2 m, and there a bar 0.22 to 0.30 m high:
    # rows v whose ray y_cam = (v + 0.5 - 240) z / f meets it.
    rows = np.arange(h) + 0.5 - h / 2
    z = np.zeros(h)
    floor = rows > 0.88 * f / 2.0
    z[floor] = 0.88 * f / rows[floor]
    bar = (rows >= (0.88 - 0.30) * f / 2.0) & (rows <= (0.88 - 0.22) * f / 2.0)
    z[bar] = 2.0
    depth = np.repeat(z[:, None], w, axis=1).astype(np.float32)
    mapper = OccupancyMapper(intr, MapperConfig(camera_height_m=0.88, min_height_m=0.2))
    mapper.integrate(depth, (0.0, 0.0, 0.0))
    grid = mapper.grid()
    res, (ox, oy) = grid.resolution_m, grid.origin_xy
    rr, cc = np.nonzero(grid.data == 100)
    xs, ys = ox + (cc + 0.5) * res, oy + (rr + 0.5) * res
    # The bar, and only it: 2 m ahead, as wide as the view there (+-2 tan 39.5 = +-1.65 m).
    # With fy from the image's height (0.75 fx) its points would sit 0 to 0.11 m high, under
    # the obstacle band: no obstacle at all.
    assert xs.size > 0 and np.all(np.abs(xs - 2.0) <= 2 * res)
    assert ys.max() == pytest.approx(2 * math.tan(hfov / 2), abs=3 * res)
    assert ys.min() == pytest.approx(-2 * math.tan(hfov / 2), abs=3 * res)
    free_c = np.nonzero(grid.data == 0)[1]
    assert (ox + (free_c + 0.5) * res).max() < 2.0  # the floor before the bar is free


def test_episodes_of_classes_the_model_lacks_are_not_run_but_listed() -> None:
    from sim_runner.evaluation import EvalOptions, PreparedRun, known_episodes
    from sim_runner.simulators import SimOptions

    bed = Episode("s-1", SCENE_A, "bed", (0.0, 0.0, 0.0), 4.0, "medium")
    run = PreparedRun(Path("."), None, None, [CHAIR, bed], {"unknown_episodes": []})
    # A model of chairs only (GET /v1/model's classes): the bed episode is scored, not run.
    habitat = EvalOptions(sim=SimOptions(sim="habitat"))
    assert known_episodes(habitat, run, ("chair",)) == [CHAIR]
    assert known_episodes(habitat, run, ("chair",)) == [CHAIR]  # a second method: listed once
    assert run.meta["unknown_episodes"] == [
        {"episode_id": "s-1", "category": "bed", "distance_m": 4.0}
    ]
    # The embedded simulator runs every episode, as it always has.
    assert known_episodes(EvalOptions(sim=SimOptions()), run, ("chair",)) == [CHAIR, bed]


def test_the_tables_and_a_merged_report_carry_habitat_labs_section(habitat_sim) -> None:
    from sim_runner.metrics import summarise
    from sim_runner.protocol_metrics import merged_protocol
    from sim_runner.report import format_markdown, format_tables

    env = habitat_env(habitat_sim)
    e = controller(env, CHAIR)
    run = e.record("step_budget")
    plant = {"episode_id": "sceneA-2", "category": "plant", "distance_m": 3.0}
    tv = {"episode_id": "sceneB-1", "category": "tv_monitor", "distance_m": 2.0}
    detector = {"kind": "ground_truth", "name": "GroundTruthDetector", "privileged": True}
    configs = [
        {
            "habitat_metrics": protocol_summary([run], unknown),
            "unknown_episodes": unknown,
            "detector": detector,
        }
        for unknown in ([plant], [plant, tv])
    ]
    merged = merged_protocol([run], configs)
    assert merged["unknown_episodes"] == [plant, tv] and merged["detector"] == detector
    assert merged["habitat_metrics"]["stops"]["policy"]["vlv"]["n"] == 3
    summary = {**summarise([run]), "config": merged}
    for text in (format_tables(summary), format_markdown(summary, merged)):
        flat = " ".join(text.split())
        assert "habitat-lab's ObjectNav metrics" in flat and "(privileged)" in flat
        assert "1 of 3 episodes run; 2 of categories the model does not know" in flat
    # An embedded run's tables have no such section, and a mix of runs gets none.
    assert "habitat-lab" not in format_tables(summarise([run]), {})
    assert merged_protocol([run], [configs[0], {"simulator": "embedded"}]) == {}
