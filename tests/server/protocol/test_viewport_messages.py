"""The content viewport and depth fields (docs/protocol.md, "Content viewport and depth"): hello's two options, and
frame's ``viewport`` and ``depth`` round-tripped, absent for old clients, refused with one line naming the field."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from server import protocol as p
from server.protocol.viewport import DepthGrid, ViewportBox
from server.render import depth_grid

FRAME = p.FrameMessage(5, 2, 1000.0, 50.0, 1050.0, (0.0, 1.6, 0.0), (0.0, 0.0, 0.0, 1.0), 10.0, content_frame=3)


def hello(**extra: object) -> p.Hello:
    msg = p.parse_client_message(json.dumps({"type": "hello", "version": p.PROTOCOL_VERSION, **extra}))
    assert isinstance(msg, p.Hello)
    return msg


def test_hello_options_default_off_and_round_trip() -> None:
    old = hello()
    assert not old.content_viewport and not old.depth
    assert "content_viewport" not in old.to_json() and "depth" not in old.to_json()
    new = hello(content_viewport=True, depth=True)
    assert new.content_viewport and new.depth
    assert p.parse_client_message(json.dumps(new.to_json())) == new
    with pytest.raises(p.ProtocolError, match="hello.content_viewport"):
        hello(content_viewport="yes")


def test_frame_without_viewport_is_as_before() -> None:
    obj = FRAME.to_json()
    assert "viewport" not in obj and "depth" not in obj
    assert p.parse_server_message(json.dumps(obj)) == FRAME


def test_frame_viewport_and_depth_round_trip() -> None:
    grid = np.full((32, 32), 2000, np.uint16)
    boxes = (
        ViewportBox(0, (100, 40, 200, 300), (0, 8, 200, 300)),
        ViewportBox(1, (80, 40, 210, 300), (200, 8, 210, 300)),
    )
    depth = DepthGrid(32, 32, 0.05, (depth_grid.encode(grid), depth_grid.encode(grid)))
    frame = p.FrameMessage(**{**FRAME.__dict__, "viewport": boxes, "depth": depth})
    obj = json.loads(json.dumps(frame.to_json()))
    assert obj["viewport"][1] == {"eye": 1, "box": [80, 40, 210, 300], "video": [200, 8, 210, 300]}
    assert obj["depth"]["format"] == "zlib-u16le-mm" and obj["depth"]["rows"] == 32
    back = p.parse_server_message(json.dumps(obj))
    assert back == frame
    assert isinstance(back, p.FrameMessage) and back.depth is not None
    np.testing.assert_array_equal(depth_grid.decode(back.depth.eyes[1], 32, 32), grid)
    past = p.FrameMessage(**{**FRAME.__dict__, "viewport": (ViewportBox(0, (-24, -8, 200, 300), (0, 8, 200, 300)),)})
    assert p.parse_server_message(json.dumps(past.to_json())) == past  # a margin rendered past the eye's edge
    empty = p.FrameMessage(**{**FRAME.__dict__, "viewport": ()})  # nothing of the content in view
    assert empty.to_json()["viewport"] == []
    assert p.parse_server_message(json.dumps(empty.to_json())) == empty


@pytest.mark.parametrize(
    ("field", "value", "says"),
    [
        ("viewport", {"eye": 0}, "frame.viewport: expected an array"),
        ("viewport", [{"eye": 2, "box": [0, 0, 1, 1], "video": [0, 0, 1, 1]}], "frame.viewport[0].eye"),
        ("viewport", [{"eye": 0, "box": [0, 0, 0, 1], "video": [0, 0, 1, 1]}], "frame.viewport[0].box"),
        ("viewport", [{"eye": 0, "box": [0, 0, 1, 1], "video": [0, 0, 1.5, 1]}], "frame.viewport[0].video"),
        # a box may start past its eye's edge (the overscan; the client checks it against its eye), a video rect not
        ("viewport", [{"eye": 0, "box": [-8, -4, 40, 30], "video": [-1, 0, 1, 1]}], "frame.viewport[0].video"),
        (
            "viewport",
            [
                {"eye": 1, "box": [0, 0, 1, 1], "video": [0, 0, 1, 1]},
                {"eye": 0, "box": [0, 0, 1, 1], "video": [1, 0, 1, 1]},
            ],
            "left eye first",
        ),
        ("depth", {"cols": 32, "rows": 32, "format": "png", "near_m": 0.05, "eyes": []}, "frame.depth.format"),
        ("depth", {"cols": 0, "rows": 32, "format": "zlib-u16le-mm", "near_m": 0.05, "eyes": []}, "frame.depth.cols"),
        ("depth", {"cols": 32, "rows": 32, "format": "zlib-u16le-mm", "near_m": 0.05, "eyes": [1]}, "frame.depth.eyes"),
    ],
)
def test_bad_viewport_or_depth_is_one_line_naming_the_field(field: str, value: object, says: str) -> None:
    obj = {**FRAME.to_json(), field: value}
    with pytest.raises(p.ProtocolError, match=re.escape(says)) as info:
        p.parse_server_message(json.dumps(obj))
    assert "\n" not in str(info.value)
