"""Wire codecs: round trips and the error codes of malformed payloads."""

from __future__ import annotations

import base64
import importlib
import sys
from collections.abc import Iterator

import cv2
import numpy as np
import pytest

import client.mapping as mapping  # imported with OpenCV; a test reloads it without OpenCV
from client import (
    OccupancyGrid,
    WireError,
    decode_grid,
    decode_image,
    encode_grid,
    encode_image,
    wire,
)
from client.wire import image_side, png_bytes


def grid(seed: int = 0, shape: tuple[int, int] = (37, 53)) -> OccupancyGrid:
    rng = np.random.default_rng(seed)
    data = rng.choice(np.array([-1, 0, 10, 50, 65, 100], np.int8), size=shape)
    return OccupancyGrid(data, 0.05, (-1.25, 3.5))


@pytest.mark.parametrize("encoding", ["png", "npy"])
def test_grid_round_trip_is_exact(encoding: str) -> None:
    g = grid()
    wire = encode_grid(g, encoding)
    back = decode_grid(**wire)
    assert back.data.dtype == np.int8
    np.testing.assert_array_equal(back.data, g.data)
    assert back.resolution_m == g.resolution_m and back.origin_xy == g.origin_xy


def test_grid_png_uses_255_for_unknown_and_keeps_rows() -> None:
    g = grid()
    raw = base64.b64decode(encode_grid(g, "png")["data"])
    img = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_UNCHANGED)
    assert img.shape == g.shape  # row i of the PNG is row i of the grid: no flip
    np.testing.assert_array_equal(img == 255, g.data == -1)
    np.testing.assert_array_equal(img[g.data >= 0], g.data[g.data >= 0])


def test_grid_cell_geometry_follows_nav_msgs() -> None:
    g = OccupancyGrid.empty((10, 20), 0.1, (1.0, 2.0))
    assert g.cell_to_world(0, 0) == pytest.approx((1.05, 2.05))
    assert g.world_to_cell(1.05, 2.05) == (0, 0)
    assert g.world_to_cell(2.99, 2.01) == (0, 19)  # x picks the column, y the row
    assert g.contains(2.99, 2.99) and not g.contains(3.0, 2.5) and not g.contains(0.99, 2.5)


def test_grid_rejects_wrong_arrays() -> None:
    with pytest.raises(ValueError, match="int8"):
        OccupancyGrid(np.zeros((4, 4)), 0.05)
    with pytest.raises(ValueError, match="resolution"):
        OccupancyGrid(np.zeros((4, 4), np.int8), 0.0)


@pytest.mark.parametrize("fmt", ["png", "jpeg"])
def test_image_round_trip(fmt: str) -> None:
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 256, (24, 40, 3), dtype=np.uint8)
    rgb[:, :20] = (255, 0, 0)  # pure red: checks the channel order survives
    back = decode_image(encode_image(rgb, fmt))
    assert back.shape == rgb.shape and back.dtype == np.uint8
    if fmt == "png":
        np.testing.assert_array_equal(back, rgb)
    assert back[12, 5, 0] > 200 and back[12, 5, 2] < 60


def test_grey_image_becomes_rgb() -> None:
    ok, buf = cv2.imencode(".png", np.full((8, 9), 77, np.uint8))
    assert ok
    back = decode_image(base64.b64encode(buf.tobytes()).decode())
    assert back.shape == (8, 9, 3) and (back == 77).all()


def test_data_url_prefix_accepted() -> None:
    rgb = np.zeros((4, 4, 3), np.uint8)
    assert decode_image("data:image/png;base64," + encode_image(rgb)).shape == (4, 4, 3)


@pytest.mark.parametrize(
    ("text", "code"),
    [
        ("***", "INVALID_BASE64"),
        ("abc", "INVALID_BASE64"),  # wrong padding
        ("data:image/png;base64", "INVALID_BASE64"),
        (base64.b64encode(b"GIF89a....").decode(), "INVALID_IMAGE"),
        (base64.b64encode(b"\x89PNG\r\n\x1a\n" + b"\x01" * 64).decode(), "INVALID_IMAGE"),
    ],
)
def test_image_errors(text: str, code: str) -> None:
    with pytest.raises(WireError) as err:
        decode_image(text, index=3)
    assert err.value.code == code


def test_image_side_limit_read_from_header() -> None:
    big = encode_image(np.zeros((2, 300, 3), np.uint8))
    with pytest.raises(WireError) as err:
        decode_image(big, max_side=256)
    assert err.value.code == "IMAGE_TOO_LARGE"
    assert err.value.details["width"] == 300
    jpeg = encode_image(np.zeros((280, 8, 3), np.uint8), "jpeg")
    with pytest.raises(WireError) as err:
        decode_image(jpeg, max_side=256)
    assert err.value.details["height"] == 280


def test_grid_cell_limit() -> None:
    wire = encode_grid(OccupancyGrid(np.zeros((50, 50), np.int8), 0.05), "png")
    with pytest.raises(WireError) as err:
        decode_grid(**wire, max_cells=2499)
    assert err.value.code == "GRID_TOO_LARGE"
    assert decode_grid(**wire, max_cells=2500).shape == (50, 50)


def test_crop_keeps_world_coordinates() -> None:
    g = OccupancyGrid.empty((100, 80), 0.05, (-2.0, 1.0))
    data = g.data.copy()
    data[40:50, 30:35] = 0
    data[45, 32] = 100
    g = OccupancyGrid(data, 0.05, g.origin_xy)
    c = g.crop_to_known(margin_m=0.1)
    assert c.shape == (10 + 4, 5 + 4)
    x, y = g.cell_to_world(45, 32)
    assert c.data[c.world_to_cell(x, y)] == 100
    assert c.cell_to_world(0, 0) == pytest.approx(g.cell_to_world(38, 28))
    wide = g.crop_to_known(margin_m=0.0, include_xy=[g.cell_to_world(90, 70)])
    assert wide.shape == (90 - 40 + 1, 70 - 30 + 1)
    assert OccupancyGrid.empty((5, 5), 0.05).crop_to_known().shape == (5, 5)


# --- without OpenCV (the client distribution's extra) ------------------------------------------


@pytest.fixture
def no_opencv(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """As if OpenCV were not installed: `import cv2` raises ImportError (the wire codecs'
    one-time lookup of it is made again, before and after)."""
    monkeypatch.setitem(sys.modules, "cv2", None)
    wire._opencv.cache_clear()
    yield
    wire._opencv.cache_clear()


@pytest.mark.parametrize("shape", [(1, 1, 3), (7, 13, 3), (64, 48, 3), (5, 9), (1, 200)])
def test_the_pure_png_encoder_gives_the_same_pixels_as_opencv_reads(shape: tuple) -> None:
    pixels = np.random.default_rng(sum(shape)).integers(0, 256, shape, dtype=np.uint8)
    raw = png_bytes(pixels)
    assert image_side(raw) == shape[:2]
    back = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_UNCHANGED)
    expected = pixels[:, :, ::-1] if pixels.ndim == 3 else pixels  # OpenCV reads BGR
    np.testing.assert_array_equal(back, expected)


def test_png_encoder_refuses_what_png_cannot_hold() -> None:
    bad_arrays = (np.zeros((4, 4, 3), np.float32), np.zeros((4, 4, 4), np.uint8), np.zeros(4))
    for bad in bad_arrays:
        with pytest.raises(ValueError, match="expected"):
            png_bytes(bad)


def test_without_opencv_png_images_and_grids_encode_to_the_same_pixels(no_opencv: None) -> None:
    rgb = np.random.default_rng(3).integers(0, 256, (30, 40, 3), dtype=np.uint8)
    image_wire = encode_image(rgb)
    g = grid()
    grid_wire = encode_grid(g, "png")
    with pytest.raises(ImportError, match=r"needs OpenCV.*vlv-client\[opencv\]"):
        encode_image(rgb, "jpeg")
    with pytest.raises(ImportError, match="Decoding images needs OpenCV"):
        decode_image(image_wire)
    with pytest.raises(ImportError, match="Decoding a PNG map needs OpenCV"):
        decode_grid(**grid_wire)
    with pytest.raises(ImportError, match=r"mapper\) needs OpenCV"):
        importlib.reload(mapping)
    encode_grid(g, "npy")  # needs numpy only
    sys.modules.pop("cv2")  # OpenCV back: the server's side decodes what the robot sent
    wire._opencv.cache_clear()
    importlib.reload(mapping)
    np.testing.assert_array_equal(decode_image(image_wire), rgb)
    np.testing.assert_array_equal(decode_grid(**grid_wire).data, g.data)
