"""Scenes of several floors on the Habitat backend (through the test double of habitat_sim):
the floor heights found from the navmesh, one occupancy map and one server session per floor,
chosen by the agent's height, and the coverage count of episodes whose goals lie on another
floor than their start.

sceneB (tests/data/objectnav/scenes) has two floors, at 0.1 m and 3.1 m, over the same extent
(world x in [-1, 5], y in [-3, 3]); a tv stands on the lower one at world (0, 0), a bed on the
upper one at world (2.8..3.6, 0.6..1.4). The double has no stairs: a level change is made as a
test of the protocol makes a ramp, by putting the agent on the other floor through the public
Agent.set_state after the double's own step ("a lift").
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from client import ApiError, Client
from sim_runner.agent import AgentConfig, EpisodeController, EpisodeOver
from sim_runner.episodes import Episode
from sim_runner.habitat_floors import cluster_heights, floor_index, other_floor_episodes
from sim_runner.protocol_metrics import coverage_line, format_protocol, protocol_summary
from tests.service.inprocess import TEST_ENV, AppTransport, ready_client
from tests.sim_runner.test_habitat_fake import SCENE_A, SCENE_B, make_env

LOW, HIGH = 0.1, 3.1
#: Facing the tv (world (0, 0)) from 1 m on the lower floor.
TV_WATCH = Episode(
    "b-low", SCENE_B, "bed", (1.0, 0.0, math.pi), 5.0, "easy", start_floor_height_m=LOW
)


def test_floor_heights_are_the_dense_bands_not_the_stairs() -> None:
    rng = np.random.default_rng(0)
    lower = 0.1 + rng.uniform(-0.15, 0.15, 300)  # an uneven floor: one storey
    upper = 3.1 + rng.normal(0.0, 0.02, 200)
    stairs = np.linspace(0.3, 2.9, 12)  # sparse: under 3 % of the samples
    found = cluster_heights(np.concatenate([stairs, upper, [np.nan], lower]))
    assert found == pytest.approx([0.1, 3.1], abs=0.03)
    assert cluster_heights([np.nan]) == []
    assert floor_index(found, 2.0) == 1 and floor_index(found, 1.4) == 0
    assert floor_index(found, None) == 0 and floor_index([], 3.0) == 0


def test_the_two_floor_scene_has_two_floors_from_its_navmesh(habitat_sim) -> None:
    env = make_env(habitat_sim)
    env.load(SCENE_B)
    assert env.floor_heights() == pytest.approx([LOW, HIGH], abs=1e-5)
    env.load(SCENE_A)  # a new scene: its own floors, not the last one's
    assert env.floor_heights() == pytest.approx([0.1], abs=1e-5)


def lifted(habitat_sim, monkeypatch, heights: list[float]) -> None:
    """Each move_forward puts the agent, where the step left it, on the next floor of heights."""
    step = habitat_sim.Simulator.step
    left = list(heights)

    def lift(self, action):
        obs = step(self, action)
        if action == "move_forward" and left:
            agent = self.get_agent(0)
            state = agent.get_state()
            state.position = np.array(
                [state.position[0], left.pop(0), state.position[2]], np.float32
            )
            agent.set_state(state)
            obs = self.get_sensor_observations()
        return obs

    monkeypatch.setattr(habitat_sim.Simulator, "step", lift)


def controller(env, episode: Episode, client: Client | None = None, **kw) -> EpisodeController:
    config = AgentConfig(stop="none", method="detection_seeker", **kw)
    return EpisodeController(env, client or Client("http://127.0.0.1:9"), config, episode, seed=0)


def occupied_near(grid, xy: tuple[float, float], radius_m: float = 0.3) -> int:
    """Obstacle cells of grid within radius_m of world xy."""
    rows, cols = np.nonzero(grid.occupied())
    x, y = grid.cell_to_world(rows + 0.5, cols + 0.5)
    return int((np.hypot(np.asarray(x) - xy[0], np.asarray(y) - xy[1]) <= radius_m).sum())


def test_the_map_is_the_floor_the_agent_stands_on(habitat_sim) -> None:
    env = make_env(habitat_sim)
    upper = Episode("b-up", SCENE_B, "bed", (1.0, 0.0, 0.0), 2.0, "easy", start_floor_height_m=HIGH)
    assert controller(env, TV_WATCH).floors.current == 0
    e = controller(env, upper)
    assert e.floors.current == 1 and list(e.floors.maps) == [1]
    assert e.floors.heights == pytest.approx((LOW, HIGH), abs=1e-5)


def test_a_level_change_switches_maps_and_keeps_the_other(habitat_sim, monkeypatch) -> None:
    env = make_env(habitat_sim)
    e = controller(env, TV_WATCH)
    lower = e.mapper
    assert occupied_near(lower.grid(), (0.0, 0.0)) > 0  # the tv, seen from 1 m
    before = lower.grid().data.copy()
    lifted(habitat_sim, monkeypatch, [HIGH, LOW])
    e.act("move_forward")  # up: a fresh map for the upper floor, centred where it arrives
    assert e.env.state.floor_height_m == pytest.approx(HIGH)
    assert e.floors.current == 1 and e.mapper is not lower
    for _ in range(6):
        e.act("turn_left")  # the upper floor's walls and bed, seen from there
    upper = e.mapper
    assert upper.grid().occupied().any()
    assert occupied_near(upper.grid(), (0.0, 0.0)) == 0  # no tv up here: no overlap
    assert np.array_equal(lower.grid().data, before)  # the lower map is kept as it was
    e.act("move_forward")  # down again: the lower floor's own map, not a new one
    assert e.floors.current == 0 and e.mapper is lower
    assert e.floors.maps[1] is upper and set(e.floors.maps) == {0, 1}


class RecordingClient(Client):
    """The project's Client, noting each next_goal's session and the agent's floor then."""

    def __init__(self, *args, env=None, **kw) -> None:
        super().__init__(*args, **kw)
        self.env, self.asked = env, []

    def next_goal(self, session_id, pose, **kw):
        self.asked.append((session_id, self.env.state.floor_height_m))
        return super().next_goal(session_id, pose, **kw)


def test_each_floor_has_its_own_server_session(habitat_sim, monkeypatch) -> None:
    env = make_env(habitat_sim)
    lifted(habitat_sim, monkeypatch, [HIGH])  # the first forward move climbs
    with (
        ready_client(TEST_ENV) as api,
        RecordingClient("http://testserver", transport=AppTransport(api), env=env) as client,
    ):
        e = controller(env, TV_WATCH, client, max_steps=60)
        with pytest.raises(EpisodeOver):
            e.search()
        sessions = e.sessions.by_floor
        assert set(sessions) == {0, 1} and sessions[0] != sessions[1]
        floors_of = {
            sid: {round(h, 3) for s, h in client.asked if s == sid} for sid in sessions.values()
        }
        # Each session saw poses of its own floor only: its graph holds that floor's nodes.
        assert floors_of == {sessions[0]: {LOW}, sessions[1]: {HIGH}}
        for sid in sessions.values():  # both ended with the episode
            with pytest.raises(ApiError) as gone:
                client.session(sid)
            assert gone.value.code == "SESSION_NOT_FOUND"


def test_goals_only_on_another_floor_are_counted_in_the_coverage(habitat_sim) -> None:
    env = make_env(habitat_sim)
    same = Episode("b-up", SCENE_B, "bed", (1.0, 0.0, 0.0), 2.0, "easy", start_floor_height_m=HIGH)
    chair = Episode("a-0", SCENE_A, "chair", (1.0, 2.0, 0.0), 2.5, "easy")
    found = other_floor_episodes(env, [chair, TV_WATCH, same])
    assert found == [
        {"episode_id": "b-low", "category": "bed", "start_floor_m": LOW, "goal_floors_m": [HIGH]}
    ]
    summary = protocol_summary([], [], other_floor=found)
    assert summary["other_floor_episodes"] == 1
    assert summary["other_floor_by_category"] == {"bed": 1}
    line = coverage_line({**summary, "episodes_run": 3})
    assert line == (
        "coverage: 3 of 3 episodes run (every category is known); 1 run with goals only on "
        "another floor than the start (bed 1), unreachable by design (one floor is mapped at a "
        "time)"
    )
    assert "another floor" in format_protocol({**summary, "episodes_run": 3}, {})
    # Without such episodes (and in summaries written before they were counted): as before.
    assert coverage_line({**summary, "episodes_run": 3, "other_floor_episodes": 0}).endswith(
        "(every category is known)"
    )
    old = {k: v for k, v in summary.items() if not k.startswith("other_floor")}
    assert coverage_line({**old, "episodes_run": 2}) == (
        "coverage: 2 of 2 episodes run (every category is known)"
    )
