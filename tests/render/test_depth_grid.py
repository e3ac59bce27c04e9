"""The depth grid's maths and wire form (server/render/depth_grid.py): linearising window depth, the nearest surface
per cell, uint16 mm with 0 for no surface, zlib + base64 both ways."""

from __future__ import annotations

import base64
import zlib

import numpy as np
import pytest

from server.render import depth_grid as dg
from server.render.content_box import Rect, crop_projection
from server.render.view import FAR_M, NEAR_M, perspective


def window_depth(distance_m: np.ndarray, projection: np.ndarray) -> np.ndarray:
    z = -np.asarray(distance_m, dtype=float)
    clip_z = projection[2, 2] * z + projection[2, 3]
    clip_w = projection[3, 2] * z + projection[3, 3]
    return (clip_z / clip_w + 1) / 2


@pytest.mark.parametrize(
    "projection", [perspective(60, 4 / 3), crop_projection(perspective(90, 1), Rect(5, 9, 20, 30), 64, 64)]
)
def test_linearise_inverts_the_projection(projection: np.ndarray) -> None:
    d = np.array([[NEAR_M * 1.01, 0.5, 2.0], [7.25, 40.0, FAR_M * 0.99]])
    np.testing.assert_allclose(dg.linearise(window_depth(d, projection), projection), d, rtol=1e-5)
    assert np.isinf(dg.linearise(np.ones((2, 2), np.float32), projection)).all()


def test_reduce_takes_the_nearest_per_cell_and_zero_for_empty() -> None:
    d = np.full((64, 96), np.inf, np.float32)
    d[:32, :48] = 2.0
    d[5, 7] = 1.2341
    d[40:, 50:] = 70.0  # beyond 65.535 m: clipped to the largest code
    grid = dg.reduce_nearest(d, 2, 2)
    np.testing.assert_array_equal(grid, [[1234, 0], [0, 65535]])
    assert grid.dtype == np.uint16
    fine = dg.reduce_nearest(d, 32, 32)
    assert fine.shape == (32, 32) and (fine[:16, :16] > 0).all() and (fine[:16, 16:] == 0).all()
    tiny = dg.reduce_nearest(np.full((3, 5), 1.5, np.float32), 32, 32)  # fewer pixels than cells
    assert tiny.shape == (32, 32) and (tiny == 1500).all()


def test_reducing_window_depth_first_gives_the_same_grid() -> None:
    projection = perspective(70, 1.2)
    rng = np.random.default_rng(5)
    distance = rng.uniform(0.3, 9.0, (90, 130))
    depth = window_depth(distance, projection).astype(np.float32)
    depth[:40, :60] = 1.0  # no surface
    expected = dg.reduce_nearest(dg.linearise(depth, projection), 32, 32)
    np.testing.assert_array_equal(dg.grid_from_depth(depth, projection, 32, 32), expected)
    assert (expected[:14, :14] == 0).all() and (expected > 0).mean() > 0.7


@pytest.mark.parametrize("shape", [(90, 130), (336, 373), (3, 5), (31, 64)])
def test_the_integer_read_gives_the_float_references_grid(shape: tuple[int, int]) -> None:
    """The render thread's path (32-bit normalised depth, the rows reduced block by block) against the float
    reference, on the same depths; boxes smaller than the grid too (a cell narrower than a pixel)."""
    projection = perspective(70, 1.2)
    rng = np.random.default_rng(11)
    depth = window_depth(rng.uniform(0.3, 9.0, shape), projection).astype(np.float32)
    depth[: shape[0] // 3, : shape[1] // 2] = 1.0  # no surface
    as_u32 = np.rint(depth.astype(np.float64) * dg.U32_ONE).astype(np.uint32)
    expected = dg.grid_from_depth(depth, projection, 32, 32)
    np.testing.assert_array_equal(dg.grid_from_depth_u32(as_u32, projection, 32, 32), expected)
    np.testing.assert_array_equal(dg._cell_min_by_rows(as_u32, 32, 24), dg._cell_min(as_u32, 32, 24))


def test_wire_form_round_trips_and_is_checked() -> None:
    grid = np.arange(32 * 32, dtype=np.uint16).reshape(32, 32) * 7
    text = dg.encode(grid)
    raw = zlib.decompress(base64.b64decode(text))
    assert raw == grid.astype("<u2").tobytes()
    np.testing.assert_array_equal(dg.decode(text, 32, 32), grid)
    with pytest.raises(ValueError, match="32x16 depth grid"):
        dg.decode(text, 32, 16)
    grids = dg.DepthGrids(32, 32, (grid, grid))
    obj = grids.to_json()
    assert obj["format"] == "zlib-u16le-mm" and obj["rows"] == 32 and obj["cols"] == 32
    assert obj["near_m"] == NEAR_M and len(obj["eyes"]) == 2


def test_a_readback_reduces_each_eye_drawn_and_none_elsewhere() -> None:
    """server/render/depth_grid.py ``DepthReadback``: what the render thread reads back, reduced on another
    thread, is each drawn eye's integer-read grid; an eye not drawn has no surface."""
    projection = perspective(70, 1.2)
    rng = np.random.default_rng(3)
    depth = window_depth(rng.uniform(0.3, 9.0, (60, 44)), projection)
    as_u32 = np.rint(depth * dg.U32_ONE).astype(np.uint32)
    readback = dg.DepthReadback(2, ((1, projection, as_u32),))
    grids = readback.grids(16, 8)
    assert (grids.rows, grids.cols, len(grids.grids)) == (16, 8, 2)
    np.testing.assert_array_equal(grids.grids[1], dg.grid_from_depth_u32(as_u32, projection, 16, 8))
    assert not grids.grids[0].any() and grids.grids[1].all()
