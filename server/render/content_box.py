"""The content-sized viewport (wire format: docs/protocol.md ``frame.viewport``): which part of each eye
the content covers at the predicted pose, grown by the prediction's expected error, and where each such box goes in
the fixed-size video frame.

Pure maths, no GL. Pixel coordinates are integers with the origin at the TOP-LEFT, x right, y down, in "eye
pixels" (the eye's full requested resolution) unless named ``video``. Poses are Unity-frame head poses, quaternion
scalar last (x, y, z, w); the content's outline is asset-local (Unity, m) and placed at ``anchor_m`` as the renderer
places them (server/render/camera.py).

The content's outline is a set of points whose convex hull holds the content: a mesh's own convex hull's vertices
(:func:`mesh_outline`), else a bounding box's corners. A perspective projection maps a convex hull onto the convex hull
of the projected points, so the rectangle around the projected hull vertices is the rectangle around the whole
projected mesh, exactly; a bounding box's corners stick out beyond a figure's silhouette (its near corners most), and
the box they gave was larger by a third or more (docs/measurements.md, 2026-12-24, "the outline").

The margin covers the prediction's expected angular error at the frame's look-ahead, where that error can uncover
content: at the eye's edges. Inside the eye the frame holds all of the content (the rectangle around the hull), and
the client's reprojection to the display pose carries it along with its box, so an error there uncovers nothing and
the content's extent is grown by :data:`MARGIN_FLOOR_PX` alone (rasterisation, rounding, a level of detail's
deviation). Where the content reaches past the eye's edge, what a turn brings into view is content the eye had cut,
so the box goes on past that edge by the error turned there (:func:`widened_px`). Grown on every edge, as until
2026-12-24, the margin took a quarter of the demo's boxes' area and more in turns (docs/measurements.md,
2026-12-24, "the margin inside the eye"). The error: the measured registration error p95 of the session (angle, plus
the position error seen from the content's distance) once known, before that an a-priori error that grows linearly
with the look-ahead (:data:`PRIOR_ERROR_DEG_PER_S`); the session adds the head's turn over a frame period to it
(server/session/viewport.py), which follows a sudden turn at once, where a p95 over the last frames lags.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from predictor.pose import Pose
from server.asset.types import MeshFrame, bounds
from server.protocol.viewport import ViewportBox, overscan_px
from server.render.camera import mirror_position, view_matrix_gl
from server.render.view import NEAR_M, EyeView

#: the a-priori angular prediction error growth, deg per second of look-ahead: about the p95 of the default
#: predictor's error on the HoloLens and Quest Pro traces (docs/predictors.md), so a 60 ms look-ahead gets 3 deg
PRIOR_ERROR_DEG_PER_S = 50.0
#: pixels always added around the projected outline (rasterisation, the box's integer rounding, and a mesh level
#: of detail's deviation, which server/render/mesh_lod.py keeps within a pixel)
MARGIN_FLOOR_PX = 4
#: the widest direction a widened box edge may take from the eye's axis (rad): tangents beyond stay finite
MAX_EDGE_ANGLE_RAD = math.radians(85.0)
#: a mesh with at most this many vertices is its own outline (no hull to compute)
OUTLINE_ALL_VERTICES = 64
#: boxes go one above the other in the video frame only when that draws them this much denser than side by side
STACK_GAIN = 1.02
#: segments from the points in front of the near plane to those behind it, past which a straddling outline is cut
#: by its bounding box's corners instead (:func:`project_box`: each segment is a crossing to project)
MAX_CUT_PAIRS = 16384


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


def widened_px(px: float, size_px: int, scale: float, offset: float, error_deg: float, outward: int) -> float:
    """An eye-pixel coordinate ``px`` along one axis of ``size_px`` pixels moved outward (``outward`` +1: towards
    larger pixel coordinates, -1: smaller) by the angle ``error_deg`` about the eye: the pixel is taken to the
    tangent of its direction (``scale`` and ``offset``: the projection's focal term and off-axis term for that
    axis, NDC = scale * tangent - offset, with the pixel axis along NDC), the direction turned by the error, and
    back. A turn moves a point at the eye's edge further in pixels than one at its centre (by the squared secant:
    1.8x at a HoloLens 2 class eye's side), so a margin of ``f * tan(error)`` pixels everywhere, as before, fell
    short at the edges, where the figure enters the view in a turn (docs/measurements.md, 2026-12-24)."""
    ndc = 2.0 * px / size_px - 1.0
    angle = math.atan((ndc + offset) / scale) + math.copysign(math.radians(max(0.0, error_deg)), outward * scale)
    angle = max(-MAX_EDGE_ANGLE_RAD, min(MAX_EDGE_ANGLE_RAD, angle))
    return (math.tan(angle) * scale - offset + 1.0) * size_px / 2.0


def project_box(
    corners_world_gl: np.ndarray, pose: Pose, eye: EyeView, eye_width: int, eye_height: int
) -> tuple[float, float, float, float] | None:
    """The pixel extent (x0, y0, x1, y1, not clipped) of the convex hull of ``corners_world_gl`` ((N, 3), OpenGL
    world, m) seen by ``eye`` of the head ``pose``, its part in front of the near plane; None when every point is
    behind the near plane.

    When only some are (the content beside or around the viewer), the hull is cut at the near plane: its part in
    front is the hull of the points in front and of the near-plane crossings of the segments from each of them to
    each point behind (every such segment lies in the hull). With more than :data:`MAX_CUT_PAIRS` such segments the
    points' bounding box's 8 corners are cut instead (a hull that holds the points' own). A figure beside a head
    turned away had been given the whole eye here, and the stream spent its frame on nothing."""
    points = np.asarray(corners_world_gl, dtype=float)
    view = view_matrix_gl(pose, eye.eye_offset_m)
    cam = np.empty((len(points), 4))  # homogeneous camera-space points
    cam[:, :3] = points @ view[:3, :3].T + view[:3, 3]
    cam[:, 3] = 1.0
    in_front = -cam[:, 2] > NEAR_M
    if not in_front.any():
        return None
    if not in_front.all():
        if in_front.sum() * (~in_front).sum() > MAX_CUT_PAIRS:
            lo, hi = bounds(np.asarray(corners_world_gl, dtype=float))
            return project_box(box_corners_m(lo, hi), pose, eye, eye_width, eye_height)
        cam = _cut_at_near_plane(cam[in_front], cam[~in_front])
    clip = cam @ eye.projection.T
    ndc = clip[:, :2] / clip[:, 3:4]
    px = (ndc[:, 0] + 1.0) * eye_width / 2.0
    py = (1.0 - ndc[:, 1]) * eye_height / 2.0
    return float(px.min()), float(py.min()), float(px.max()), float(py.max())


def _cut_at_near_plane(front: np.ndarray, behind: np.ndarray) -> np.ndarray:
    """Camera-space points (homogeneous, OpenGL: -z ahead) ``front`` with the near-plane crossings of the segments
    from each of them to each of ``behind``."""
    d_front, d_behind = -front[:, 2], -behind[:, 2]  # distance ahead of the eye (m)
    t = (d_front[:, None] - NEAR_M) / (d_front[:, None] - d_behind[None, :])  # (F, B), in [0, 1)
    crossings = front[:, None, :] + t[..., None] * (behind[None, :, :] - front[:, None, :])
    crossings[..., 2] = -NEAR_M  # on the plane exactly (rounding would put some a hair behind it)
    return np.concatenate([front, crossings.reshape(-1, 4)])


def content_box(
    outline_m: np.ndarray,
    anchor_m: np.ndarray,
    pose: Pose,
    eye: EyeView,
    eye_width: int,
    eye_height: int,
    grow_px: int,
    margin_deg: float = 0.0,
) -> Rect | None:
    """The part of the eye (eye pixels) that the content's asset-local outline ``outline_m`` ((N, 3) points whose
    convex hull holds the content; Unity, m), placed at ``anchor_m``, covers at ``pose``, grown by ``grow_px`` on
    every side and clipped to the eye grown by ``margin_deg`` turned at each of its edges and by ``grow_px`` (at most
    :data:`~server.protocol.viewport.MAX_OVERSCAN` of it): content just past the eye's edge is rendered too, since the
    display pose's reprojection brings that strip into view when the head turns (clipped to the eye itself, that strip
    showed as a hole along the edge in the frames where the figure entered the view); None when the content is
    behind the viewer or farther than the margin outside the eye. Inside the eye the margin adds nothing (the module
    docstring)."""
    world = mirror_position(np.asarray(outline_m, dtype=float) + np.asarray(anchor_m, dtype=float))  # model_matrix_gl
    extent = project_box(world, pose, eye, eye_width, eye_height)
    if extent is None:
        return None
    p = eye.projection
    # x: NDC = P00 tan - P02 with pixels along NDC; y: pixels run down, so along -NDC (scale -P11, offset -P12)
    sx, ox, sy, oy = float(p[0, 0]), float(p[0, 2]), -float(p[1, 1]), -float(p[1, 2])

    def wx(px: float, out: int) -> float:
        return widened_px(px, eye_width, sx, ox, margin_deg, out)

    def wy(px: float, out: int) -> float:
        return widened_px(px, eye_height, sy, oy, margin_deg, out)

    x0, y0, x1, y1 = extent
    # the eye's own edges widened by the margin (and by grow_px), at most the protocol's overscan past them; the
    # content's own extent by grow_px alone: inside the eye the frame holds all of the content, which
    # reprojection carries along with the box
    lo_x = max(-overscan_px(eye_width), math.floor(wx(0.0, -1)) - grow_px)
    hi_x = min(eye_width + overscan_px(eye_width), math.ceil(wx(float(eye_width), 1)) + grow_px)
    lo_y = max(-overscan_px(eye_height), math.floor(wy(0.0, -1)) - grow_px)
    hi_y = min(eye_height + overscan_px(eye_height), math.ceil(wy(float(eye_height), 1)) + grow_px)
    x0, y0 = max(lo_x, math.floor(x0) - grow_px), max(lo_y, math.floor(y0) - grow_px)
    x1, y1 = min(hi_x, math.ceil(x1) + grow_px), min(hi_y, math.ceil(y1) + grow_px)
    if x1 <= x0 or y1 <= y0:
        return None
    return Rect(x0, y0, x1 - x0, y1 - y0)


def fit_density(sizes: list[tuple[int, int]], video_size: tuple[int, int], reserved_top_px: int) -> tuple[float, bool]:
    """The density (video pixels per eye pixel) at which boxes of ``sizes`` (width, height, eye pixels) fill a video
    frame of ``video_size`` below its top ``reserved_top_px`` rows, and whether one above the other (True) or side
    by side (False) gives it: whichever lets them be drawn denser, side by side unless one above the other is
    :data:`STACK_GAIN` denser. A standing figure's two tall boxes go side by side; the same boxes in a frame shaped
    for them while they are cut short at the eye's top or bottom (wide and flat) go one above the other, which in
    that frame had left two thirds of it black until the frame was reshaped (docs/measurements.md, 2026-12-24,
    "arrangement")."""
    vw, vh = video_size
    free_h = vh - reserved_top_px
    if not sizes or free_h < 1:
        return 0.0, False
    side = min(vw / sum(w for w, _ in sizes), free_h / max(h for _, h in sizes))
    if len(sizes) < 2:
        return side, False
    stacked = min(vw / max(w for w, _ in sizes), free_h / sum(h for _, h in sizes))
    return (stacked, True) if stacked > STACK_GAIN * side else (side, False)


def layout(
    boxes: list[tuple[int, Rect]],
    eye_size: tuple[int, int],
    video_size: tuple[int, int],
    density: float,
    reserved_top_px: int,
) -> ViewportPlan:
    """Place the eyes' boxes (``(eye index, box)``, left eye first) in a video frame of ``video_size`` (width,
    height) below its top ``reserved_top_px`` rows (the frame tag's strip, docs/frametag.md) at ``density`` video
    pixels per eye pixel, lowered as far as needed for them to fit: side by side, or one above the other where that
    fits them denser (:func:`fit_density`)."""
    vw, vh = video_size
    free_h = vh - reserved_top_px
    if not boxes or free_h < 1:
        return ViewportPlan(video_size, eye_size, ())
    fit, stacked = fit_density([(b.w, b.h) for _, b in boxes], video_size, reserved_top_px)
    d = min(density, fit)
    placed = []
    x, y = 0, reserved_top_px
    for eye, box in boxes:
        if x >= vw or y >= vh:
            break
        w = max(1, min(vw - x, math.floor(box.w * d + 1e-9)))
        h = max(1, min(vh - y, math.floor(box.h * d + 1e-9)))
        placed.append(PlacedBox(eye, box, Rect(x, y, w, h)))
        if stacked:
            y += h
        else:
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
    outline_m: np.ndarray | None,
    anchor_m: np.ndarray,
    pose: Pose,
    eyes: tuple[EyeView, ...],
    eye_size: tuple[int, int],
) -> ViewportPlan:
    """The boxes of ``eyes`` (each ``eye_size`` pixels) for content with asset-local outline ``outline_m`` (None:
    no geometry, so no box) at ``pose``, placed as :func:`layout` places them."""
    ew, eh = eye_size
    boxes: list[tuple[int, Rect]] = []
    if outline_m is not None:
        for k, eye in enumerate(eyes):
            box = content_box(outline_m, anchor_m, pose, eye, ew, eh, MARGIN_FLOOR_PX, request.margin_deg)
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


def frame_bounds(mesh: MeshFrame, outline_m: np.ndarray | None) -> tuple[np.ndarray, np.ndarray] | None:
    """:func:`mesh_bounds` of ``mesh``, from its outline (:func:`mesh_outline`) when it has one: the outline's points
    are mesh vertices that hold each axis's extremes (a hull's, all of them, or the bounding box's corners), so the
    bounds are the same, from a few hundred points instead of every vertex on the render thread."""
    if outline_m is None or len(mesh.faces) == 0:
        return mesh_bounds(mesh)
    lo, hi = bounds(np.asarray(outline_m, dtype=float))
    return lo, hi


def mesh_outline(mesh: MeshFrame) -> np.ndarray | None:
    """The content outline ((N, 3) float asset-local points, m) of a mesh: the vertices of its vertices' convex
    hull (scipy's Qhull), all of them for a mesh of at most :data:`OUTLINE_ALL_VERTICES`, its bounding box's corners
    where no hull can be made (every vertex in one plane or line); None for a mesh with no triangle."""
    from scipy.spatial import ConvexHull, QhullError

    if len(mesh.faces) == 0 or len(mesh.positions_m) == 0:
        return None
    points = np.asarray(mesh.positions_m, dtype=float)
    if len(points) <= OUTLINE_ALL_VERTICES:
        return points.copy()
    try:
        return points[ConvexHull(points).vertices]
    except (QhullError, ValueError):
        return box_corners_m(*bounds(points))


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


def with_outline(frame: Any) -> Any:
    """A decoded volumetric frame (server/asset/volumetric.py ``VolumetricFrame``) with its mesh's outline filled
    in: what the playback's decoder thread does to each frame it decodes, so that the hull is computed once per
    frame (and kept with it in the server's decoded-frame cache), never on the GL thread."""
    return dataclasses.replace(frame, outline_m=mesh_outline(frame.mesh))
