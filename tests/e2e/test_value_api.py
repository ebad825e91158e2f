"""/v1/value, /v1/model and health over a real server, through the client."""

from __future__ import annotations

import asyncio
import base64
import json
import re
from pathlib import Path

import cv2
import httpx
import numpy as np
import pytest
import torch

from client import AsyncClient, Client, encode_image
from service.model import DEFAULT_CHECKPOINT

CLASSES = ["bed", "chair", "couch", "dining_table", "toilet"]


def random_images(n: int, seed: int = 0, size: tuple[int, int] = (96, 128)) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (*size, 3), dtype=np.uint8) for _ in range(n)]


def histogram(metrics_text: str, name: str) -> tuple[float, float]:
    """(count, sum) of an unlabelled Prometheus histogram."""
    count = re.search(rf"^{name}_count (\S+)$", metrics_text, re.M)
    total = re.search(rf"^{name}_sum (\S+)$", metrics_text, re.M)
    assert count and total, f"{name} missing from /metrics"
    return float(count.group(1)), float(total.group(1))


def test_health_ready_and_model(base_url: str) -> None:
    with Client(base_url) as c:
        assert c.health()
        assert c.ready()
        info = c.model()
    assert list(info.classes) == CLASSES
    assert list(info.actions) == ["move_forward", "turn_left", "turn_right"]
    # The shipped default model (issue 5), made by `python -m sim_runner train`.
    assert info.trained is True
    assert Path(info.checkpoint) == DEFAULT_CHECKPOINT
    # What the shipped files say, read here without the server's readers.
    shipped = torch.load(DEFAULT_CHECKPOINT, weights_only=True)["metadata"]
    assert info.input_size == tuple(shipped["input_size"])
    assert info.metadata["training"] == shipped["training"]
    assert info.metadata["training"]["supervision"] == "vlv"
    assert info.runtime == "torch"
    assert info.metadata["architecture"] == info.architecture
    # Its calibration ships beside it, and the client reads it back.
    calibration = DEFAULT_CHECKPOINT.parent / "stop_distances.json"
    assert info.stop_distances == json.loads(calibration.read_text())
    assert Path(info.stop_distances_source) == calibration


def test_values_one_finite_row_per_image_in_request_order(base_url: str) -> None:
    images = random_images(5)
    with Client(base_url) as c:
        together = c.value(images)
        alone = [c.value([im]).values[0] for im in images]
    assert together.classes == tuple(CLASSES)
    assert together.values.shape == (5, 5)
    assert together.q_values.shape == (5, 5, 3)
    assert np.isfinite(together.values).all()
    np.testing.assert_allclose(together.values, together.q_values.max(axis=2), rtol=0, atol=1e-6)
    # Row i is image i's score, whatever else shares its forward pass.
    np.testing.assert_allclose(together.values, np.stack(alone), rtol=0, atol=1e-4)
    # Different images get different scores (the rows are not one broadcast value).
    assert np.ptp(together.values[:, 0]) > 0


def test_jpeg_and_data_url_inputs(base_url: str) -> None:
    image = random_images(1, seed=3)[0]
    png = encode_image(image, "png")
    with Client(base_url) as c:
        plain = c.value([png]).values
        data_url = c.value(["data:image/png;base64," + png]).values
        jpeg = c.value([encode_image(image, "jpeg", jpeg_quality=100)]).values
    np.testing.assert_allclose(plain, data_url, atol=1e-6)
    # The server values a JPEG as the pixels it decodes to: the same pixels sent as a PNG get
    # the same values (decoded here with OpenCV, as the server does).
    jpeg_bytes = base64.b64decode(encode_image(image, "jpeg", jpeg_quality=100))
    decoded = cv2.imdecode(np.frombuffer(jpeg_bytes, np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1]
    assert np.abs(decoded.astype(int) - image).max() > 0  # lossy: the pixels changed
    with Client(base_url) as c:
        as_png = c.value([encode_image(np.ascontiguousarray(decoded), "png")]).values
    np.testing.assert_allclose(jpeg, as_png, rtol=0, atol=1e-5)


def test_64_concurrent_requests_are_batched(base_url: str) -> None:
    images = random_images(64, seed=7, size=(64, 64))
    before = httpx.get(f"{base_url}/metrics").text
    count0, sum0 = histogram(before, "vlv_batch_size")

    async def run() -> list[np.ndarray]:
        async with AsyncClient(base_url) as c:
            results = await asyncio.gather(*(c.value([im]) for im in images))
        return [r.values[0] for r in results]

    rows = asyncio.run(run())
    assert len(rows) == 64 and all(np.isfinite(r).all() and r.shape == (5,) for r in rows)
    after = httpx.get(f"{base_url}/metrics").text
    count1, sum1 = histogram(after, "vlv_batch_size")
    assert sum1 - sum0 == 64  # every image went through a forward pass exactly once
    forwards = count1 - count0
    assert forwards < 64, f"no batching: {forwards} forward passes for 64 requests"
    # The bucket counts show forward passes holding more than one image.
    le1 = re.search(r'^vlv_batch_size_bucket\{le="1.0"\} (\S+)$', after, re.M)
    assert le1 is not None and float(le1.group(1)) < count1


@pytest.mark.parametrize("route", ["/healthz", "/readyz", "/metrics", "/v1/model"])
def test_introspection_routes_answer(base_url: str, route: str) -> None:
    r = httpx.get(base_url + route)
    assert r.status_code == 200
    if route == "/metrics":
        assert "vlv_http_requests_total" in r.text
        assert "vlv_model_ready 1.0" in r.text


def test_openapi_documents_the_contract(base_url: str) -> None:
    spec = httpx.get(f"{base_url}/openapi.json").json()
    for path in ("/v1/value", "/v1/plan", "/v1/model", "/healthz", "/readyz"):
        assert path in spec["paths"], path
    plan_422 = spec["paths"]["/v1/plan"]["post"]["responses"]["422"]
    assert "ErrorResponse" in str(plan_422)


def test_the_unversioned_value_path_is_the_same_operation(base_url: str) -> None:
    images = [encode_image(im) for im in random_images(3, seed=5)]
    with httpx.Client(base_url=base_url, timeout=60) as c:
        versioned = c.post("/v1/value", json={"images": images})
        plain = c.post("/value", json={"images": images})
        assert versioned.status_code == plain.status_code == 200
        assert plain.json() == versioned.json()
        bad = c.post("/value", json={"images": ["aGVsbG8="]})  # base64 of "hello"
        assert bad.status_code == 422 and bad.json()["error"]["code"] == "INVALID_IMAGE"
        paths = c.get("/openapi.json").json()["paths"]
    assert {"/value", "/v1/value"} <= set(paths)
    assert (
        paths["/value"]["post"]["responses"].keys()
        == paths["/v1/value"]["post"]["responses"].keys()
    )
