"""A model's own classes: the checkpoint's class list is the server's category list.

A six-class network (HM3D ObjectNav's classes) whose last layer answers a known value per class
is saved, served in-process, and searched with; the five-class untrained network beside it
keeps the five. Nothing here is a stand-in: the real checkpoint code, runtimes, app and store.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch
from fastapi.testclient import TestClient

from client.vocabulary import CATEGORIES, DIRECTIONS
from client.wire import encode_image
from service.config import Settings
from service.inference.runtimes.build import make_runtime
from service.model import (
    CLASSES,
    QNetwork,
    load_checkpoint,
    read_metadata,
    save_checkpoint,
    untrained_model,
)
from service.model.loading import served_classes
from service.policy import SessionConfig, SessionState, StateUnreadable
from service.policy.categories import UnknownCategory
from tests.service.inprocess import ready_app as ready

HM3D = ("chair", "bed", "plant", "toilet", "tv_monitor", "sofa")
SIZE = (32, 32)
#: The value the six-class network gives every image, per class: 0.1, 0.2, ... 0.6.
VALUES = {c: round(0.1 * (i + 1), 6) for i, c in enumerate(HM3D)}
POSE = {"x": 0.0, "y": 0.0, "heading_rad": 0.0}


def known_values_network(classes: tuple[str, ...]) -> QNetwork:
    """A network whose q(I, c, a) is 0.1 (c + 1) - 0.01 a for every image I."""
    model, _ = untrained_model(SIZE, classes=classes)
    with torch.no_grad():
        model.fc3.weight.zero_()
        bias = torch.tensor(
            [0.1 * (c + 1) - 0.01 * a for c in range(len(classes)) for a in range(3)]
        )
        model.fc3.bias.copy_(bias)
    return model.eval()


@pytest.fixture(scope="module")
def six_class_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    model = known_values_network(HM3D)
    _, metadata = untrained_model(SIZE, classes=HM3D)
    path = tmp_path_factory.mktemp("six") / "vlv-qnet.pt"
    save_checkpoint(path, model, metadata)
    # A calibration beside it may name the model's own classes.
    (path.parent / "stop_distances.json").write_text(json.dumps({"vlv": {"plant": 0.9}}))
    return path


@pytest.fixture(scope="module")
def six(six_class_checkpoint: Path) -> Iterator[TestClient]:
    c = ready(Settings(checkpoint=six_class_checkpoint, torch_threads=1, runtime="torch"))
    yield c
    c.__exit__(None, None, None)


@pytest.fixture(scope="module")
def five() -> Iterator[TestClient]:
    c = ready(Settings(untrained=True, untrained_input_size=32, torch_threads=1))
    yield c
    c.__exit__(None, None, None)


def panorama_images() -> list[str]:
    rng = np.random.default_rng(0)
    return [encode_image(rng.integers(0, 256, (24, 24, 3), np.uint8)) for _ in range(DIRECTIONS)]


def test_the_checkpoint_keeps_its_classes(six_class_checkpoint: Path) -> None:
    model, metadata = load_checkpoint(six_class_checkpoint)
    assert metadata.classes == model.classes == HM3D
    assert read_metadata(six_class_checkpoint).classes == HM3D  # without reading the weights
    assert served_classes(six_class_checkpoint) == HM3D
    assert served_classes(six_class_checkpoint, untrained=True) == CLASSES == CATEGORIES
    with torch.no_grad():
        q = model(torch.zeros(2, 3, *SIZE))
    assert q.shape == (2, 6, 3)
    assert np.allclose(q.amax(-1)[0].numpy(), list(VALUES.values()), atol=1e-6)


@pytest.mark.parametrize("runtime", ["torch", "onnx", "bf16"])
def test_every_runtime_serves_the_six_classes(six_class_checkpoint: Path, runtime: str) -> None:
    model, metadata = load_checkpoint(six_class_checkpoint)
    served = make_runtime(runtime, model, metadata, threads=1)
    q = served.predict(np.zeros((3, 3, *SIZE), np.float32))
    assert q.shape == (3, 6, 3)
    assert np.allclose(q.max(-1)[1], list(VALUES.values()), atol=0.01)


def test_a_checkpoint_names_its_classes_well() -> None:
    from service.model import CheckpointError, ModelMetadata

    for bad in ((), ("chair", "chair"), ("tv monitor",), ("",)):
        with pytest.raises(CheckpointError, match="metadata class"):
            ModelMetadata(classes=bad)
    assert ModelMetadata(classes=["tv_monitor", "sofa"]).classes == ("tv_monitor", "sofa")


def test_the_model_route_lists_the_six_and_value_answers_six_columns(six: TestClient) -> None:
    info = six.get("/v1/model").json()
    assert info["classes"] == list(HM3D)
    assert info["metadata"]["classes"] == list(HM3D)
    assert info["stop_distances"] == {"vlv": {"plant": 0.9}}
    r = six.post("/v1/value", json={"images": panorama_images()[:2]})
    assert r.status_code == 200, r.text
    assert r.json()["classes"] == list(HM3D)
    assert np.allclose(r.json()["values"][0], list(VALUES.values()), atol=1e-5)


@pytest.mark.parametrize("category", ["plant", "tv_monitor", "bed"])
def test_a_search_for_a_class_of_the_model_scores_its_own_column(
    six: TestClient, category: str
) -> None:
    r = six.post("/v1/sessions", json={"category": category})
    assert r.status_code == 201, r.text
    sid = r.json()["session_id"]
    stop = r.json()["config"]["stop_distance_m"]
    assert stop == (0.9 if category == "plant" else 1.0 if category != "bed" else 1.5)
    body = {"pose": POSE, "panorama": {"images": panorama_images()}}
    r = six.post(f"/v1/sessions/{sid}/next_goal", json=body)
    assert r.status_code == 200, r.text
    assert r.json()["action"] == "goal" and r.json()["nodes"] == 1
    view = six.get(f"/v1/sessions/{sid}").json()
    assert view["config"]["category"] == category
    # The value column is picked by the class's name in the model's list.
    assert np.allclose(view["nodes"][0]["values"], [VALUES[category]] * DIRECTIONS, atol=1e-5)


@pytest.mark.parametrize(
    ("client", "category", "served"),
    [("six", "couch", HM3D), ("six", "dining_table", HM3D), ("five", "plant", CATEGORIES)],
)
def test_a_class_the_model_lacks_gets_the_envelope(
    request: pytest.FixtureRequest, client: str, category: str, served: tuple[str, ...]
) -> None:
    c = request.getfixturevalue(client)
    r = c.post("/v1/sessions", json={"category": category})
    assert r.status_code == 422, r.text
    error = r.json()["error"]
    assert error["code"] == "UNKNOWN_CATEGORY"
    assert error["message"] == (
        f"category: unknown category '{category}'; one of {', '.join(served)}"
    )
    assert error["details"][0]["type"] == "unknown_category"
    assert error["details"][0]["input"] == category


def test_the_five_class_model_still_searches_for_a_bed(five: TestClient) -> None:
    assert five.get("/v1/model").json()["classes"] == list(CATEGORIES)
    r = five.post("/v1/sessions", json={"category": "bed"})
    assert r.status_code == 201, r.text
    sid = r.json()["session_id"]
    body = {"pose": POSE, "panorama": {"images": panorama_images()}}
    r = five.post(f"/v1/sessions/{sid}/next_goal", json=body)
    assert r.status_code == 200 and r.json()["action"] == "goal", r.text


def test_a_session_of_another_models_class_survives_and_says_why_images_fail(
    five: TestClient,
) -> None:
    """A session made under the six-class model (a shared store, a new model) reads back
    under the five-class one: its images cannot be scored for 'plant' (409), its robot's own
    values can."""
    state = SessionState(SessionConfig.create("plant", categories=HM3D))
    store = five.app.state.vlv.sessions
    sid = asyncio.run(store.create(state.to_bytes()))
    before = five.get(f"/v1/sessions/{sid}").json()
    assert before["config"]["category"] == "plant"
    body = {"pose": POSE, "panorama": {"images": panorama_images()}}
    r = five.post(f"/v1/sessions/{sid}/next_goal", json=body)
    assert r.status_code == 409, r.text
    assert r.json()["error"]["code"] == "CATEGORY_NOT_SERVED"
    assert r.json()["error"]["details"] == {"category": "plant", "categories": list(CATEGORIES)}
    assert five.get(f"/v1/sessions/{sid}").json() == before  # unchanged
    values = {"pose": POSE, "panorama": {"values": [0.5] * DIRECTIONS}}
    r = five.post(f"/v1/sessions/{sid}/next_goal", json=values)
    assert r.status_code == 200 and r.json()["nodes"] == 1, r.text


def test_a_stored_state_names_any_class_but_only_a_class_name() -> None:
    state = SessionState(SessionConfig.create("tv_monitor", categories=HM3D))
    assert SessionState.from_bytes(state.to_bytes()).config.category == "tv_monitor"
    with pytest.raises(UnknownCategory, match="one of bed, chair"):
        SessionConfig.create("tv_monitor")  # the five, where no model's list is given
    forged = SessionConfig.create("bed")
    object.__setattr__(forged, "category", "tv monitor")  # no class name: a forgery
    with pytest.raises(StateUnreadable, match="names no category"):
        SessionState.from_bytes(SessionState(forged).to_bytes())


def test_a_flood_of_a_category_is_not_echoed(five: TestClient) -> None:
    r = five.post("/v1/sessions", json={"category": "x" * 100_000})
    assert r.status_code == 422 and r.json()["error"]["code"] == "UNKNOWN_CATEGORY"
    assert len(r.text) < 1000  # the name cut to 64 characters, the details' input to 200
