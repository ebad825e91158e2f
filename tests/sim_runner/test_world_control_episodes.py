"""World controls in real episodes: methods that see only detections and geometry do not notice.

Detection Seeker and Topological Exploration score with detections (from the semantic image)
and the map (from depth), never with colour, so under ``paint-swap`` and ``recolour-target``
they take the same actions, step for step, as in the plain houses, while the frames they were
shown differ. The agent runs against the server in this process (an untrained network: these
methods give the value no weight).
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest
from fastapi.testclient import TestClient

from client import Client
from client.vocabulary import DIRECTIONS
from service.app import create_app
from service.config import Settings
from sim_runner.agent import AgentConfig
from sim_runner.embedded import EmbeddedEnv
from sim_runner.episodes import generate_episodes, start_state
from sim_runner.nav_env import SimCamera
from sim_runner.runner import EpisodeRunner

CAM = SimCamera(width=64, height=64)
MAX_STEPS = 60


@pytest.fixture(scope="module")
def client() -> Iterator[Client]:
    app = create_app(Settings(untrained=True, untrained_input_size=32, torch_threads=1))
    with TestClient(app) as test_client:
        deadline = time.monotonic() + 60
        while test_client.get("/readyz").status_code != 200:
            assert time.monotonic() < deadline, "the model did not load"
            time.sleep(0.05)
        # The project's client over the in-process app's transport.
        with Client("http://testserver", transport=test_client._transport) as c:
            yield c


@pytest.fixture(scope="module")
def episodes():
    return generate_episodes(EmbeddedEnv(camera=CAM), "val", 2, seed=3)


@pytest.mark.parametrize("method", ["detection_seeker", "topological_exploration"])
@pytest.mark.parametrize(
    ("control", "looks"),
    [("paint-swap", "classic"), ("recolour-target", "classic"), ("paint-swap", "contents")],
)
def test_geometry_methods_act_the_same_under_a_world_control(
    client: Client, episodes, method: str, control: str, looks: str
) -> None:
    config = AgentConfig(method=method, max_steps=MAX_STEPS)
    plain = EpisodeRunner(EmbeddedEnv(camera=CAM, world=looks), client, config)
    world = EpisodeRunner(
        EmbeddedEnv(camera=CAM, world=looks, world_control=control), client, config
    )
    for episode in episodes:
        a, b = plain.run(episode), world.run(episode)
        assert a.failure_cause is None or not a.failure_cause.startswith("server")
        assert len(a.actions) > DIRECTIONS  # it went beyond the first scan
        assert a.actions == b.actions
        assert a.path_xy == b.path_xy and a.success == b.success
        # ... in a world that looked different: the first frame (paint-swap); the target's
        # colours (recolour-target: its pixels change only where it is in view).
        for env in (plain.env, world.env):
            env.load(episode.scene_id)
            env.set_episode_target(episode.category)
        if control == "paint-swap":
            s = start_state(episode)
            first = [env.view(s.xy, s.heading_rad).rgb for env in (plain.env, world.env)]
            assert not np.array_equal(*first)
        else:
            target = [o for o in world.env.house.objects if o.category == episode.category]
            plain_rgb = {o.id: o.rgb for o in plain.env.house.objects}
            assert target and all(o.rgb != plain_rgb[o.id] for o in target)
