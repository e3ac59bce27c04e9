"""Every protocol message in both directions survives to_json -> JSON text -> parse unchanged, the server's
messages are checked by the same readers the fake headset uses, and the two conventions convert both ways."""

from __future__ import annotations

import json

import pytest

from server import protocol as p
from server.protocol.foveation import FoveationLayout, FoveationSettings

CLIENT = [
    p.Hello(),
    p.Hello(
        client="browser",
        convention="webxr",
        width=1280,
        height=480,
        views=(
            p.ViewSpec(
                tuple(tuple(float(r * 4 + c + (r == 3 and c == 2) * 7) for c in range(4)) for r in range(4)), None
            ),
            p.ViewSpec(None, 90.0, (0.032, 0.0, 0.0)),
        ),
        predictor="kalman",
        codec="h264",
        origin_m=(0.0, 1.6, 0.0),
    ),
    p.Hello(width=2880, height=936, foveation=FoveationSettings((0.45, 0.4), 3)),
    p.Offer("v=0\r\no=- 1 1 IN IP4 127.0.0.1\r\n"),
    p.PoseMessage(12, 51234.5, (0.1, 1.6, -0.3), (0.0, 0.0, 0.0, 1.0)),
    p.Shown(812, 51290.1),
    p.Pong(17, 1234.5, 51234.9),
    p.Pong(18, None, 51235.0),
    p.Ping(3, 51234.9),
    p.Ping(4),
    p.SetPredictor("baseline"),
    p.SetLookahead(60.0),
    p.SetLookahead(None),
]

SERVER = [
    p.Welcome(
        session="a1b2c3",
        predictor="kalman",
        predictors=("baseline", "cv", "kalman"),
        fps=30.0,
        codec="vp8",
        width=640,
        height=480,
        lat_ms_fixed=None,
        ice_servers=(p.IceServer(("stun:127.0.0.1:3478",)), p.IceServer(("turn:h:3478",), "u", "c")),
        max_message_bytes=65536,
        max_messages_per_s=1000,
        server_ms=1234.5,
    ),
    p.Welcome(
        session="a1b2c4",
        predictor="kalman",
        predictors=("kalman",),
        fps=72.0,
        codec="h264",
        width=2064,
        height=1104,
        lat_ms_fixed=None,
        ice_servers=(),
        max_message_bytes=65536,
        max_messages_per_s=400,
        server_ms=1.0,
        stream={"full_width": 4128, "full_height": 2208, "scale": 0.5, "fps_asked": 72.0, "adapt": True},
    ),
    p.Answer("v=0\r\n"),
    p.FrameMessage(812, 1230, 51230.1, 58.2, 51288.3, (0.1, 1.6, -0.3), (0.0, 0.0, 0.0, 1.0), 1290.0),
    p.FrameMessage(1, None, None, 50.0, None, (0.0, 1.6, 0.0), (0.0, 0.0, 0.0, 1.0)),
    p.Stats(
        fps=29.9,
        frames_rendered=900,
        frames_sent=899,
        frames_dropped=1,
        frames_dropped_stale=1,
        frames_dropped_late=0,
        m2p_ms={"p50": 41.0, "p95": 55.2, "n": 850},
        lookahead_ms=44.0,
        lat_ms_fixed=None,
        tick_to_shown_ms={"p50": None, "p95": None, "n": 0},
        predictor="kalman",
        clock_offset_ms=50000.1,
        rtt_ms=0.4,
        pose_age_ms={"p50": 7.0},
        render_ms={"p50": 9.1},
        encode_ms={"p50": 4.0},
        bitrate_kbps=2000.0,
        registration_error={
            "angle_deg": {"mean": 0.3, "p95": 0.9},
            "position_m": {"mean": 0.001, "p95": 0.002},
            "n": 90,
        },
        server_ms=5000.0,
    ),
    p.ServerPing(17, 1234.5),
    p.ServerPong(3, 1235.0, 51234.9),
    p.ServerPong(4, 1236.0),
    p.ErrorMessage("bad_field", "pose.t_ms: missing", "t_ms"),
    p.ErrorMessage("not_json", "binary WebSocket frame"),
    p.FrameMessage(
        2,
        None,
        None,
        50.0,
        None,
        (0.0, 1.6, 0.0),
        (0.0, 0.0, 0.0, 1.0),
        foveation=FoveationLayout.for_frame(2880, 936, 2, FoveationSettings()),
    ),
    p.FrameMessage(3, 7, 1000.0, 50.0, 1050.0, (0.0, 1.6, 0.0), (0.0, 0.0, 0.0, 1.0), 10.0, content_frame=17),
]


@pytest.mark.parametrize("message", CLIENT, ids=lambda m: m.TYPE)
def test_client_messages_round_trip(message):
    assert p.parse_client_message(json.dumps(message.to_json())) == message


@pytest.mark.parametrize("message", SERVER, ids=lambda m: m.TYPE)
def test_server_messages_round_trip(message):
    assert p.parse_server_message(json.dumps(message.to_json())) == message


def test_a_newer_servers_extra_stats_fields_are_kept():
    obj = SERVER[5].to_json() | {"future_field": {"scale": 0.5}}
    stats = p.parse_server_message(json.dumps(obj))
    assert isinstance(stats, p.Stats) and stats.extra == {"future_field": {"scale": 0.5}} and stats.to_json() == obj


def test_stats_quality_is_a_typed_field():
    obj = SERVER[5].to_json() | {"quality": {"scale": 0.5, "reason": "start"}}
    stats = p.parse_server_message(json.dumps(obj))
    assert isinstance(stats, p.Stats) and stats.quality == {"scale": 0.5, "reason": "start"} and not stats.extra
    assert stats.to_json() == obj


def test_stats_poses_is_a_typed_field():
    poses = {"websocket": 2, "datachannel": 300, "late": 1, "channel_open": True}
    obj = SERVER[5].to_json() | {"poses": poses}
    stats = p.parse_server_message(json.dumps(obj))
    assert isinstance(stats, p.Stats) and stats.poses == poses and not stats.extra
    assert stats.to_json() == obj
    assert "poses" not in SERVER[5].to_json()  # None from a server that does not say: left out
    with pytest.raises(p.ProtocolError, match="poses"):
        p.parse_server_message(json.dumps(obj | {"poses": [1, 2]}))


def test_stats_rtc_degraded_lists_the_protections_switched_off():
    obj = SERVER[5].to_json() | {"rtc_degraded": ["keyframe-throttle", "retransmit-limit"]}
    stats = p.parse_server_message(json.dumps(obj))
    assert isinstance(stats, p.Stats) and stats.rtc_degraded == ("keyframe-throttle", "retransmit-limit")
    assert stats.to_json() == obj and not stats.extra
    assert "rtc_degraded" not in SERVER[5].to_json()  # none switched off: left out
    with pytest.raises(p.ProtocolError, match="rtc_degraded"):
        p.parse_server_message(json.dumps(obj | {"rtc_degraded": "all"}))


def test_hello_stream_settings_round_trip_and_bounds():
    hello = p.Hello(
        width=4128, height=2208, fps=72.0, scale=0.5, bitrate_min_kbps=500, bitrate_max_kbps=30000, adapt=False
    )
    assert p.parse_client_message(json.dumps(hello.to_json())) == hello
    rate_last = p.Hello(prefer="resolution")
    assert rate_last.to_json()["prefer"] == "resolution" and "prefer" not in hello.to_json()
    assert p.parse_client_message(json.dumps(rate_last.to_json())) == rate_last
    base = {"type": "hello", "version": 1}
    for bad in (
        {"fps": 0},
        {"fps": 500},
        {"scale": 0},
        {"scale": 1.5},
        {"adapt": "yes"},
        {"prefer": "speed"},
        {"prefer": 1},
        {"bitrate_min_kbps": 9000, "bitrate_max_kbps": 1000},
    ):
        with pytest.raises(p.ProtocolError) as err:
            p.parse_client_message(json.dumps(base | bad))
        assert err.value.code == "bad_field"


@pytest.mark.parametrize(
    "obj,ref",
    [
        ({"type": "frame", "frame": 1, "lookahead_ms": 5, "position": [0, 0], "orientation": [0, 0, 0, 1]}, "position"),
        (
            {"type": "frame", "frame": 1, "lookahead_ms": 5, "position": [0, 0, 0], "orientation": [0, 0, 0, 0]},
            "orientation",
        ),
        ({"type": "welcome", "session": "s"}, "predictors"),
        ({"type": "answer", "sdp": "hello"}, "sdp"),
        ({"type": "surprise"}, "type"),
    ],
)
def test_bad_server_messages_are_refused_with_the_field(obj, ref):
    with pytest.raises(p.ProtocolError) as info:
        p.parse_server_message(json.dumps(obj))
    assert info.value.ref == ref


def test_protocol_error_answers_with_an_error_message():
    err = p.ProtocolError("stale_pose", "pose.seq 3 is duplicate", "seq")
    assert p.ErrorMessage.of(err).to_json() == {
        "type": "error",
        "code": "stale_pose",
        "reason": "pose.seq 3 is duplicate",
        "ref": "seq",
    }


@pytest.mark.parametrize("conv", [p.UNITY, p.WEBXR], ids=lambda c: c.name)
def test_conventions_are_their_own_inverse(conv):
    pos, quat = (0.1, 1.6, -0.3), (0.1, -0.2, 0.3, 0.927)
    assert conv.pose_from_unity(*conv.pose_to_unity(pos, quat)) == (pos, quat)
    assert p.convention(conv.name) is conv


def test_webxr_mirrors_z_unity_does_nothing():
    assert p.WEBXR.pose_to_unity((1.0, 2.0, 3.0), (0.1, 0.2, 0.3, 0.9)) == ((1.0, 2.0, -3.0), (-0.1, -0.2, 0.3, 0.9))
    assert p.UNITY.pose_to_unity((1.0, 2.0, 3.0), (0.1, 0.2, 0.3, 0.9)) == ((1.0, 2.0, 3.0), (0.1, 0.2, 0.3, 0.9))
    assert tuple(c.name for c in (p.UNITY, p.WEBXR)) == p.CONVENTIONS


def test_an_integer_given_as_a_huge_float_is_refused():
    """``seq: 1e40`` is an integral float whose integer has 41 digits, more than a number literal may have: accepted,
    the message could not be read back (found by tests/server/web/test_fuzz.py)."""
    pose = {"type": "pose", "seq": 1e40, "t_ms": 1000.0, "position": [0, 1.6, 0], "orientation": [0, 0, 0, 1]}
    with pytest.raises(p.ProtocolError, match="pose.seq: 1e.40 has more than 40 digits") as info:
        p.parse_client_message(json.dumps(pose))
    assert info.value.code == "bad_field"
    pose["seq"] = 1e38  # 39 digits: read, and said again as it was read
    msg = p.parse_client_message(json.dumps(pose))
    assert p.parse_client_message(json.dumps(msg.to_json())) == msg
