"""Property tests of the wire codecs and the grid's geometry, over many shapes and values.

Each property says what it checks, counts how many examples reach the branch it is about
(unknown cells, the pure-Python PNG encoder, origins off the cell lattice...) and asserts that
share at the end, so a strategy that stops reaching it fails the test instead of passing empty.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from client import wire
from client.grid import OccupancyGrid
from client.wire import decode_grid, decode_image, encode_grid, encode_image, png_bytes

SETTINGS = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
shapes = st.tuples(st.integers(1, 40), st.integers(1, 40))
# Occupancy values: -1 (unknown) or 0-100, with runs of each kind (hypothesis's fill).
cells = st.one_of(st.just(-1), st.integers(0, 100), st.sampled_from([0, 100]))
resolutions = st.floats(1e-3, 10.0, allow_nan=False)
coordinates = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False)


@st.composite
def grids(draw: st.DrawFn) -> OccupancyGrid:
    data = draw(hnp.arrays(np.int8, shapes, elements=cells))
    origin = (draw(coordinates), draw(coordinates))
    return OccupancyGrid(data, draw(resolutions), origin)


def test_grids_round_trip_through_both_encodings() -> None:
    """decode_grid(encode_grid(g)) gives g back exactly: cells (unknown -1 included), shape,
    resolution and origin, for PNG and .npy."""
    seen: Counter[str] = Counter()

    @SETTINGS
    @given(grid=grids(), encoding=st.sampled_from(["png", "npy"]))
    def round_trip(grid: OccupancyGrid, encoding: str) -> None:
        wire_grid = encode_grid(grid, encoding)
        back = decode_grid(**wire_grid)
        assert back.data.dtype == np.int8
        np.testing.assert_array_equal(back.data, grid.data)
        assert back.resolution_m == grid.resolution_m
        assert back.origin_xy == grid.origin_xy
        mixed = bool((grid.data == -1).any() and (grid.data >= 0).any())
        seen[f"{encoding} with unknown and known cells"] += mixed
        event(f"{encoding}: {'mixed' if mixed else 'uniform'}")

    round_trip()
    print(f"grid round trip: {dict(seen)}")
    assert seen["png with unknown and known cells"] >= 8, seen
    assert seen["npy with unknown and known cells"] >= 8, seen


def test_png_images_round_trip_and_both_encoders_agree() -> None:
    """A PNG image decodes to exactly its pixels, whether OpenCV or the pure-Python encoder
    (what a client without OpenCV sends) wrote it."""
    seen: Counter[str] = Counter()

    @SETTINGS
    @given(rgb=hnp.arrays(np.uint8, st.tuples(st.integers(1, 48), st.integers(1, 48), st.just(3))))
    def round_trip(rgb: np.ndarray) -> None:
        np.testing.assert_array_equal(decode_image(encode_image(rgb)), rgb)
        pure = wire.b64encode(png_bytes(rgb))
        np.testing.assert_array_equal(decode_image(pure), rgb)
        varied = bool(np.ptp(rgb) > 0 and rgb.shape[0] > 1 and rgb.shape[1] > 1)
        seen["varied 2-D images"] += varied
        event("varied" if varied else "flat or a line")

    round_trip()
    print(f"image round trip: {dict(seen)}")
    assert seen["varied 2-D images"] >= 30, seen


def test_jpeg_images_keep_their_size_and_roughly_their_pixels() -> None:
    """A JPEG (lossy) of two flat halves decodes to an image of the same size whose halves keep
    their colours away from the edge between them (within 8 levels on average)."""
    seen: Counter[str] = Counter()

    @settings(max_examples=60, deadline=None)
    @given(
        size=st.tuples(st.integers(16, 64), st.integers(8, 64)),
        colour=st.tuples(*[st.integers(0, 255)] * 3),
    )
    def round_trip(size: tuple[int, int], colour: tuple[int, int, int]) -> None:
        rgb = np.empty((*size, 3), np.uint8)
        rgb[:] = colour
        rgb[: size[0] // 2] = 255 - np.array(colour, np.uint8)  # an edge to code
        back = decode_image(encode_image(rgb, "jpeg")).astype(float)
        assert back.shape == rgb.shape
        half = size[0] // 2  # each half's mean colour, 4 rows away from the edge between them
        np.testing.assert_allclose(back[half + 4 :].mean(axis=(0, 1)), colour, atol=8.0)
        np.testing.assert_allclose(
            back[: half - 4].mean(axis=(0, 1)), 255 - np.array(colour), atol=8.0
        )
        seen["odd sides (partial MCU blocks)"] += size[0] % 8 != 0 or size[1] % 8 != 0

    round_trip()
    assert seen["odd sides (partial MCU blocks)"] >= 20, seen


def test_world_to_cell_inverts_cell_to_world() -> None:
    """world_to_cell(cell_to_world(r, c)) == (r, c) for any cell (inside the grid or not), any
    resolution and origin; a point anywhere in a cell (not only its centre) maps to it."""
    seen: Counter[str] = Counter()

    @SETTINGS
    @given(
        row=st.one_of(st.integers(0, 19), st.integers(-500, 500)),
        col=st.one_of(st.integers(0, 29), st.integers(-500, 500)),
        res=resolutions,
        origin=st.tuples(coordinates, coordinates),
        frac=st.tuples(st.floats(0.05, 0.95), st.floats(0.05, 0.95)),
    )
    def inverse(
        row: int, col: int, res: float, origin: tuple[float, float], frac: tuple[float, float]
    ) -> None:
        grid = OccupancyGrid(np.zeros((20, 30), np.int8), res, origin)
        x, y = grid.cell_to_world(row, col)
        assert grid.world_to_cell(x, y) == (row, col)
        # A point inside the cell, away from its edges by 5% of a cell.
        px = origin[0] + (col + frac[1]) * res
        py = origin[1] + (row + frac[0]) * res
        assert grid.world_to_cell(px, py) == (row, col)
        on_grid = 0 <= row < 20 and 0 <= col < 30
        assert grid.contains(x, y) == on_grid
        seen["on the grid"] += on_grid
        seen["off-lattice origin"] += not math.isclose(origin[0] / res, round(origin[0] / res))
        event("on the grid" if on_grid else "off the grid")

    inverse()
    print(f"world_to_cell: {dict(seen)}")
    assert seen["on the grid"] >= 10 and seen["off-lattice origin"] >= 60, seen


@pytest.mark.parametrize("value", [101, 127, -2, -128])
def test_out_of_range_cells_are_refused_on_the_wire(value: int) -> None:
    """The wire holds -1 or 0-100 only: an .npy with another value is INVALID_MAP."""
    data = np.zeros((4, 4), np.int8)
    data[1, 2] = value
    wire_grid = encode_grid(OccupancyGrid(data, 0.05), "npy")
    with pytest.raises(wire.WireError) as err:
        decode_grid(**wire_grid)
    assert err.value.code == "INVALID_MAP"
