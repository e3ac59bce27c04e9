"""A session's content viewport (docs/protocol.md, "Content viewport and depth"): what the hello asked and
the server allows, and each frame's request to the renderer: the video frame's fixed size, the eye density the
quality controller's budget buys for the boxes, and the margin for the prediction's expected error.

The quality controller keeps choosing a scale as for whole eyes; with a viewport that scale is a pixel budget (the
pixels a whole-eye frame at that scale would render), spent on the boxes instead, up to the eyes' own density (1
video pixel per eye pixel) and capped so that both boxes fit the video frame
(server/render/content_box.py ``plan``). The video frame has the budget's area but the boxes' shape
(:func:`shaped_video_size`): two tall boxes of a standing figure side by side in a frame of the eyes' wide shape
fill its height long before its width, and the budget beside them would go to black pixels."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from server.protocol import frametag
from server.protocol.viewport import ViewportBox
from server.render.camera import CONTENT_ANCHOR_M
from server.render.content_box import STACK_GAIN, ViewportRequest, expected_error_deg, fit_density
from server.render.depth_grid import DEFAULT_COLS, DEFAULT_ROWS
from server.render.view import View

#: where the content's middle is taken to be for the margin's position term (a standing figure's centre), Unity, m
CONTENT_CENTRE_M = CONTENT_ANCHOR_M + np.array([0.0, 0.85, 0.0])
#: registration errors needed before their p95 is used for the margin (else the a-priori error alone)
MIN_REGISTRATIONS = 10
DEPTH_CELLS = (DEFAULT_ROWS, DEFAULT_COLS)
#: the density a reshaped video frame would give the boxes, over what the frame they are in gives them, past which
#: the frame is reshaped... (1.12: a quarter more pixels on the content)
RESHAPE_GAIN = 1.12
#: ...once it has kept its shape this long (s): each new size is a key frame
RESHAPE_MIN_S = 2.0
#: a reshape that would give this much more density waits only RESHAPE_URGENT_S (the figure coming back into view
#: after a turn away changes the boxes' shape at once, and a frame of the old shape held a third of its pixels on
#: it for the two seconds: docs/measurements.md, 2026-12-24, "arrangement")
RESHAPE_URGENT_GAIN = 1.5
RESHAPE_URGENT_S = 0.5
#: the boxes' video frame may exceed its pixel budget by this share (the rounding to 8 and the tag's strip)
BUDGET_SLACK = 1.15


@dataclass(frozen=True)
class ContentViewport:
    """The stream of one session with content viewports: ``view`` is its eyes at the hello's full resolution (the
    boxes' "eye pixels"); ``video_size`` the encoder's frame (width, height): the size a whole-eye frame at the
    quality controller's scale would have (its pixel budget), changed with it as whole eyes are."""

    view: View
    video_size: tuple[int, int]
    budget_size: tuple[int, int] | None = None  # the whole-eye frame whose area is the budget (None: video_size)
    shaped_at_s: float = -math.inf  # when the video frame was last given its shape (monotonic s)

    def reshaped(self, boxes: tuple[ViewportBox, ...] | None, now_s: float) -> ContentViewport | None:
        """This viewport with its video frame reshaped to ``boxes`` (the last frame's), when the reshaped frame
        would draw them :data:`RESHAPE_GAIN` denser and the frame kept its shape :data:`RESHAPE_MIN_S`, or
        :data:`RESHAPE_URGENT_GAIN` denser after :data:`RESHAPE_URGENT_S`; else None (each new size costs the
        encoder a key frame)."""
        waited_s = now_s - self.shaped_at_s
        if not boxes or waited_s < min(RESHAPE_MIN_S, RESHAPE_URGENT_S):
            return None
        size = shaped_video_size(self.budget_size or self.video_size, boxes)
        now_d = _boxes_density(boxes, self.video_size)
        gain = _boxes_density(boxes, size) / now_d if now_d > 0 else math.inf
        if not (gain > RESHAPE_GAIN and waited_s >= RESHAPE_MIN_S or gain > RESHAPE_URGENT_GAIN):
            return None
        return dataclasses.replace(self, video_size=size, shaped_at_s=now_s)

    @property
    def reserved_top_px(self) -> int:
        """The rows above the boxes: the frame tag's strip (docs/frametag.md)."""
        return frametag.block_side_px(self.video_size[1])

    def request(
        self,
        scale: float,
        lookahead_ms: float,
        registration: Iterable[tuple[float, float]],
        head_position_m: np.ndarray,
        angular_speed_deg_s: float = 0.0,
        hold_s: float = 0.0,
    ) -> ViewportRequest:
        """This frame's request: ``scale`` the quality controller's (0, 1], ``lookahead_ms`` the frame's, and the
        session's recent registration errors (angle deg, position m) for the margin.

        The margin also covers the turn of ``hold_s`` at the head's ``angular_speed_deg_s`` (the stream's frame
        period: a frame that comes too late for its refresh is shown again at the next one, reprojected to a pose
        one period further on than the one it was predicted for, which the registration errors, scored at the
        frame's first showing, never see). Without it a figure at the eye's edge under a turn showed a strip of
        holes along the edge in a held frame (docs/measurements.md, "holes at the eye's edge")."""
        recent = np.array(registration, dtype=float).reshape(-1, 2)
        p95_deg = p95_m = None
        if len(recent) >= MIN_REGISTRATIONS:
            p95_deg, p95_m = (float(v) for v in p95_columns(recent))
        distance_m = float(np.linalg.norm(np.asarray(head_position_m, dtype=float) - CONTENT_CENTRE_M))
        margin_deg = expected_error_deg(lookahead_ms, p95_deg, p95_m, distance_m)
        margin_deg += max(0.0, angular_speed_deg_s) * max(0.0, hold_s)
        budget = scale * scale * self.view.width * self.view.height
        return ViewportRequest(self.video_size, 1.0, margin_deg, self.reserved_top_px, pixel_budget=budget)


def p95_columns(values: np.ndarray) -> np.ndarray:
    """Each column's 95th percentile, as ``np.percentile(values, 95, axis=0)`` computes it (linear between the
    two nearest ranks), without its general machinery, which costs several times more on every frame."""
    ranked = np.sort(values, axis=0)
    position = 0.95 * (len(ranked) - 1)
    below = int(position)
    above = min(below + 1, len(ranked) - 1)
    return ranked[below] + (position - below) * (ranked[above] - ranked[below])


def shaped_video_size(budget_size: tuple[int, int], boxes: tuple[ViewportBox, ...] | None) -> tuple[int, int]:
    """The boxes' video frame for a pixel budget of ``budget_size`` (width, height: a whole-eye frame's): its
    area, in the shape of ``boxes`` (the last frame's) side by side under the frame tag's strip, or one above the
    other where that draws them denser (server/render/content_box.py ``fit_density``), at most the boxes' own
    eye-pixel size (1 video pixel per eye pixel), sides rounded up to multiples of 8 (encoders' blocks);
    ``budget_size`` itself with no box (nothing in view: nothing to shape it by).

    The area stays within :data:`BUDGET_SLACK` of the budget. For a sliver of the figure at an eye's edge (boxes
    narrow and as tall as the eye, or wide and flat) the frame's least width (the tag's 32 blocks, which grow with
    its height) or height (64 rows) alone would make it several times the budget (832x1536 for 512x288 budget,
    a frame that every stage then paid for): the boxes' density is lowered until the frame fits."""
    if not boxes:
        return budget_size
    widths, heights = [b.box[2] for b in boxes], [b.box[3] for b in boxes]
    side = _shaped(budget_size, sum(widths), max(heights))
    if len(boxes) < 2:
        return side
    stacked = _shaped(budget_size, max(widths), sum(heights))
    return stacked if _boxes_density(boxes, stacked) > STACK_GAIN * _boxes_density(boxes, side) else side


def _shaped(budget_size: tuple[int, int], need_w: int, need_h: int) -> tuple[int, int]:
    """The frame of the budget's area for ``need_w`` x ``need_h`` eye pixels of boxes (shaped_video_size)."""
    allowed = BUDGET_SLACK * budget_size[0] * budget_size[1]
    d = min(1.0, math.sqrt(budget_size[0] * budget_size[1] / (need_w * need_h)))
    size = _frame_at(need_w, need_h, d)
    if size[0] * size[1] <= allowed:
        return size
    lo, hi = 0.0, d  # the frame's area grows with the density: the largest density whose frame fits
    for _ in range(24):
        mid = (lo + hi) / 2.0
        w, h = _frame_at(need_w, need_h, mid)
        lo, hi = (mid, hi) if w * h <= allowed else (lo, mid)
    return _frame_at(need_w, need_h, lo)


def _boxes_density(boxes: tuple[ViewportBox, ...], video_size: tuple[int, int]) -> float:
    """The density ``boxes`` (their eye-pixel sizes) are drawn at in a video frame of ``video_size``, at most 1."""
    reserved = frametag.block_side_px(video_size[1])
    fit, _ = fit_density([(b.box[2], b.box[3]) for b in boxes], video_size, reserved)
    return min(1.0, fit)


def _frame_at(need_w: int, need_h: int, density: float) -> tuple[int, int]:
    """The frame for ``need_w`` x ``need_h`` eye pixels of boxes at ``density``, under the tag's strip."""
    box_h = math.ceil(need_h * density)
    h = max(64, _up8(box_h + frametag.block_side_px(box_h)))
    w = max(_up8(need_w * density), _up8(frametag.N_BLOCKS * frametag.block_side_px(h)))
    return w, h


def _up8(px: float) -> int:
    return int(math.ceil(px / 8.0 - 1e-9)) * 8


def density(boxes: tuple[ViewportBox, ...] | None) -> float | None:
    """The boxes' density (video pixels per eye pixel, the smaller of the two eyes' and axes'); None without boxes."""
    if not boxes:
        return None
    return min(min(b.video[2] / b.box[2], b.video[3] / b.box[3]) for b in boxes)


def content_viewport_for(
    asked: bool, allowed: bool, full_view: View, video_size: tuple[int, int]
) -> ContentViewport | None:
    """The session's content viewport when its hello asked for one and the server allows it, else None."""
    return ContentViewport(full_view, video_size) if asked and allowed else None
