"""Every client message's validation: each bad input gets its error code and a reason naming the field."""

from __future__ import annotations

import json
import math

import pytest

from server.protocol import (
    ErrorMessage,
    Hello,
    MessageLimits,
    PoseMessage,
    ProtocolError,
    SetLookahead,
    Shown,
    parse_client_message,
)


def pose(**changes):
    msg = {"type": "pose", "seq": 3, "t_ms": 1000.5, "position": [0.1, 1.6, -0.3], "orientation": [0, 0, 0, 1]}
    msg.update(changes)
    return json.dumps(msg)


def refused(data, limits=None) -> ProtocolError:
    with pytest.raises(ProtocolError) as info:
        parse_client_message(data, limits)
    return info.value


def test_valid_pose_is_parsed_and_quaternion_renormalised():
    msg = parse_client_message(pose(orientation=[0, 0, 0.0005, 1.0002]))
    assert isinstance(msg, PoseMessage)
    assert msg.seq == 3 and msg.t_ms == 1000.5 and msg.position_m == (0.1, 1.6, -0.3)
    assert math.isclose(math.hypot(*msg.orientation_xyzw), 1.0, rel_tol=1e-12)


@pytest.mark.parametrize(
    ("data", "code", "words"),
    [
        ("{not json", "not_json", "line 1 column 2"),
        ('{"type": "pose", ', "not_json", "malformed"),
        (b'{"type": "pose"}', "not_json", "binary"),
        ("[1, 2, 3]", "not_object", "array"),
        ('"pose"', "not_object", "string"),
        ('{"seq": 1}', "bad_type", "missing"),
        ('{"type": 5}', "bad_type", "number"),
        ('{"type": "teleport"}', "unknown_type", "teleport"),
        (pose(seq="seven"), "bad_field", "pose.seq"),
        (pose(seq=True), "bad_field", "pose.seq"),
        (pose(seq=-1), "bad_field", "below"),
        (pose(t_ms=None), "bad_field", "pose.t_ms"),
        (pose(t_ms="1000"), "bad_field", "pose.t_ms: expected a number"),
        (pose(position=[0, 1]), "bad_field", "3 numbers, got 2"),
        (pose(position=[0, "1", 2]), "bad_field", "position[1]"),
        (pose(position={"x": 1}), "bad_field", "object"),
        (pose(orientation=[0, 0, 0, 0]), "bad_quaternion", "norm 0"),
        (pose(orientation=[0, 0, 0, 2]), "bad_quaternion", "norm 2"),
        (pose(orientation=[0, 0, 0.1, 1]), "bad_quaternion", "not within"),
        ('{"type": "shown", "frame": 1}', "bad_field", "shown.t_ms: missing"),
        ('{"type": "pong", "id": 1}', "bad_field", "pong.client_ms"),
        ('{"type": "set_predictor"}', "bad_field", "set_predictor.name"),
        ('{"type": "set_lookahead", "lat_ms": -5}', "bad_field", "not in"),
        ('{"type": "set_lookahead"}', "bad_field", "missing"),
        ('{"type": "offer", "sdp": "hello"}', "bad_field", "v=0"),
        ('{"type": "hello", "version": 2}', "version", "version 2"),
        ('{"type": "hello"}', "bad_field", "hello.version: missing"),
        ('{"type": "hello", "version": 1, "convention": "opengl"}', "bad_field", "convention"),
        ('{"type": "hello", "version": 1, "width": 641, "height": 480}', "bad_field", "even"),
        ('{"type": "hello", "version": 1, "width": 640}', "bad_field", "both"),
        ('{"type": "hello", "version": 1, "views": []}', "bad_field", "one or two"),
        ('{"type": "hello", "version": 1, "views": [{"eye_offset_m": [0, 0, 0]}]}', "bad_field", "vfov_deg"),
        ('{"type": "hello", "version": 1, "codec": "av1"}', "bad_field", "codec"),
        ('{"type": "hello", "version": 1, "origin_m": [0, 1.6]}', "bad_field", "hello.origin_m"),
    ],
)
def test_bad_input_gets_its_code_and_a_reason(data, code, words):
    err = refused(data)
    assert err.code == code, err.reason
    assert words in err.reason
    assert ErrorMessage.of(err).to_json()["type"] == "error" and ErrorMessage.of(err).to_json()["code"] == code


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity"])
def test_nan_and_infinity_are_refused(literal):
    err = refused(
        f'{{"type": "pose", "seq": 1, "t_ms": {literal}, "position": [0, 0, 0], "orientation": [0, 0, 0, 1]}}'
    )
    assert err.code == "bad_field" and "finite" in err.reason and err.ref == "t_ms"
    err = refused(
        f'{{"type": "pose", "seq": 1, "t_ms": 1, "position": [0, {literal}, 0], "orientation": [0, 0, 0, 1]}}'
    )
    assert err.code == "bad_field" and "position[1]" in err.reason


def test_oversized_message_is_refused_before_parsing():
    limits = MessageLimits(max_message_bytes=100)
    err = refused(pose(client="x" * 200), limits)
    assert err.code == "too_large" and "over the limit of 100 bytes" in err.reason
    # multi-byte characters count as bytes
    err = refused('{"type": "pose", "x": "' + "\u00e9" * 60 + '"}', limits)
    assert err.code == "too_large"


def test_hello_with_webxr_views():
    proj = [1.0, 0, 0, 0, 0, 1.5, 0, 0, 0.1, 0, -1.0, -1, 0, 0, -0.1, 0]  # column-major
    msg = parse_client_message(
        json.dumps(
            {
                "type": "hello",
                "version": 1,
                "client": "webxr",
                "convention": "webxr",
                "width": 1280,
                "height": 480,
                "views": [
                    {"projection": proj, "eye_offset_m": [-0.032, 0, 0]},
                    {"vfov_deg": 90, "eye_offset_m": [0.032, 0, 0]},
                ],
                "predictor": "baseline",
                "codec": "H264",
            }
        )
    )
    assert isinstance(msg, Hello)
    assert msg.convention == "webxr" and msg.codec == "h264" and msg.predictor == "baseline"
    first = msg.views[0]
    assert first.projection[0][2] == 0.1 and first.projection[2][0] == 0  # (row 0, col 2) = flat[8]
    assert first.projection[3][2] == -1
    assert msg.views[1].vfov_deg == 90 and msg.views[1].eye_offset_m == (0.032, 0, 0)


def test_other_messages():
    assert parse_client_message('{"type": "shown", "frame": 812, "t_ms": 51290.1}') == Shown(812, 51290.1)
    dropped = '{"type": "shown", "frame": 812, "t_ms": 51290.1, "dropped": true}'
    assert parse_client_message(dropped) == Shown(812, 51290.1, dropped=True)
    assert Shown(812, 51290.1, dropped=True).to_json()["dropped"] is True and "dropped" not in Shown(1, 2.0).to_json()
    with pytest.raises(ProtocolError, match="shown.dropped"):
        parse_client_message('{"type": "shown", "frame": 812, "t_ms": 51290.1, "dropped": 1}')
    assert parse_client_message('{"type": "set_lookahead", "lat_ms": null}') == SetLookahead(None)
    assert parse_client_message('{"type": "set_lookahead", "lat_ms": 60}') == SetLookahead(60.0)
