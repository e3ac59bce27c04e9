"""The frame message's content viewport and depth grid (docs/protocol.md) as a client reads them: checked
against the eyes it asked for and the decoded video frame, so a box it cannot place is refused (ViewportError, one
line) and never drawn wrongly. The web client does the same checks (client_web/js/viewport.js).

Pixels: integers, origin at the top-left, x right, y down. ``box``: the rendered part of the eye, in the eye's
full requested pixels; ``video``: where that box's pixels lie in the decoded video frame. Depth: per eye a
``rows`` x ``cols`` grid over the eye's box (or the whole eye), row 0 at the top, each cell the nearest surface's
distance along the eye's viewing axis in mm (uint16 little-endian, 0 = no surface), zlib-compressed, base64.
"""

from __future__ import annotations

import base64
import binascii
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from server.protocol.viewport import box_fits_eye, overscan_px

#: the depth grid's encoding on the wire
DEPTH_FORMAT = "zlib-u16le-mm"
#: the depth a mesh vertex takes where no cell of the grid has a surface (m)
FAR_M = 10.0
#: the largest grid a client accepts along either axis (cells)
MAX_DEPTH_CELLS = 256

Rect = tuple[int, int, int, int]


class ViewportError(ValueError):
    """A viewport or depth grid that the client cannot use: the frame is dropped and counted."""


@dataclass(frozen=True)
class Placement:
    """Where one eye's rendered box goes: ``box`` (x, y, w, h) in eye pixels and ``video`` (x, y, w, h) the box's
    pixels in the decoded video frame; both top-left origin, y down."""

    box: Rect
    video: Rect


def _rect(raw: Any, what: str, signed: bool = False) -> Rect:
    """``[x, y, w, h]`` whole pixels, w, h >= 1; x, y >= 0 unless ``signed`` (a box may start past its eye's
    edge, by at most the protocol's overscan)."""
    if not isinstance(raw, list | tuple) or len(raw) != 4:
        raise ViewportError(f"{what} {raw!r} is not [x, y, w, h]")
    if not all(isinstance(v, int) and not isinstance(v, bool) for v in raw):
        raise ViewportError(f"{what} {raw!r} is not four whole pixels")
    x, y, w, h = raw
    if signed and (w < 1 or h < 1):
        raise ViewportError(f"{what} {raw!r} must have w, h >= 1")
    if not signed and (x < 0 or y < 0 or w < 1 or h < 1):
        raise ViewportError(f"{what} {raw!r}: x, y must be >= 0 and w, h >= 1")
    return (x, y, w, h)


def parse_viewport(
    raw: Any, eyes: int, eye_size_px: tuple[int, int], video_size_px: tuple[int, int], foveation: Any = None
) -> dict[int, Placement] | None:
    """``frame.viewport`` -> {eye: Placement} (an eye absent: nothing to draw there); None when the frame has no
    viewport (whole eyes). ``eye_size_px``: (width, height) of one eye as asked; ``video_size_px``: the decoded
    frame's (width, height); ``foveation``: the frame's ``frame.foveation`` (content boxes are never packed, so boxes
    with a layout are refused, as the web client refuses them). ViewportError when a box is malformed, outside its
    eye grown by the protocol's overscan (``MAX_OVERSCAN`` of its size past each edge), its video rect outside the
    frame, or the two sizes do not keep one density (up to a pixel of rounding)."""
    if raw is None:
        return None
    if not isinstance(raw, list):
        raise ViewportError(f"viewport {raw!r} is not a list")
    if foveation is not None:
        raise ViewportError("frame.viewport comes with frame.foveation: content boxes are never packed")
    (eye_w, eye_h), (video_w, video_h) = eye_size_px, video_size_px
    out: dict[int, Placement] = {}
    for i, entry in enumerate(raw):
        where = f"viewport[{i}]"
        if not isinstance(entry, dict):
            raise ViewportError(f"{where} {entry!r} is not an object")
        eye = entry.get("eye")
        if not isinstance(eye, int) or isinstance(eye, bool) or eye not in range(eyes):
            raise ViewportError(f"{where}.eye {eye!r} is not an eye of this {eyes}-eye stream")
        if eye in out:
            raise ViewportError(f"{where}: eye {eye} placed twice")
        box, video = _rect(entry.get("box"), f"{where}.box", signed=True), _rect(entry.get("video"), f"{where}.video")
        if not box_fits_eye(box, eye_w, eye_h):
            ox, oy = overscan_px(eye_w), overscan_px(eye_h)
            raise ViewportError(f"{where}.box {list(box)} is outside the {eye_w}x{eye_h} eye (+{ox}/{oy} px overscan)")
        if video[0] + video[2] > video_w or video[1] + video[3] > video_h:
            raise ViewportError(f"{where}.video {list(video)} is outside the {video_w}x{video_h} video frame")
        if abs(video[2] * box[3] - video[3] * box[2]) > max(box[2], box[3]):
            raise ViewportError(f"{where}: video {video[2]}x{video[3]} is not the box {box[2]}x{box[3]} at one density")
        out[eye] = Placement(box, video)
    return out


def parse_depth(raw: Any, eyes: int) -> tuple[np.ndarray, ...] | None:
    """``frame.depth`` -> per eye a (rows, cols) float64 grid in metres (0: no surface); None when absent.
    ViewportError on a grid of the wrong size, another format or bytes that do not decode."""
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise ViewportError(f"depth {raw!r} is not an object")
    if raw.get("format") != DEPTH_FORMAT:
        raise ViewportError(f"depth.format {raw.get('format')!r} is not {DEPTH_FORMAT!r}")
    cols, rows = raw.get("cols"), raw.get("rows")
    for name, n in (("cols", cols), ("rows", rows)):
        if not isinstance(n, int) or isinstance(n, bool) or not 1 <= n <= MAX_DEPTH_CELLS:
            raise ViewportError(f"depth.{name} {n!r} is not a whole number in 1..{MAX_DEPTH_CELLS}")
    grids = raw.get("eyes")
    if not isinstance(grids, list) or len(grids) != eyes:
        raise ViewportError(f"depth.eyes must list one grid for each of the {eyes} eyes")
    out = []
    for i, b64 in enumerate(grids):
        try:
            data = zlib.decompress(base64.b64decode(b64, validate=True), bufsize=2 * rows * cols)
        except (TypeError, ValueError, binascii.Error, zlib.error):
            raise ViewportError(f"depth.eyes[{i}] is not base64 of zlib data") from None
        if len(data) != 2 * rows * cols:
            raise ViewportError(f"depth.eyes[{i}] holds {len(data)} bytes, not {rows}x{cols} uint16")
        out.append(np.frombuffer(data, "<u2").reshape(rows, cols).astype(np.float64) / 1000.0)
    return tuple(out)


def encode_depth(grids_m: list[np.ndarray], near_m: float = 0.05) -> dict[str, Any]:
    """Per-eye (rows, cols) grids in metres (0: no surface) as ``frame.depth`` (what the server sends)."""
    rows, cols = grids_m[0].shape
    eyes = []
    for g in grids_m:
        mm = np.clip(np.rint(np.asarray(g, np.float64) * 1000.0), 0, 65535).astype("<u2")
        eyes.append(base64.b64encode(zlib.compress(mm.tobytes())).decode())
    return {"cols": cols, "rows": rows, "format": DEPTH_FORMAT, "near_m": near_m, "eyes": eyes}


def filled_depth(grid_m: np.ndarray) -> np.ndarray:
    """The grid with each empty cell (0) given the depth of its nearest non-empty cell (squared distance in cells,
    ties to the first in row-major order), or FAR_M everywhere when none has a surface: the mesh stays connected.
    client_web/js/depth_mesh.js ``filledDepth`` is the same."""
    g = np.asarray(grid_m, np.float64)
    full = g > 0
    if full.all():
        return g.copy()
    if not full.any():
        return np.full_like(g, FAR_M)
    rows, cols = np.indices(g.shape)
    fr, fc = rows[full], cols[full]  # row-major order
    er, ec = rows[~full], cols[~full]
    d2 = (er[:, None] - fr[None, :]) ** 2 + (ec[:, None] - fc[None, :]) ** 2
    nearest = np.argmin(d2, axis=1)  # the first minimum: row-major ties
    out = g.copy()
    out[~full] = g[full][nearest]
    return out
