"""The Python client against a real server of a six-class model (HM3D ObjectNav's classes): it
reads the served classes, sends any category as it is, and gets the server's refusal as an
ApiError with its code."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from client import ApiError, Client
from client.vocabulary import CATEGORIES, DIRECTIONS
from service.model import save_checkpoint, untrained_model
from sim_runner.launcher import ServerProcess, spawn_server

HM3D = ("chair", "bed", "plant", "toilet", "tv_monitor", "sofa")


@pytest.fixture(scope="module")
def six_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    folder = tmp_path_factory.mktemp("six-server")
    model, metadata = untrained_model((32, 32), classes=HM3D)
    checkpoint = save_checkpoint(folder / "vlv-qnet.pt", model, metadata)
    env = {"VLV_CHECKPOINT": str(checkpoint), "VLV_RUNTIME": "torch", "VLV_LOG_LEVEL": "warning"}
    with spawn_server(folder / "logs", env) as server:
        yield server


def test_the_client_searches_for_a_class_the_five_lack(six_server: ServerProcess) -> None:
    assert "plant" not in CATEGORIES  # the client's reference list is the shipped five
    with Client(six_server.url) as c:
        assert c.model().classes == HM3D
        sid = c.create_session("plant")
        rng = np.random.default_rng(0)
        panorama = [rng.integers(0, 256, (32, 32, 3), np.uint8) for _ in range(DIRECTIONS)]
        goal = c.next_goal(sid, (0.0, 0.0, 0.0), images=panorama)
        assert goal.action == "goal" and goal.nodes == 1
        assert c.value(panorama[:1]).classes == HM3D
        with pytest.raises(ApiError) as refused:
            c.create_session("couch")
        assert refused.value.status == 422 and refused.value.code == "UNKNOWN_CATEGORY"
        assert "one of chair, bed, plant, toilet, tv_monitor, sofa" in refused.value.message
