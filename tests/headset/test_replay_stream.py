"""The fake headset's stream options (issue 15): --views 2 --eye-size WxH --fps F --no-adapt become the hello,
summary.stream says what the stream settled at, and a frame far older than its pose is dropped, not shown."""

from __future__ import annotations

import argparse
import random
from types import SimpleNamespace

import numpy as np
import pytest

from headset import cli
from headset.client import ReplayConfig, ReplaySession, stream_settled
from headset.records import Arrival
from server import protocol as p


def _session(**kw):
    trace = SimpleNamespace(
        name="t",
        t_s=np.arange(10) / 60.0,
        position_m=np.zeros((10, 3)),
        orientation_xyzw=np.tile([0.0, 0.0, 0.0, 1.0], (10, 1)),
    )
    return ReplaySession(trace, ReplayConfig(url="http://127.0.0.1:1", **kw), lambda t: None, rng=random.Random(1))


def test_cli_options_make_a_stereo_hello_at_the_asked_rate():
    parser = argparse.ArgumentParser()
    cli.configure(parser)
    args = parser.parse_args(["t.csv", "--views", "2", "--eye-size", "1440x936", "--fps", "60", "--no-adapt"])
    assert args.eye_size == (1440, 936) and args.views == 2 and args.fps == 60.0 and args.no_adapt
    with pytest.raises(SystemExit):
        parser.parse_args(["t.csv", "--eye-size", "1441x936"])
    hello = _session(width=1440, height=936, views=2, fps=60.0, adapt=False)._hello()
    assert (hello.width, hello.height, hello.fps, hello.adapt) == (2880, 936, 60.0, False)
    assert hello.views is not None and len(hello.views) == 2
    assert hello.views[0].eye_offset_m[0] < 0 < hello.views[1].eye_offset_m[0]
    assert p.parse_client_message(__import__("json").dumps(hello.to_json())) == hello


def test_a_frame_far_older_than_its_pose_is_dropped():
    s = _session(late_drop_ms=150.0)
    s._metas[(0, 5)] = p.FrameMessage(5, 1, 1000.0, 50.0, 1050.0, (0, 0, 0), (0, 0, 0, 1))
    s._metas[(0, 6)] = p.FrameMessage(6, 2, 1100.0, 50.0, 1150.0, (0, 0, 0), (0, 0, 0, 1))
    assert s._on_shown(0, 5, 1250.0) is Arrival.LATE  # 200 ms after the time it was rendered for
    assert s._on_shown(0, 6, 1150.0) is Arrival.SHOWN
    assert s._on_shown(0, None, 1160.0) is Arrival.SHOWN  # no tag: shown (a headset displays it)
    assert [f.frame for f in s._shown] == [6, None] and len(s._dropped_late) == 1
    # on time for its target, but predicted from a pose 600 ms old (an uplink stall): dropped, not reported
    s._metas[(0, 7)] = p.FrameMessage(7, 3, 1000.0, 560.0, 1560.0, (0, 0, 0), (0, 0, 0, 1))
    assert s._on_shown(0, 7, 1600.0) is Arrival.STALE
    assert s._on_shown(0, 8, 1600.0) is Arrival.SHOWN  # no metadata yet, the WebSocket not silent: shown


def test_summary_stream_is_the_last_quality_state():
    welcome = p.Welcome(
        "s",
        "kalman",
        ("kalman",),
        72.0,
        "h264",
        4128,
        2208,
        None,
        (),
        1,
        1,
        0.0,
        stream={
            "full_width": 4128,
            "full_height": 2208,
            "fps_asked": 72.0,
            "scale": 1.0,
            "bitrate_kbps": {"start": 2500},
            "adapt": True,
            "foveated": False,
        },
    )
    stats = [
        {
            "quality": {
                "width": 1024,
                "height": 552,
                "fps": 72.0,
                "scale": 0.25,
                "bitrate_kbps": 6000,
                "changes": 3,
                "reason": "down",
            }
        },
        {"fps": 1.0},
    ]
    out = stream_settled(welcome, stats)
    assert (out["width"], out["height"], out["fps"], out["bitrate_kbps"], out["foveated"]) == (
        1024,
        552,
        72.0,
        6000,
        False,
    )
    assert out["asked"] == {"width": 4128, "height": 2208, "fps": 72.0}
