"""The agent between plans (sim_runner.agent): it follows the last plan's path with the planner's
own action choice, and hands back to the planner when it must.

No server: the real planner (service.planning.plan) runs in-process on the agent's own map as
the reference; the agent's map is emptied first, so unknown space counts as free and the plan is
a straight line.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from client import Client
from service.planning import plan
from sim_runner.agent import AgentConfig, EpisodeController, _Route
from sim_runner.embedded import EmbeddedEnv
from sim_runner.episodes import generate_episodes
from sim_runner.nav_env import AgentState
from sim_runner.runner import EpisodeRunner

RADIUS = 0.15


@pytest.fixture(scope="module")
def runner_and_episode():
    env = EmbeddedEnv()
    episode = generate_episodes(env, "test", 1, seed=0)[0]
    # The client is never called: follow() works on the agent's own map.
    runner = EpisodeRunner(env, Client("http://127.0.0.1:9"), AgentConfig())
    yield runner, episode
    runner.client.close()


@pytest.fixture
def ep(runner_and_episode) -> EpisodeController:
    runner, episode = runner_and_episode
    e = EpisodeController(runner.env, runner.client, runner.config, episode, seed=0)
    e.mapper.reset()
    e.log.actions.append("move_forward")  # follow() runs after an action
    return e


def face(e: EpisodeController, heading: float, xy: tuple[float, float] | None = None) -> None:
    x, y = xy if xy is not None else e.env.state.xy
    e.env.reset(AgentState(x, y, heading))


def goal_at(e: EpisodeController, bearing: float, distance: float = 2.0) -> tuple[float, float]:
    x, y = e.env.state.xy
    return (x + distance * math.cos(bearing), y + distance * math.sin(bearing))


def reference(e: EpisodeController, goal: tuple[float, float]):
    s = e.env.state
    return plan(e.grid(goal), s.xy, [goal], heading_rad=s.heading_rad, agent_radius_m=RADIUS)


@pytest.mark.parametrize("bearing", [0.3, -2.0])
def test_follow_chooses_the_planners_action(ep: EpisodeController, bearing: float) -> None:
    goal = goal_at(ep, bearing)
    chosen = []
    # Headings 7 degrees off the 30-degree lattice around the goal's bearing: no near-ties,
    # except 6 turns either way (k = 6), where the planner's pick is rounding noise.
    for k in (0, 1, 2, 3, 4, 5, 7, 8, 9, 10, 11):
        face(ep, bearing + math.radians(7 + 30 * k))
        p = reference(ep, goal)
        action = ep.follow(_Route(p.path_xy, RADIUS), collided=False)
        assert action == p.next_action, k
        chosen.append(action)
    assert set(chosen) == {"move_forward", "turn_left", "turn_right"}


def test_follow_turns_toward_the_next_waypoint_past_a_reached_corner(ep: EpisodeController) -> None:
    x, y = ep.env.state.xy
    face(ep, 0.0)
    path = np.array([(x, y), (x + 0.2, y), (x + 0.2, y + 2.0)])  # the corner is 0.2 m ahead
    route = _Route(path, RADIUS)
    assert ep.follow(route, collided=False) == "turn_left"
    assert route.target == 2
    face(ep, math.pi / 2)
    assert ep.follow(route, collided=False) == "move_forward"


def test_follow_hands_back_to_the_planner(ep: EpisodeController) -> None:
    bearing = 0.4
    goal = goal_at(ep, bearing)
    face(ep, bearing)
    p = reference(ep, goal)
    assert p.next_action == "move_forward"

    def follow(**route) -> str | None:
        return ep.follow(_Route(p.path_xy, RADIUS, **route), collided=False)

    assert follow() == "move_forward"
    assert ep.follow(_Route(p.path_xy, RADIUS), collided=True) is None
    assert follow(actions=ep.cfg.replan_every) is None
    assert follow(actions=ep.cfg.replan_every - 1) == "move_forward"
    # Off the path by more than off_path_m.
    x, y = ep.env.state.xy
    side = (x - 0.35 * math.sin(bearing), y + 0.35 * math.cos(bearing))
    face(ep, bearing, side)
    assert follow() is None
    # Within waypoint_radius_m of the path's end: the planner says whether it is reached.
    face(ep, bearing, tuple(p.path_xy[-1] - 0.2 * np.array([math.cos(bearing), 0.0])))
    assert follow() is None
    # A turn that would undo the last action.
    face(ep, bearing - math.radians(60), (x, y))
    assert follow() == "turn_left"
    ep.log.actions.append("turn_right")
    assert follow() is None


def test_follow_replans_when_the_map_blocks_the_route(ep: EpisodeController) -> None:
    bearing = -1.0
    goal = goal_at(ep, bearing)
    face(ep, bearing + math.radians(60))
    p = reference(ep, goal)
    route = _Route(p.path_xy, RADIUS)
    assert ep.follow(route, collided=False) == "turn_right"
    # An obstacle appears across the path, 1 m ahead (a collision mark is a 20 cm band).
    x, y = ep.env.state.xy
    for lateral in (-0.1, 0.1):
        bx = x + 0.9 * math.cos(bearing) - lateral * math.sin(bearing)
        by = y + 0.9 * math.sin(bearing) + lateral * math.cos(bearing)
        ep.mapper.mark_collision(bx, by, bearing)
    assert ep.follow(route, collided=False) is None
    detour = reference(ep, goal)
    assert detour.distance_m > p.distance_m + 0.05  # the planner goes around it


def test_an_episode_whose_server_is_gone_fails_with_the_transport_cause(runner_and_episode):
    # Port 9 refuses: the client's TransportError ends this episode, not the run.
    runner, episode = runner_and_episode
    record = runner.run(episode)
    assert not record.success
    assert record.failure_cause == "transport_error:ConnectError"
