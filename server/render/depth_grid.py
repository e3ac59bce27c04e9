"""The coarse depth grid sent with a frame (wire format: docs/protocol.md ``frame.depth``): per eye, R x C
cells covering the rendered box uniformly, row 0 at the top, each the NEAREST surface among its pixels as view-space
distance along the eye's axis (-z in OpenGL eye space) in millimetres, uint16 little-endian (0: no surface),
zlib-compressed (RFC 1950) and base64-encoded.

Pure numpy: the renderer reads the depth buffer back on the render thread (server/render/renderer.py
``read_depth``: a :class:`DepthReadback`), as 32-bit normalised integers (GL's own conversion of the 24-bit buffer,
cheaper to read back than floats), and the render worker's depth thread reduces it here (:func:`grid_from_depth_u32`:
a block of rows at a time, then per cell) and encodes it, while the render thread goes on to the next frame
(docs/measurements.md, 2026-12-24, "the depth grid's cost", and "the depth grid off the render thread").
:func:`grid_from_depth` on float depth is the reference it is tested against.
"""

from __future__ import annotations

import base64
import zlib
from dataclasses import dataclass

import numpy as np

from server.protocol.viewport import DEPTH_FORMAT as FORMAT  # noqa: F401 (the format this module writes)
from server.protocol.viewport import DepthGrid
from server.render.view import NEAR_M

DEFAULT_ROWS = 32
DEFAULT_COLS = 32
MAX_MM = 65535


@dataclass(frozen=True)
class DepthGrids:
    """One frame's grids: ``grids`` per eye drawn, each (rows, cols) uint16 mm (0: no surface)."""

    rows: int
    cols: int
    grids: tuple[np.ndarray, ...]
    near_m: float = NEAR_M

    def to_json(self) -> dict[str, object]:
        return self.message().to_json()

    def message(self) -> DepthGrid:
        """The grids as ``frame.depth`` carries them (compressed and encoded now: call it off the event loop)."""
        return DepthGrid(self.cols, self.rows, self.near_m, tuple(encode(g) for g in self.grids))


@dataclass(frozen=True)
class DepthReadback:
    """The last render's depth as read back on the render thread: per eye drawn, ``(eye, projection, depth)`` with
    ``depth`` the window depths of what it drew ((H, W) uint32 normalised, row 0 on top); ``eyes`` in the frame.
    :meth:`grids` reduces it, on any thread (pure numpy: the reduction and encoding, most of a depth frame's cost
    on the render thread, move off it, docs/measurements.md, "the depth grid off the render thread")."""

    eyes: int
    draws: tuple[tuple[int, np.ndarray, np.ndarray], ...]

    def grids(self, rows: int, cols: int) -> DepthGrids:
        """The grid per eye (an eye not drawn has no surface anywhere)."""
        out = [np.zeros((rows, cols), np.uint16) for _ in range(self.eyes)]
        for eye, projection, depth in self.draws:
            out[eye] = grid_from_depth_u32(depth, projection, rows, cols)
        return DepthGrids(rows, cols, tuple(out))


def linearise(depth01: np.ndarray, projection: np.ndarray) -> np.ndarray:
    """View-space distance along the axis (m, float32) of window depths ``depth01`` in [0, 1] drawn with
    ``projection`` (only its depth rows matter); inf where the depth is 1 (cleared: no surface)."""
    p = np.asarray(projection, dtype=float)
    z_ndc = 2.0 * depth01.astype(np.float64) - 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        z_eye = (p[2, 3] - z_ndc * p[3, 3]) / (z_ndc * p[3, 2] - p[2, 2])
    dist = (-z_eye).astype(np.float32)
    dist[depth01 >= 1.0] = np.inf
    return dist


def _cell_min(values: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """(rows, cols) minimum of each cell of ``values`` ((H, W)), cells splitting it uniformly (a cell narrower than a
    pixel takes the pixel it starts in)."""
    h, w = values.shape
    r_idx, c_idx = _cell_starts(h, rows), _cell_starts(w, cols)
    return np.minimum.reduceat(np.minimum.reduceat(values, r_idx, axis=0), c_idx, axis=1)


def _cell_starts(pixels: int, cells: int) -> np.ndarray:
    """The first pixel of each of ``cells`` cells splitting ``pixels`` uniformly."""
    return (np.arange(cells) * pixels) // cells


def _cell_min_by_rows(values: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """:func:`_cell_min`, the rows reduced one cell's block at a time (contiguous, where ``reduceat`` down the rows
    walks the array column by column: about 2-3x slower at a box's size)."""
    h, w = values.shape
    r_idx = _cell_starts(h, rows)
    ends = np.append(r_idx[1:], h)
    by_rows = np.empty((rows, w), dtype=values.dtype)
    for i in range(rows):
        if ends[i] > r_idx[i]:
            np.minimum.reduce(values[r_idx[i] : ends[i]], axis=0, out=by_rows[i])
        else:  # a cell shorter than a pixel takes the row it starts in, as reduceat does
            by_rows[i] = values[r_idx[i]]
    return np.minimum.reduceat(by_rows, _cell_starts(w, cols), axis=1)


#: the largest 32-bit normalised depth: window depth 1 (GL's conversion of a cleared 24-bit depth)
U32_ONE = 0xFFFFFFFF


def _to_mm(distance_m: np.ndarray) -> np.ndarray:
    mm = np.where(np.isfinite(distance_m), np.clip(np.rint(distance_m * 1000.0), 1, MAX_MM), 0)
    return mm.astype(np.uint16)


def reduce_nearest(distance_m: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """(rows, cols) uint16 mm grid of the nearest distance in each cell of ``distance_m`` ((H, W) m, row 0 on top,
    inf: no surface)."""
    return _to_mm(_cell_min(distance_m, rows, cols))


def grid_from_depth(depth01: np.ndarray, projection: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """The (rows, cols) uint16 mm grid of a depth buffer's window depths ``depth01`` ((H, W) in [0, 1], row 0 on top)
    drawn with ``projection``: window depth grows with distance, so the nearest of a cell is its smallest depth,
    and only the cells are linearised (the same grid as ``reduce_nearest(linearise(...))``, a fraction of the cost)."""
    return _to_mm(linearise(_cell_min(depth01, rows, cols), projection))


def grid_from_depth_u32(depth_u32: np.ndarray, projection: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """:func:`grid_from_depth` of window depths read as 32-bit normalised integers ((H, W) uint32, ``U32_ONE``
    being 1, row 0 on top): the integers keep the order of the depths, so the cells' minima are taken on them and
    only the cells become [0, 1] floats."""
    cells = _cell_min_by_rows(np.asarray(depth_u32, dtype=np.uint32), rows, cols)
    depth01 = cells.astype(np.float64) / U32_ONE
    return _to_mm(linearise(depth01, projection))


def encode(grid_mm: np.ndarray) -> str:
    """The wire form of one grid: uint16 little-endian bytes, zlib, base64."""
    return base64.b64encode(zlib.compress(grid_mm.astype("<u2").tobytes())).decode("ascii")


def decode(text: str, rows: int, cols: int) -> np.ndarray:
    """One grid from its wire form; ValueError when it is not ``rows`` x ``cols`` uint16."""
    raw = zlib.decompress(base64.b64decode(text, validate=True))
    if len(raw) != rows * cols * 2:
        raise ValueError(f"a {rows}x{cols} depth grid is {rows * cols * 2} bytes, got {len(raw)}")
    return np.frombuffer(raw, dtype="<u2").reshape(rows, cols).astype(np.uint16)
