"""The session's pure frame planner, with fake timings and a real predictor: pose intake in both conventions, the
look-ahead target, the predictor call, shown -> M2P, registration scoring, and what it refuses."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from predictor.registry import make_predictor
from server.protocol import WEBXR, PoseMessage, ProtocolError, Shown
from server.protocol.constants import DEFAULT_HEAD_ORIENTATION_XYZW, DEFAULT_HEAD_POSITION_M
from server.protocol.foveation import FoveationLayout, FoveationSettings
from server.session.clock import ClockOffsetEstimator
from server.session.lookahead import LookaheadEstimator
from server.session.planner import FramePlanner, PoseFate


def planner(name: str = "cv", *, fixed_ms: float | None = 50.0, **kw) -> FramePlanner:
    lookahead = LookaheadEstimator(min_ms=0, max_ms=250, init_ms=50, window=20, fixed_ms=fixed_ms)
    return FramePlanner(make_predictor(name), name, lookahead, ClockOffsetEstimator(), **kw)


def yaw_xyzw(deg: float) -> tuple[float, float, float, float]:
    x, y, z, w = Rotation.from_euler("y", deg, degrees=True).as_quat()  # scipy: scalar last
    return (float(x), float(y), float(z), float(w))


def turning(fp: FramePlanner, n: int = 20, deg_per_s: float = 90.0, step_ms: float = 10.0) -> None:
    """Poses of a head turning about +y and walking along +x at 1 m/s, one every ``step_ms``."""
    for i in range(n):
        t_ms = 1000.0 + i * step_ms
        fp.on_pose(PoseMessage(i, t_ms, (t_ms / 1000.0, 1.6, 0.0), yaw_xyzw(deg_per_s * t_ms / 1000.0)))


def test_before_any_pose_it_renders_the_default_head_with_no_target():
    fp = planner()
    frame = fp.plan(1, tick_server_ms=0.0)
    assert frame.message.pose_seq is None and frame.message.pose_t_ms is None and frame.message.target_t_ms is None
    assert frame.message.position_m == DEFAULT_HEAD_POSITION_M
    assert frame.message.orientation_xyzw == DEFAULT_HEAD_ORIENTATION_XYZW
    assert fp.on_shown(Shown(1, 5000.0)).m2p_ms is None  # no M2P for it, and no registration error
    assert not fp.registration


def test_the_frame_is_the_prediction_at_pose_time_plus_the_lookahead():
    fp = planner("cv", fixed_ms=50.0)
    turning(fp)
    frame = fp.plan(7, tick_server_ms=0.0)
    m = frame.message
    assert m.pose_seq == 19 and m.pose_t_ms == 1190.0 and m.lookahead_ms == 50.0 and m.target_t_ms == 1240.0
    # constant velocity extrapolates both motions exactly: 1.24 m along x, 90 deg/s * 1.24 s of yaw
    assert m.position_m == pytest.approx((1.24, 1.6, 0.0), abs=1e-9)
    assert Rotation.from_quat(m.orientation_xyzw).as_euler("yxz", degrees=True)[0] == pytest.approx(111.6, abs=1e-6)
    assert frame.pose.t_s == pytest.approx(1.24)


def test_shown_gives_the_m2p_and_the_registration_error_once_a_later_pose_arrives():
    scored = []
    fp = planner("baseline", fixed_ms=0.0, on_registration=lambda a, d: scored.append((a, d)))
    turning(fp, n=10)
    fp.plan(3, tick_server_ms=0.0)  # rendered for the pose at 1090 ms, unpredicted
    assert fp.on_shown(Shown(3, 1140.0)).m2p_ms == pytest.approx(50.0)
    assert not scored  # the truth at 1140 ms is not known yet
    turning_more = [
        PoseMessage(10 + i, 1100.0 + 10 * i, ((1100 + 10 * i) / 1000, 1.6, 0.0), yaw_xyzw(90 * (1.1 + 0.01 * i)))
        for i in range(6)
    ]
    for msg in turning_more:
        fp.on_pose(msg)
    ((angle_deg, dist_m),) = scored
    assert angle_deg == pytest.approx(4.5, abs=1e-6) and dist_m == pytest.approx(0.05, abs=1e-9)
    with pytest.raises(ProtocolError) as again:
        fp.on_shown(Shown(3, 1150.0))
    assert again.value.code == "bad_field" and again.value.ref == "frame"


def test_a_frame_dropped_as_late_times_the_next_but_is_not_scored():
    scored = []
    fp = planner("baseline", fixed_ms=None, on_registration=lambda a, d: scored.append((a, d)))
    fp.clock.add(0.0, 0.0, 0.0)  # client clock = server clock
    turning(fp, n=10)
    fp.plan(3, tick_server_ms=1095.0)
    assert fp.on_shown(Shown(3, 1390.0, dropped=True)).m2p_ms == pytest.approx(300.0)
    assert fp.lookahead.tick_to_shown_ms == pytest.approx(295.0)  # the next frames are aimed that much later
    for i in range(10, 60):  # poses up to 1590 ms: the truth at 1390 ms is known, yet nothing is scored
        t_ms = 1000.0 + i * 10.0
        fp.on_pose(PoseMessage(i, t_ms, (t_ms / 1000.0, 1.6, 0.0), yaw_xyzw(90.0 * t_ms / 1000.0)))
    assert not scored and not fp.pending_registration


def test_the_encoders_take_gives_the_server_part_and_the_shown_report_the_rest():
    fp = planner("baseline", fixed_ms=None)
    fp.clock.add(0.0, 0.0, 0.0)  # client clock = server clock
    turning(fp, n=10)
    for n, (tick, sent, shown) in enumerate(((1095.0, 1105.0, 1135.0), (1111.7, 1121.7, 1151.7)), start=3):
        fp.plan(n, tick_server_ms=tick)
        fp.frame_message(n, server_ms=sent)  # the encoder takes it: 10 ms the server's
        fp.frame_message(n, server_ms=sent + 5.0)  # asked again: the first take counts
        fp.on_shown(Shown(n, shown))
    assert fp.lookahead.delivery_ms == pytest.approx(40.0)  # 10 + 30 (shown - sent)
    fp.plan(5, tick_server_ms=1128.3)
    fp.frame_message(5, server_ms=1158.3)  # the render got slower: 30 ms, before any report of it
    fp.plan(6, tick_server_ms=1145.0)
    fp.frame_message(6, server_ms=1175.0)
    assert fp.lookahead.delivery_ms == pytest.approx(60.0)  # the next frame is aimed 20 ms later at once
    assert fp.plan(7, tick_server_ms=1161.7).message.target_t_ms == pytest.approx(1161.7 + 60.0)


def test_stale_poses_and_implausible_m2p_are_refused():
    fp = planner(fixed_ms=None)
    fp.on_pose(PoseMessage(5, 100.0, (0.0, 1.6, 0.0), (0.0, 0.0, 0.0, 1.0)))
    for bad in (PoseMessage(5, 200.0, (0, 0, 0), (0, 0, 0, 1)), PoseMessage(6, 100.0, (0, 0, 0), (0, 0, 0, 1))):
        verdict = fp.on_pose(bad)
        assert verdict.fate is PoseFate.STALE
        assert verdict.error.code == "stale_pose"
    fp.plan(1, 0.0)
    with pytest.raises(ProtocolError) as info:
        fp.on_shown(Shown(1, 100.0 + 6000.0))
    assert info.value.code == "bad_field" and info.value.ref == "t_ms"


def test_webxr_poses_are_mirrored_in_and_out_around_the_client_origin():
    origin = (0.5, 0.0, -1.0)  # WebXR metres
    fp = planner("baseline", fixed_ms=0.0, convention=WEBXR, origin_m=origin)
    q = yaw_xyzw(30.0)
    fp.on_pose(PoseMessage(1, 10.0, (0.1, 1.5, -2.0), q))
    # inside: Unity, origin added (z mirrored: the WebXR -z forward is Unity +z)
    _, _, position, orientation = fp.newest
    assert position == pytest.approx((0.6, 1.5, 3.0))
    assert orientation == pytest.approx((-q[0], -q[1], q[2], q[3]))
    # out again: the client's own coordinates and convention
    m = fp.plan(1, 0.0).message
    assert m.position_m == pytest.approx((0.1, 1.5, -2.0)) and m.orientation_xyzw == pytest.approx(q)


def test_a_failing_predictor_renders_the_newest_pose():
    fp = planner("cv")
    turning(fp, n=3)

    def broken(t_s: float):
        raise RuntimeError("bug")

    fp.predictor.predict = broken  # type: ignore[method-assign]
    m = fp.plan(1, 0.0).message
    assert fp.prediction_failures == 1
    assert m.position_m == pytest.approx((1.02, 1.6, 0.0)) and math.isclose(m.lookahead_ms, 50.0)


def test_dropped_frames_are_forgotten_and_old_ones_roll_off():
    fp = planner()
    for n in range(700):
        fp.plan(n, 0.0)
    assert len(fp.frames) == 600 and 0 not in fp.frames and 699 in fp.frames
    fp.forget(699)
    with pytest.raises(ProtocolError):
        fp.on_shown(Shown(699, 0.0))


def test_switching_predictors_starts_the_new_one_empty():
    fp = planner("cv")
    turning(fp, n=5)
    fp.set_predictor(make_predictor("baseline"), "baseline")
    assert fp.predictor_name == "baseline" and fp.predictor_updates == 0
    np.testing.assert_allclose(fp.plan(1, 0.0).message.position_m, fp.newest[2])  # no update yet: newest pose


def test_each_pose_gets_a_verdict_late_only_when_the_poses_may_come_unordered():
    fp = planner()
    first = PoseMessage(5, 100.0, (0.0, 1.6, 0.0), (0.0, 0.0, 0.0, 1.0))
    verdict = fp.on_pose(first)
    assert verdict.fate is PoseFate.ACCEPTED and verdict.error is None
    older = PoseMessage(4, 90.0, (1.0, 1.6, 0.0), (0.0, 0.0, 0.0, 1.0))
    late = fp.on_pose(older, unordered=True)
    assert late.fate is PoseFate.LATE and late.error.code == "stale_pose" and late.error.ref == "seq"
    stale = fp.on_pose(PoseMessage(6, 100.0, (1.0, 1.6, 0.0), (0.0, 0.0, 0.0, 1.0)))
    assert stale.fate is PoseFate.STALE and stale.error.ref == "t_ms"
    # neither was taken: the newest pose, the history and the predictor are the first pose's
    assert fp.newest[0] == 5 and fp.predictor_updates == 1 and fp.history.newest_ms == 100.0
    assert fp.on_pose(PoseMessage(6, 110.0, (0.0, 1.6, 0.0), (0.0, 0.0, 0.0, 1.0)), unordered=True).fate is (
        PoseFate.ACCEPTED
    )


def test_the_frame_message_is_built_from_the_frames_record():
    layout = FoveationLayout.for_frame(2880, 936, 2, FoveationSettings())
    assert layout is not None
    fp = planner("cv", fixed_ms=50.0, convention=WEBXR, origin_m=(0.5, 0.0, -1.0))
    turning(fp)
    planned = fp.plan(7, tick_server_ms=10.0, foveation=layout)
    fp.rendered(7, content_frame=42)
    sent = fp.frame_message(7, server_ms=12.5)
    assert sent == replace(planned.message, server_ms=12.5, content_frame=42)
    assert sent.foveation == layout and sent.target_t_ms == 1240.0
    assert fp.plan(8, 11.0).message.foveation is None and fp.frame_message(8).content_frame is None
    fp.forget(8)
    assert fp.frame_message(8) is None and fp.frame_message(99) is None
