"""Policy Stop's calibrated stop distances: the served calibration reaches new sessions.

The shipped default model carries its calibration (service/model/default/stop_distances.json);
a checkpoint elsewhere brings the stop_distances.json beside it; VLV_STOP_DISTANCES names
another; an untrained network gets the defaults. A session's own stop_distance_m wins.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.config import Settings
from service.model.checkpoint import DEFAULT_CHECKPOINT
from service.policy import DEFAULT_STOP_DISTANCES_M
from service.policy.calibration import read_stop_distances
from tests.service.inprocess import ready_app as ready

SHIPPED = json.loads((DEFAULT_CHECKPOINT.parent / "stop_distances.json").read_text())


def session_stop(c: TestClient, **body) -> float:
    r = c.post("/v1/sessions", json=body)
    assert r.status_code == 201, r.text
    return r.json()["config"]["stop_distance_m"]


def test_the_shipped_model_serves_its_calibration() -> None:
    c = ready(Settings(torch_threads=1))
    try:
        info = c.get("/v1/model").json()
        assert info["stop_distances"] == SHIPPED
        assert info["stop_distances_source"].endswith("default/stop_distances.json")
        # The shipped file calibrates each of the three presets, each its own distances.
        assert set(SHIPPED) == {"vlv", "detection_seeker", "topological_exploration"}
        for method, distances in SHIPPED.items():
            for category, metres in distances.items():
                assert session_stop(c, category=category, method=method) == metres
        assert SHIPPED["detection_seeker"]["bed"] != SHIPPED["vlv"]["bed"]
        # Custom lambdas are no calibrated method; a session's own distance always wins.
        assert session_stop(c, category="bed", lambdas=[1, 1, 1]) == DEFAULT_STOP_DISTANCES_M["bed"]
        assert session_stop(c, category="bed", method="vlv", stop_distance_m=0.4) == 0.4
    finally:
        c.__exit__(None, None, None)


def test_a_checkpoint_brings_the_calibration_beside_it_and_a_setting_overrides(
    tmp_path: Path,
) -> None:
    checkpoint = tmp_path / "model" / "qnet.pt"
    checkpoint.parent.mkdir()
    shutil.copy(DEFAULT_CHECKPOINT, checkpoint)
    (checkpoint.parent / "stop_distances.json").write_text(json.dumps({"vlv": {"chair": 0.6}}))
    c = ready(Settings(checkpoint=checkpoint, torch_threads=1))
    try:
        assert session_stop(c, category="chair", method="vlv") == 0.6
        assert session_stop(c, category="bed", method="vlv") == DEFAULT_STOP_DISTANCES_M["bed"]
    finally:
        c.__exit__(None, None, None)
    override = tmp_path / "mine.json"
    override.write_text(json.dumps({"vlv": {"chair": 0.8}, "detection_seeker": {"bed": 1.1}}))
    c = ready(Settings(checkpoint=checkpoint, stop_distances=override, torch_threads=1))
    try:
        assert session_stop(c, category="chair", method="vlv") == 0.8
        assert session_stop(c, category="bed", method="detection_seeker") == 1.1
        assert c.get("/v1/model").json()["stop_distances_source"] == str(override)
    finally:
        c.__exit__(None, None, None)


def test_an_untrained_network_gets_the_defaults() -> None:
    c = ready(Settings(untrained=True, untrained_input_size=32, torch_threads=1))
    try:
        info = c.get("/v1/model").json()
        assert info["stop_distances"] == {} and info["stop_distances_source"] == "defaults"
        assert session_stop(c, category="toilet") == DEFAULT_STOP_DISTANCES_M["toilet"]
    finally:
        c.__exit__(None, None, None)


@pytest.mark.parametrize(
    ("content", "says"),
    [
        ("not json", "Expecting value"),
        ("[1, 2]", "expected \\{method"),
        ('{"vlv": 3}', "not an object of categories"),
        ('{"vlv": {"sofa": 1.0}}', "unknown category 'sofa'"),
        ('{"vlv": {"bed": -1}}', "must be metres"),
        ('{"vlv": {"bed": 1e9}}', "must be metres"),
        ('{"vlv": {"bed": true}}', "must be metres"),
        ('{"vlv": {"bed": "1.0"}}', "must be metres"),
    ],
)
def test_a_bad_calibration_file_is_refused_with_its_name(
    tmp_path: Path, content: str, says: str
) -> None:
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(ValueError, match=says) as err:
        read_stop_distances(path)
    assert str(path) in str(err.value)
    with pytest.raises(ValueError, match=says):
        create_app(Settings(untrained=True, stop_distances=path))


def test_a_missing_calibration_file_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"nowhere\.json"):
        create_app(Settings(untrained=True, stop_distances=tmp_path / "nowhere.json"))
