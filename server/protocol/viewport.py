"""The ``frame`` message's content viewport and depth grid (docs/protocol.md, "Content viewport and depth"):
``viewport``, where each eye's rendered box is in the eye and in the video frame, and ``depth``, the coarse grid of
the rendered depth per eye. Pixel rectangles are ``[x, y, w, h]`` integers, origin at the top-left, y down."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from server.protocol import fields as f
from server.protocol.errors import ProtocolError

DEPTH_FORMAT = "zlib-u16le-mm"
MAX_DEPTH_CELLS = 256  # per side
#: how far a box may reach past each edge of its eye, as a share of the eye's width (left, right) and height (top,
#: bottom): the margin rendered beyond the eye's edge, which reprojection brings into view when the head turns
MAX_OVERSCAN = 0.25
Rect = tuple[int, int, int, int]


def overscan_px(eye_px: int) -> int:
    """The most pixels a box may reach past either edge of an eye ``eye_px`` pixels wide (or high)."""
    return int(MAX_OVERSCAN * eye_px)


def box_fits_eye(box: Rect, eye_width: int, eye_height: int) -> bool:
    """Whether ``box`` (x, y, w, h, eye pixels) lies within the eye grown by :func:`overscan_px` on every side."""
    x, y, w, h = box
    ox, oy = overscan_px(eye_width), overscan_px(eye_height)
    return x >= -ox and y >= -oy and x + w <= eye_width + ox and y + h <= eye_height + oy


def _rect(value: Any, where: str, signed: bool = False) -> Rect:
    """``[x, y, w, h]`` integers, w, h >= 1; x, y >= 0 unless ``signed`` (a box may start past its eye's edge)."""
    if (
        not isinstance(value, list)
        or len(value) != 4
        or not all(isinstance(v, int) and not isinstance(v, bool) for v in value)
    ):
        raise ProtocolError("bad_field", f"{where}: expected [x, y, w, h] integers, got {f.json_kind(value)}", where)
    x, y, w, h = value
    if w < 1 or h < 1 or (not signed and (x < 0 or y < 0)):
        need = "w, h >= 1" if signed else "x, y >= 0 and w, h >= 1"
        raise ProtocolError("bad_field", f"{where}: {value} needs {need}", where)
    return (x, y, w, h)


@dataclass(frozen=True)
class ViewportBox:
    """Eye ``eye``'s rendered ``box`` (eye pixels) and where its pixels are in the decoded frame (``video``)."""

    eye: int
    box: Rect
    video: Rect

    def to_json(self) -> dict[str, Any]:
        return {"eye": self.eye, "box": list(self.box), "video": list(self.video)}

    @classmethod
    def parse(cls, obj: Any, index: int) -> ViewportBox:
        where = f"frame.viewport[{index}]"
        if not isinstance(obj, dict):
            raise ProtocolError("bad_field", f"{where}: expected an object, got {f.json_kind(obj)}", "viewport")
        eye = obj.get("eye")
        if eye not in (0, 1) or isinstance(eye, bool):
            raise ProtocolError("bad_field", f"{where}.eye: expected 0 or 1, got {eye!r}", "viewport")
        box = _rect(obj.get("box"), f"{where}.box", signed=True)
        return cls(eye, box, _rect(obj.get("video"), f"{where}.video"))


def parse_viewport(value: Any) -> tuple[ViewportBox, ...] | None:
    """``frame.viewport``: None when absent or null; at most one box per eye, left eye first."""
    if value is None:
        return None
    if not isinstance(value, list) or len(value) > 2:
        raise ProtocolError("bad_field", "frame.viewport: expected an array of at most two boxes", "viewport")
    boxes = tuple(ViewportBox.parse(v, i) for i, v in enumerate(value))
    if [b.eye for b in boxes] != sorted({b.eye for b in boxes}):
        raise ProtocolError("bad_field", "frame.viewport: one box per eye, left eye first", "viewport")
    return boxes


@dataclass(frozen=True)
class DepthGrid:
    """``frame.depth``: per eye, ``rows`` x ``cols`` cells of the nearest surface (mm, uint16 little-endian, 0: none),
    zlib-compressed and base64-encoded (``eyes``, one string per eye of the stream)."""

    cols: int
    rows: int
    near_m: float
    eyes: tuple[str, ...]
    format: str = DEPTH_FORMAT

    def to_json(self) -> dict[str, Any]:
        return {
            "cols": self.cols,
            "rows": self.rows,
            "format": self.format,
            "near_m": self.near_m,
            "eyes": list(self.eyes),
        }

    @classmethod
    def parse(cls, value: Any) -> DepthGrid | None:
        if value is None:
            return None
        if not isinstance(value, dict):
            raise ProtocolError("bad_field", f"frame.depth: expected an object, got {f.json_kind(value)}", "depth")
        cols = f.required_integer(value, "frame.depth", "cols", minimum=1)
        rows = f.required_integer(value, "frame.depth", "rows", minimum=1)
        if cols > MAX_DEPTH_CELLS or rows > MAX_DEPTH_CELLS:
            raise f.bad("frame.depth", "cols", f"{cols}x{rows} is over {MAX_DEPTH_CELLS} cells a side")
        fmt = f.required_string(value, "frame.depth", "format", max_len=32)
        if fmt != DEPTH_FORMAT:
            raise f.bad("frame.depth", "format", f"{fmt!r} is not {DEPTH_FORMAT!r}")
        near_m = f.required_number(value, "frame.depth", "near_m")
        eyes = value.get("eyes")
        if not isinstance(eyes, list) or len(eyes) > 2 or not all(isinstance(e, str) for e in eyes):
            raise f.bad("frame.depth", "eyes", "expected an array of at most two base64 strings")
        return cls(cols, rows, near_m, tuple(eyes), fmt)
