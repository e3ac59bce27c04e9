"""Foveated encoding end to end (docs/foveation.md): a stereo `vvcast replay` session against the real server gets
packed frames whose tags decode, every frame's metadata names its layout, and the stream's summary says so; a
server run with --no-foveation sends whole frames to the same request."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest
from test_e2e_replay import _replay, _with_server

from predictor.traces.loader import load_trace
from server.config import ServerConfig
from server.protocol.foveation import FoveationLayout, FoveationSettings

pytestmark = pytest.mark.slow

EYE_W, EYE_H = 640, 480


@pytest.mark.parametrize("allowed", [True, False])
def test_a_stereo_replay_gets_packed_frames(hololens_dir: Path, allowed: bool) -> None:
    trace = load_trace(hololens_dir / "2.csv")
    config = ServerConfig(port=0, adapt=False, foveation=allowed)
    result = asyncio.run(
        _with_server(
            config,
            lambda url: _replay(
                trace, url, views=2, width=EYE_W, height=EYE_H, foveation=True, duration_s=4.0, codec="h264"
            ),
        )
    )
    s = result.summary
    assert s["aborted"] is None and s["server_errors"] == {}, s
    layout = FoveationLayout.for_frame(2 * EYE_W, EYE_H, 2, FoveationSettings())
    stream = s["stream"]
    assert (stream["width"], stream["height"]) == (2 * EYE_W, EYE_H)
    assert stream["foveated"] is allowed
    assert stream["encoded"] == (list(layout.packed_size) if allowed else [2 * EYE_W, EYE_H]), stream
    # frames arrive with readable tags (stamped into the packed frame) and metadata
    assert s["frames_measured"] >= 20 and s["frames_measured"] >= 0.8 * s["frames"], s
    assert s["m2p_ms"]["n"] >= 10
