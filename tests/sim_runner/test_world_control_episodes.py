"""World controls in real episodes: methods that see only detections and geometry do not notice.

Detection Seeker and Topological Exploration score with detections (from the semantic image)
and the map (from depth), never with colour, so under ``paint-swap`` and ``recolour-target``
they take the same actions, step for step, as in the plain houses, while the frames they were
shown differ. The agent runs against the server in this process (an untrained network: these
methods give the value no weight), sending its images (``images_for_baselines``) so that what
differs reaches the server. And these methods act the same, step for step, whether their
images are scored or they send 12 zero values instead, which is what the agent does by default.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from types import SimpleNamespace

import numpy as np
import pytest
from fastapi.testclient import TestClient

from client import Client
from client.vocabulary import DIRECTIONS
from service.app import create_app
from service.config import Settings
from sim_runner.agent import AgentConfig, EpisodeController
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
    [
        ("paint-swap", "classic"),
        ("recolour-target", "classic"),
        ("paint-swap", "contents"),
        ("paint-swap", "spare"),
        ("recolour-target", "spare"),
    ],
)
def test_geometry_methods_act_the_same_under_a_world_control(
    client: Client, episodes, method: str, control: str, looks: str
) -> None:
    config = AgentConfig(method=method, max_steps=MAX_STEPS, images_for_baselines=True)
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


@pytest.mark.parametrize("method", ["detection_seeker", "topological_exploration"])
def test_a_method_that_weighs_no_value_acts_the_same_without_its_images_scored(
    client: Client, episodes, method: str
) -> None:
    scored = AgentConfig(method=method, max_steps=MAX_STEPS, images_for_baselines=True)
    unscored = AgentConfig(method=method, max_steps=MAX_STEPS)
    with_images = EpisodeRunner(EmbeddedEnv(camera=CAM), client, scored)
    with_zeros = EpisodeRunner(EmbeddedEnv(camera=CAM), client, unscored)
    for episode in episodes:
        a, b = with_images.run(episode), with_zeros.run(episode)
        assert len(a.actions) > DIRECTIONS and a.actions == b.actions
        assert a.path_xy == b.path_xy and a.goals_xy == b.goals_xy
        # The server ran its model for the images; for the zeros its model phase only reads
        # the 12 numbers (microseconds, against a forward pass per panorama).
        assert b.timings_s.get("model", 0.0) < 0.01 * a.timings_s["model"]


def test_vlv_still_sends_its_images() -> None:
    # value_unused reads only the config and the episode's id: a stand-in for the controller.
    episode = SimpleNamespace(episode_id="val-00000")
    cases = [
        (AgentConfig(method="vlv"), False),
        (AgentConfig(method="detection_seeker"), True),
        (AgentConfig(method="topological_exploration"), True),
        # eval's labels under a world control name the server preset separately
        (AgentConfig(method="detection_seeker@paint-swap", preset="detection_seeker"), True),
        (AgentConfig(method="vlv+shuffled", value_control="shuffled"), False),
        (AgentConfig(method="detection_seeker", images_for_baselines=True), False),
        (AgentConfig(method="detection_seeker", view_episode="val-00000"), False),
    ]
    for cfg, unused in cases:
        probe = SimpleNamespace(cfg=cfg, episode=episode)
        assert EpisodeController.value_unused(probe) is unused, cfg  # type: ignore[arg-type]
