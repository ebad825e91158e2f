"""Images of a camera that is not square reach the model as their centre part of the input's
aspect ratio (service.model.preprocess.centre_crop), through /v1/value as through a session's
panorama: the values of a 640 x 480 frame are those of its centre 480 x 480."""

from __future__ import annotations

import time

import cv2
import numpy as np
from fastapi.testclient import TestClient

from client import encode_image
from service.app import create_app
from service.config import Settings


def frame(seed: int) -> np.ndarray:
    """A 4:3 frame (64 x 48) with structure everywhere, its sides unlike its centre."""
    rng = np.random.default_rng(seed)
    image = rng.integers(0, 256, (48, 64, 3), np.uint8)
    image[:, :8] = (255, 0, 0)
    image[:, 56:] = (0, 0, 255)
    return image


def values(c: TestClient, images: list[np.ndarray]) -> np.ndarray:
    r = c.post("/v1/value", json={"images": [encode_image(i, "png") for i in images]})
    assert r.status_code == 200, r.text
    return np.asarray(r.json()["q_values"])


def test_a_4_by_3_frame_is_scored_as_its_centre_square() -> None:
    settings = Settings(untrained=True, untrained_input_size=32, torch_threads=1)
    with TestClient(create_app(settings)) as c:
        deadline = time.monotonic() + 60
        while c.get("/readyz").status_code != 200:
            assert time.monotonic() < deadline, "the model did not load"
            time.sleep(0.05)
        frames = [frame(0), frame(1)]
        whole = values(c, frames)
        centre = values(c, [f[:, 8:56] for f in frames])
        np.testing.assert_allclose(whole, centre, atol=1e-5)
        # Squashing the whole frame instead would score other pixels: a different answer.
        squashed = [cv2.resize(f, (48, 48), interpolation=cv2.INTER_AREA) for f in frames]
        assert np.abs(values(c, squashed) - whole).max() > 1e-3
