"""A session's content viewport request (server/session/viewport.py) and the planner's record of what was drawn: the
budget follows the quality controller's scale, the margin the look-ahead and then the measured registration error,
and the boxes and depth grid drawn come back in the frame's message."""

from __future__ import annotations

import numpy as np
import pytest

from predictor.registry import make_predictor
from server.protocol import frametag
from server.protocol.client_messages import PoseMessage
from server.protocol.viewport import DepthGrid, ViewportBox
from server.render.content_box import expected_error_deg
from server.render.view import View
from server.session.clock import ClockOffsetEstimator
from server.session.lookahead import LookaheadEstimator
from server.session.planner import FramePlanner
from server.session.viewport import MIN_REGISTRATIONS, ContentViewport, content_viewport_for

FULL = View.stereo(2 * 1032, 1104)
HEAD_M = np.array([0.0, 1.6, 0.0])


def test_only_when_asked_and_allowed() -> None:
    assert content_viewport_for(True, True, FULL, (776, 414)) == ContentViewport(FULL, (776, 414))
    assert content_viewport_for(True, False, FULL, (776, 414)) is None
    assert content_viewport_for(False, True, FULL, (776, 414)) is None


def test_the_budget_follows_the_scale_and_the_tag_keeps_its_rows() -> None:
    cv = ContentViewport(FULL, (776, 414))
    half, quarter = cv.request(0.5, 50.0, [], HEAD_M), cv.request(0.25, 50.0, [], HEAD_M)
    assert half.pixel_budget == 0.25 * FULL.width * FULL.height
    assert quarter.pixel_budget == half.pixel_budget / 4
    assert half.video_size == (776, 414) and half.density == 1.0
    assert half.reserved_top_px == frametag.block_side_px(414)


def test_the_margin_grows_with_the_lookahead_then_follows_the_measured_error() -> None:
    cv = ContentViewport(FULL, (776, 414))
    assert cv.request(1.0, 20.0, [], HEAD_M).margin_deg < cv.request(1.0, 100.0, [], HEAD_M).margin_deg
    assert cv.request(1.0, 60.0, [], HEAD_M).margin_deg == expected_error_deg(60.0)
    few = [(9.0, 0.0)] * (MIN_REGISTRATIONS - 1)  # too few to trust: the prior alone
    assert cv.request(1.0, 60.0, few, HEAD_M).margin_deg == expected_error_deg(60.0)
    many = [(9.0, 0.0)] * MIN_REGISTRATIONS
    assert cv.request(1.0, 60.0, many, HEAD_M).margin_deg == 9.0
    # a session predicted better than the prior's p95 over whole recordings gets its own, smaller, margin
    good = [(0.4, 0.0)] * MIN_REGISTRATIONS
    margin_deg = cv.request(1.0, 60.0, good, HEAD_M).margin_deg
    assert margin_deg == pytest.approx(0.4) and margin_deg < expected_error_deg(60.0)


def test_the_margin_covers_a_held_frames_turn() -> None:
    """A frame shown again at the next refresh is reprojected a frame period further on: the margin grows by the
    head's turn over that period (and not at all when the head is still)."""
    cv = ContentViewport(FULL, (776, 414))
    still = cv.request(1.0, 60.0, [], HEAD_M, angular_speed_deg_s=0.0, hold_s=1 / 60)
    turning = cv.request(1.0, 60.0, [], HEAD_M, angular_speed_deg_s=120.0, hold_s=1 / 60)
    assert still.margin_deg == expected_error_deg(60.0)
    assert turning.margin_deg == pytest.approx(expected_error_deg(60.0) + 2.0)


def test_the_planner_measures_the_heads_turn_from_the_received_poses() -> None:
    """120 deg/s about the vertical axis, poses at 60 Hz: the speed the planner reads from its last poses."""
    lookahead = LookaheadEstimator(min_ms=0, max_ms=250, init_ms=50, window=20, fixed_ms=50.0)
    fp = FramePlanner(make_predictor("cv"), "cv", lookahead, ClockOffsetEstimator())
    assert fp.angular_speed_deg_s() == 0.0
    for k in range(12):
        t_ms = 1000.0 + k * 1000.0 / 60.0
        half = np.radians(120.0 * (t_ms - 1000.0) / 1000.0) / 2.0
        pose = PoseMessage(k, t_ms, (0.0, 1.6, 0.0), (0.0, float(np.sin(half)), 0.0, float(np.cos(half))))
        fp.on_pose(pose)
    assert fp.angular_speed_deg_s() == pytest.approx(120.0, rel=1e-6)


def test_the_planner_sends_what_was_drawn() -> None:
    lookahead = LookaheadEstimator(min_ms=0, max_ms=250, init_ms=50, window=20, fixed_ms=50.0)
    fp = FramePlanner(make_predictor("cv"), "cv", lookahead, ClockOffsetEstimator())
    fp.plan(1, tick_server_ms=0.0)
    fp.plan(2, tick_server_ms=33.0)
    boxes = (ViewportBox(1, (10, 20, 30, 40), (0, 8, 30, 40)),)
    depth = DepthGrid(32, 32, 0.05, ("eJw=", "eJw="))
    fp.rendered(1, 4, boxes)
    fp.depth_reduced(1, depth)
    fp.rendered(2, 5)
    one, two = fp.frame_message(1), fp.frame_message(2)
    assert one is not None and one.viewport == boxes and one.depth == depth and one.content_frame == 4
    assert two is not None and two.viewport is None and two.depth is None
    assert "viewport" not in two.to_json() and one.to_json()["viewport"][0]["eye"] == 1
    # a depth grid reduced after the render (server/render/worker.py) joins the record; a forgotten frame's is lost
    fp.depth_reduced(2, depth)
    two = fp.frame_message(2)
    assert two is not None and two.depth == depth
    fp.forget(2)
    fp.depth_reduced(2, depth)
    assert fp.frame_message(2) is None


def test_density_is_the_smallest_of_the_boxes() -> None:
    from server.session.viewport import density

    assert density(None) is None and density(()) is None
    boxes = (ViewportBox(0, (0, 0, 100, 50), (0, 8, 50, 25)), ViewportBox(1, (0, 0, 100, 50), (50, 8, 40, 20)))
    assert density(boxes) == 0.4


def _boxes(w: int, h: int) -> tuple[ViewportBox, ...]:
    return (ViewportBox(0, (400, 60, w, h), (0, 0, 1, 1)), ViewportBox(1, (440, 60, w, h), (0, 0, 1, 1)))


def test_the_video_frame_has_the_budgets_pixels_in_the_boxes_shape() -> None:
    from server.session.viewport import shaped_video_size

    boxes = _boxes(600, 800)  # a standing figure's tall boxes, side by side 1200 x 800 eye pixels
    w, h = shaped_video_size((720, 232), boxes)  # a whole-eye frame 3.1:1 at a quarter of 2880 x 936
    assert w % 8 == 0 and h % 8 == 0
    assert 720 * 232 <= w * h <= 1.15 * 720 * 232  # the budget, up to the rounding and the tag's strip
    assert abs(w / (h - frametag.block_side_px(h)) - 1200 / 800) < 0.1  # the boxes' shape
    # never more than one video pixel per eye pixel: a big budget stops at the boxes' own size
    w, h = shaped_video_size((2880, 936), boxes)
    assert w == 1200 and 800 < h <= 800 + 2 * frametag.block_side_px(800) + 8
    assert shaped_video_size((720, 232), None) == (720, 232)  # nothing in view: nothing to shape by


def test_the_frame_is_reshaped_when_the_boxes_shape_moves_and_not_more_often() -> None:
    from server.session.viewport import RESHAPE_MIN_S, RESHAPE_URGENT_S

    viewport = ContentViewport(View.stereo(2880, 936), (720, 232), budget_size=(720, 232))
    tall = viewport.reshaped(_boxes(600, 800), now_s=100.0)
    assert tall is not None and tall.video_size[0] / tall.video_size[1] < 2 and tall.budget_size == (720, 232)
    assert tall.reshaped(_boxes(620, 790), now_s=200.0) is None  # about the same shape: kept (no key frame)
    # cut short at the eye's top (wide and flat): one above the other fills the same frame, no key frame needed
    assert tall.reshaped(_boxes(1000, 400), now_s=200.0) is None
    # slivers at the eye's side fill neither way: reshaped, but not sooner than RESHAPE_URGENT_S after the last
    assert tall.reshaped(_boxes(150, 900), now_s=100.0 + RESHAPE_URGENT_S / 2) is None
    thin = tall.reshaped(_boxes(150, 900), now_s=100.0 + RESHAPE_URGENT_S)
    assert thin is not None and thin.video_size[0] / thin.video_size[1] < 0.6
    # a smaller gain waits the whole RESHAPE_MIN_S
    assert tall.reshaped(_boxes(600, 1200), now_s=100.0 + RESHAPE_URGENT_S) is None
    assert tall.reshaped(_boxes(600, 1200), now_s=100.0 + RESHAPE_MIN_S) is not None


def test_boxes_go_one_above_the_other_where_that_fits_them_denser() -> None:
    """Two wide, flat boxes in a frame shaped for tall ones are stacked (the plan's layout and the frame's shape
    agree), and two tall ones stay side by side; each box keeps one density on both axes up to rounding."""
    from server.render.content_box import Rect, layout
    from server.session.viewport import shaped_video_size

    flat = [(0, Rect(100, 0, 1000, 400)), (1, Rect(60, 0, 1000, 400))]
    plan = layout(flat, (2064, 2208), (784, 704), 1.0, 12)
    (left, right) = plan.boxes
    assert left.video.x == right.video.x == 0 and right.video.y == left.video.y + left.video.h
    assert plan.density > 0.7  # side by side it would have been 784 / 2000
    tall = [(0, Rect(100, 0, 600, 800)), (1, Rect(60, 0, 600, 800))]
    (left, right) = layout(tall, (2064, 2208), (784, 704), 1.0, 12).boxes
    assert left.video.y == right.video.y == 12 and right.video.x == left.video.w
    # a frame shaped for them: side by side, as dense as stacked would be there
    w, h = shaped_video_size((720, 232), _boxes(1000, 200))
    assert w / h > 5


def test_the_margins_p95_is_numpys() -> None:
    """The p95 the margin takes of the recent registration errors, computed directly, is ``np.percentile``'s."""
    from server.session.viewport import p95_columns

    rng = np.random.default_rng(3)
    for n in (10, 11, 37, 90):
        errors = rng.gamma(2.0, 1.0, size=(n, 2))
        np.testing.assert_allclose(p95_columns(errors), np.percentile(errors, 95, axis=0), rtol=1e-12)


@pytest.mark.parametrize(("w", "h"), [(40, 2300), (16, 2300), (2100, 12), (2100, 40)])
def test_a_sliver_at_the_eyes_edge_keeps_the_frame_within_its_budget(w: int, h: int) -> None:
    """Boxes narrow and eye-tall (the figure half out of view at a Quest 3 eye's side) or wide and flat: the tag's
    least width, or the least height, must not make the frame several times its budget (832x1536 for 512x288)."""
    from server.session.viewport import BUDGET_SLACK, shaped_video_size

    fw, fh = shaped_video_size((512, 288), _boxes(w, h))
    assert fw % 8 == 0 and fh % 8 == 0 and fh >= 64
    assert fw * fh <= BUDGET_SLACK * 512 * 288, (fw, fh)
    assert fw >= frametag.N_BLOCKS * frametag.block_side_px(fh)  # the tag still fits its strip
