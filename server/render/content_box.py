"""The content-sized viewport (wire format: docs/protocol.md ``frame.viewport``): which part of each eye
the content covers at the predicted pose, grown by the prediction's expected error, and where each such box goes in
the fixed-size video frame.

Pure maths, no GL. Pixel coordinates are integers with the origin at the TOP-LEFT, x right, y down, in "eye
pixels" (the eye's full requested resolution) unless named ``video``. Poses are Unity-frame head poses, quaternion
scalar last (x, y, z, w); the content's bounds are asset-local (Unity, m) and placed at ``anchor_m`` as the renderer
places them (server/render/camera.py).

The margin (:func:`margin_px`) covers the prediction's expected angular error at the frame's look-ahead: the
measured registration error p95 of the session (angle, plus the position error seen from the content's distance)
once known, before that an a-priori error that grows linearly with the look-ahead (:data:`PRIOR_ERROR_DEG_PER_S`),
converted to pixels through the eye's focal length, plus a floor of :data:`MARGIN_FLOOR_PX` pixels for
rasterisation and rounding. The prior is a p95 over whole recordings, busy stretches included; as a floor under the
session's own p95 it kept every box as wide as the busiest, a third of the margin's pixels or more spent on nothing
in a quiet stretch (docs/measurements.md, 2026-12-24, "the margin"), so once measured the session's own error
decides (the session adds the head's turn over a frame period to it, server/session/viewport.py, which follows a
sudden turn at once, where a p95 over the last frames lags).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from predictor.pose import Pose
from server.asset.types import MeshFrame, bounds
from server.protocol.viewport import ViewportBox, overscan_px
from server.render.camera import model_matrix_gl, view_matrix_gl
from server.render.view import NEAR_M, EyeView

#: the a-priori angular prediction error growth, deg per second of look-ahead: about the p95 of the default
#: predictor's error on the HoloLens and Quest Pro traces (docs/predictors.md), so a 60 ms look-ahead gets 3 deg
PRIOR_ERROR_DEG_PER_S = 50.0
#: pixels always added around the projected bounds (rasterisation, the box's integer rounding)
MARGIN_FLOOR_PX = 4


@dataclass(frozen=True)
class Rect:
    """An integer pixel rectangle: left ``x``, top ``y``, width ``w``, height ``h`` (origin top-left, y down)."""

    x: int
    y: int
    w: int
    h: int

    def __post_init__(self) -> None:
        if self.w < 1 or self.h < 1:
            raise ValueError(f"a pixel rectangle needs w, h >= 1, got {self.w}x{self.h}")

    def as_list(self) -> list[int]:
        return [self.x, self.y, self.w, self.h]

    def as_tuple(self) -> tuple[int, int, int, int]:
        return (self.x, self.y, self.w, self.h)

    def inside(self, width: int, height: int) -> bool:
        """Whether the rectangle lies within a ``width`` x ``height`` image."""
        return self.x >= 0 and self.y >= 0 and self.x + self.w <= width and self.y + self.h <= height


@dataclass(frozen=True)
class PlacedBox:
    """One eye's rendered box: ``box`` in eye pixels, drawn into ``video`` (video-frame pixels)."""

    eye: int
    box: Rect
    video: Rect

    def to_json(self) -> dict[str, object]:
        return {"eye": self.eye, "box": self.box.as_list(), "video": self.video.as_list()}


@dataclass(frozen=True)
class ViewportPlan:
    """A frame rendered with content viewports: the video frame's size (pixels) and the boxes drawn into it (none:
    nothing of the content is in view, an empty frame)."""

    video_size: tuple[int, int]
    eye_size: tuple[int, int]
    boxes: tuple[PlacedBox, ...]

    @property
    def density(self) -> float:
        """The smallest of the boxes' densities (video pixels per eye pixel); 0.0 with no box."""
        if not self.boxes:
            return 0.0
        return min(min(b.video.w / b.box.w, b.video.h / b.box.h) for b in self.boxes)

    def to_json(self) -> list[dict[str, object]]:
        return [b.to_json() for b in self.boxes]

    def message(self) -> tuple[ViewportBox, ...]:
        """The boxes as ``frame.viewport`` carries them."""
        return tuple(ViewportBox(b.eye, b.box.as_tuple(), b.video.as_tuple()) for b in self.boxes)


@dataclass(frozen=True)
class ViewportRequest:
    """What the session asks of a frame with content viewports: the video frame's ``video_size`` (width, height),
    the ``density`` wanted (video pixels per eye pixel, the quality controller's), the angular ``margin_deg`` to grow
    the boxes by (:func:`expected_error_deg`) and the top rows kept for the frame tag (``reserved_top_px``)."""

    video_size: tuple[int, int]
    density: float
    margin_deg: float
    reserved_top_px: int
    #: the video pixels the boxes may take together (the quality controller's budget); None: no limit but the frame
    pixel_budget: float | None = None


def box_corners_m(lo_m: np.ndarray, hi_m: np.ndarray) -> np.ndarray:
    """(8, 3) corners of the axis-aligned box ``lo_m``..``hi_m`` (m)."""
    lo, hi = np.asarray(lo_m, dtype=float), np.asarray(hi_m, dtype=float)
    return np.array([[(hi if i & 1 else lo)[0], (hi if i & 2 else lo)[1], (hi if i & 4 else lo)[2]] for i in range(8)])


def focal_px(eye: EyeView, eye_width: int, eye_height: int) -> tuple[float, float]:
    """The eye's focal lengths in pixels (horizontal, vertical) at its full resolution."""
    return abs(float(eye.projection[0, 0])) * eye_width / 2.0, abs(float(eye.projection[1, 1])) * eye_height / 2.0


def expected_error_deg(
    lookahead_ms: float,
    registration_p95_deg: float | None = None,
    position_p95_m: float | None = None,
    content_distance_m: float = 2.0,
) -> float:
    """The prediction's expected angular error (deg) at ``lookahead_ms``: the session's measured registration p95
    (the position error p95 seen from ``content_distance_m`` added) when known, else the a-priori
    :data:`PRIOR_ERROR_DEG_PER_S` times the look-ahead."""
    error_deg = PRIOR_ERROR_DEG_PER_S * max(0.0, lookahead_ms) / 1000.0
    if registration_p95_deg is not None:
        error_deg = registration_p95_deg
        if position_p95_m is not None:
            error_deg += math.degrees(position_p95_m / max(content_distance_m, 0.25))
    return min(error_deg, 60.0)


def margin_px(f_px: float, error_deg: float) -> int:
    """Pixels to grow the projected bounds by for a focal length ``f_px`` (pixels) and an angular error
    ``error_deg``: the error through the focal length, plus the floor."""
    return MARGIN_FLOOR_PX + math.ceil(f_px * math.tan(math.radians(max(0.0, min(error_deg, 60.0)))))


def project_box(
    corners_world_gl: np.ndarray, pose: Pose, eye: EyeView, eye_width: int, eye_height: int
) -> tuple[float, float, float, float] | None:
    """The pixel extent (x0, y0, x1, y1, not clipped) of ``corners_world_gl`` ((N, 3), OpenGL world, m) seen by
    ``eye`` of the head ``pose``; None when every corner is behind the near plane. When only some are, the content
    surrounds or straddles the viewer: the whole eye (conservative)."""
    homo = np.c_[corners_world_gl, np.ones(len(corners_world_gl))]
    cam = homo @ view_matrix_gl(pose, eye.eye_offset_m).T
    in_front = -cam[:, 2] > NEAR_M
    if not in_front.any():
        return None
    if not in_front.all():
        return (0.0, 0.0, float(eye_width), float(eye_height))
    clip = cam @ eye.projection.T
    ndc = clip[:, :2] / clip[:, 3:4]
    px = (ndc[:, 0] + 1.0) * eye_width / 2.0
    py = (1.0 - ndc[:, 1]) * eye_height / 2.0
    return float(px.min()), float(py.min()), float(px.max()), float(py.max())


def content_box(
    bounds_m: tuple[np.ndarray, np.ndarray],
    anchor_m: np.ndarray,
    pose: Pose,
    eye: EyeView,
    eye_width: int,
    eye_height: int,
    grow_px: int,
) -> Rect | None:
    """The part of the eye (eye pixels) that the content's asset-local bounds ``bounds_m`` (lo, hi; Unity, m),
    placed at ``anchor_m``, cover at ``pose``, grown by ``grow_px`` on every side and clipped to the eye grown by
    the same margin (at most :data:`~server.protocol.viewport.MAX_OVERSCAN` of it): content just past the eye's edge
    is rendered too, since the display pose's reprojection brings that strip into view when the head turns (clipped
    to the eye itself, that strip showed as a hole along the edge in the frames where the figure entered the view);
    None when the content is behind the viewer or farther than the margin outside the eye."""
    local = box_corners_m(*bounds_m)
    world = np.c_[local, np.ones(8)] @ model_matrix_gl(anchor_m).T
    extent = project_box(world[:, :3], pose, eye, eye_width, eye_height)
    if extent is None:
        return None
    ox, oy = min(grow_px, overscan_px(eye_width)), min(grow_px, overscan_px(eye_height))
    x0, y0, x1, y1 = extent
    x0, y0 = max(-ox, math.floor(x0) - grow_px), max(-oy, math.floor(y0) - grow_px)
    x1, y1 = min(eye_width + ox, math.ceil(x1) + grow_px), min(eye_height + oy, math.ceil(y1) + grow_px)
    if x1 <= x0 or y1 <= y0:
        return None
    return Rect(x0, y0, x1 - x0, y1 - y0)


def layout(
    boxes: list[tuple[int, Rect]],
    eye_size: tuple[int, int],
    video_size: tuple[int, int],
    density: float,
    reserved_top_px: int,
) -> ViewportPlan:
    """Place the eyes' boxes (``(eye index, box)``, left eye first) side by side in a video frame of ``video_size``
    (width, height) below its top ``reserved_top_px`` rows (the frame tag's strip, docs/frametag.md) at ``density``
    video pixels per eye pixel, lowered as far as needed for them to fit."""
    vw, vh = video_size
    free_h = vh - reserved_top_px
    if not boxes or free_h < 1:
        return ViewportPlan(video_size, eye_size, ())
    total_w = sum(b.w for _, b in boxes)
    d = min(density, vw / total_w, free_h / max(b.h for _, b in boxes))
    placed = []
    x = 0
    for eye, box in boxes:
        if x >= vw:
            break
        w = max(1, min(vw - x, math.floor(box.w * d + 1e-9)))
        h = max(1, min(free_h, math.floor(box.h * d + 1e-9)))
        placed.append(PlacedBox(eye, box, Rect(x, reserved_top_px, w, h)))
        x += w
    return ViewportPlan(video_size, eye_size, tuple(placed))


def crop_projection(projection: np.ndarray, box: Rect, eye_width: int, eye_height: int) -> np.ndarray:
    """The off-axis projection whose clip volume is the sub-frustum of ``projection`` that covers ``box`` of the
    eye (eye pixels, top-left origin): its NDC x, y span [-1, 1] over the box. Depth rows unchanged."""
    nx0, nx1 = 2.0 * box.x / eye_width - 1.0, 2.0 * (box.x + box.w) / eye_width - 1.0
    ny1, ny0 = 1.0 - 2.0 * box.y / eye_height, 1.0 - 2.0 * (box.y + box.h) / eye_height  # NDC y up
    t = np.eye(4)
    t[0, 0], t[0, 3] = 2.0 / (nx1 - nx0), -(nx1 + nx0) / (nx1 - nx0)
    t[1, 1], t[1, 3] = 2.0 / (ny1 - ny0), -(ny1 + ny0) / (ny1 - ny0)
    return t @ np.asarray(projection, dtype=float)


def plan(
    request: ViewportRequest,
    bounds_m: tuple[np.ndarray, np.ndarray] | None,
    anchor_m: np.ndarray,
    pose: Pose,
    eyes: tuple[EyeView, ...],
    eye_size: tuple[int, int],
) -> ViewportPlan:
    """The boxes of ``eyes`` (each ``eye_size`` pixels) for content with asset-local ``bounds_m`` (None: no
    geometry, so no box) at ``pose``, placed as :func:`layout` places them."""
    ew, eh = eye_size
    boxes: list[tuple[int, Rect]] = []
    if bounds_m is not None:
        for k, eye in enumerate(eyes):
            grow = margin_px(max(focal_px(eye, ew, eh)), request.margin_deg)
            box = content_box(bounds_m, anchor_m, pose, eye, ew, eh, grow)
            if box is not None:
                boxes.append((k, box))
    density = request.density
    if request.pixel_budget is not None and boxes:
        density = min(density, math.sqrt(request.pixel_budget / sum(b.w * b.h for _, b in boxes)))
    return layout(boxes, eye_size, request.video_size, density, request.reserved_top_px)


def mesh_bounds(mesh: MeshFrame) -> tuple[np.ndarray, np.ndarray] | None:
    """Asset-local bounds of a mesh's vertices (m); None for a mesh with no triangle (nothing to draw)."""
    if len(mesh.faces) == 0 or len(mesh.positions_m) == 0:
        return None
    lo, hi = bounds(mesh.positions_m)
    return lo.astype(float), hi.astype(float)


def eye_draws(
    eyes: tuple[EyeView, ...], whole_rects: list[tuple[int, int, int, int]], viewport: ViewportPlan | None
) -> list[tuple[int, EyeView, np.ndarray, tuple[int, int, int, int]]]:
    """What a frame draws: (eye index, eye, projection, (x, y, w, h) in the frame) per eye drawn: every eye into
    ``whole_rects`` without a viewport, else each box off-axis into its video rectangle."""
    if viewport is None:
        return [(k, e, e.projection, r) for k, (e, r) in enumerate(zip(eyes, whole_rects, strict=True))]
    ew, eh = viewport.eye_size
    return [
        (b.eye, eyes[b.eye], crop_projection(eyes[b.eye].projection, b.box, ew, eh), b.video.as_tuple())
        for b in viewport.boxes
    ]
