"""Content viewports and depth grids in a live session (docs/protocol.md, "Content viewport and depth"): a real server,
renderer (Mesa) and aiortc peer. A hello that asks gets frames whose boxes lie on the eyes (up to the overscan past
their edges) and inside the video frame, with the content drawn there and nothing elsewhere, and a depth grid per
eye; a hello that does not ask, or a server run with --no-content-viewport, gets today's whole eyes. A hello that
asks for boxes and foveation gets boxes and is told why not foveation; every frame's depth has one grid per eye of
its stream, mono or stereo, boxes, whole or packed eyes."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from server_testkit import Peer, running_server

from server.config import ServerConfig
from server.protocol import frametag
from server.protocol.viewport import box_fits_eye
from server.render import depth_grid

pytestmark = pytest.mark.timeout(240)
EYE_W, EYE_H = 320, 240
STEREO = [{"vfov_deg": 60, "eye_offset_m": [-0.032, 0, 0]}, {"vfov_deg": 60, "eye_offset_m": [0.032, 0, 0]}]


async def session(config: ServerConfig, frames: int = 20, **hello: object) -> Peer:
    """A session of ``frames`` frames; the hello's fields default to two eyes of EYE_W x EYE_H side by side."""
    async with running_server(config) as (url, _state):
        peer = Peer(url, keep_pictures=True)
        await peer.connect()
        peer.messages["welcome_"] = [
            await peer.hello(**({"width": 2 * EYE_W, "height": EYE_H, "views": STEREO} | hello))
        ]
        await peer.start_video()
        await peer.wait_frames(frames)
        await peer.wait_for("stats", timeout_s=5.0)
        await asyncio.sleep(0.3)
        await peer.close()
        return peer


def test_a_session_with_the_viewport_gets_boxes_on_the_eyes_in_a_frame_of_their_shape() -> None:
    peer = asyncio.run(session(ServerConfig(fps=30, adapt=False), content_viewport=True, depth=True, scale=0.5))
    welcome = peer.messages["welcome_"][0]
    assert welcome["stream"].get("content_viewport") is True and welcome["stream"]["foveated"] is False
    sizes = [(f.shape[1], f.shape[0]) for f in peer.frames]
    assert sizes[0] == (320, 120)  # the stream's size at scale 0.5, until the first boxes give the frame their shape
    # then the budget's pixels (up to the rounding to 8 and the tag's strip), shaped like the two boxes side by side
    # (taller than the eyes' 320x120), and not reshaped back and forth (each new size is a key frame)
    assert all(w * h <= 1.25 * 320 * 120 for w, h in sizes), sorted(set(sizes))
    assert sizes[-1][0] / sizes[-1][1] < 320 / 120 / 1.25, sizes[-1]
    assert sum(a != b for a, b in zip(sizes, sizes[1:], strict=False)) <= 2, sorted(set(sizes))
    metas = {m["frame"]: m for m in peer.messages["frame"]}
    checked = 0
    for number, picture in peer.pictures.items():
        meta = metas.get(number)
        if meta is None:
            continue
        video_h, video_w = picture.shape[:2]
        boxes = meta["viewport"]
        assert [b["eye"] for b in boxes] == [0, 1], "the figure is in front of both eyes"
        inside = np.zeros((video_h, video_w), bool)
        for b in boxes:
            x, y, w, h = b["box"]
            # in the eye, or past its edge by at most the protocol's overscan (the margin rendered beyond it)
            assert box_fits_eye((x, y, w, h), EYE_W, EYE_H) and w * h < EYE_W * EYE_H
            assert x < EYE_W and y < EYE_H and x + w > 0 and y + h > 0
            vx, vy, vw, vh = b["video"]
            assert vy >= frametag.block_side_px(video_h) and vx + vw <= video_w and vy + vh <= video_h
            assert abs(vw / w - vh / h) <= 2.0 / min(w, h)  # one density up to rounding
            inside[vy : vy + vh, vx : vx + vw] = True
        assert boxes[0]["video"][0] + boxes[0]["video"][2] <= boxes[1]["video"][0], "side by side, left eye first"
        luma = picture.astype(int).max(axis=-1)
        luma[: frametag.block_side_px(video_h)] = 0
        assert (luma[inside] > 60).mean() > 0.05, "the figure is drawn in its boxes"
        assert (luma[~inside] > 60).mean() < 0.01, "nothing but coding noise outside the boxes"
        depth = meta["depth"]
        assert depth["rows"] == depth["cols"] == 32 and len(depth["eyes"]) == 2
        for text in depth["eyes"]:
            grid = depth_grid.decode(text, 32, 32)
            near = grid[grid > 0]
            assert (grid > 0).mean() > 0.2 and 500 < near.min() and near.max() < 4000, "the figure 1-3 m ahead"
        checked += 1
    assert checked >= 10, checked
    quality = peer.messages["stats"][-1]["quality"]
    assert quality["content_viewport"] is True and tuple(quality["encoded"]) in set(sizes)
    assert quality["encoder"] == "vp8"  # what encodes the stream (the hello's codec)
    assert 0.0 < quality["viewport_density"] <= 1.0


@pytest.mark.parametrize(
    ("config", "hello"),
    [
        (ServerConfig(fps=30, adapt=False), {}),
        (ServerConfig(fps=30, adapt=False, content_viewport=False), {"content_viewport": True}),
    ],
)
def test_without_asking_or_when_switched_off_the_eyes_are_whole(config: ServerConfig, hello: dict) -> None:
    peer = asyncio.run(session(config, frames=8, **hello))
    assert "content_viewport" not in peer.messages["welcome_"][0]["stream"]
    assert peer.messages["frame"] and all("viewport" not in m and "depth" not in m for m in peer.messages["frame"])
    assert {f.shape for f in peer.frames} == {(EYE_H, 2 * EYE_W, 3)}


def test_boxes_and_foveation_asked_together_give_boxes_and_the_welcome_says_why() -> None:
    peer = asyncio.run(
        session(ServerConfig(fps=30, adapt=False), frames=8, content_viewport=True, foveation=True, depth=True)
    )
    stream = peer.messages["welcome_"][0]["stream"]
    assert stream["content_viewport"] is True and stream["foveated"] is False
    assert stream["foveation_off"] == "content_viewport"
    frames = peer.messages["frame"]
    assert frames and all(m["foveation"] is None and isinstance(m["viewport"], list) for m in frames)
    assert all(len(m["depth"]["eyes"]) == 2 for m in frames)


def test_foveation_switched_off_by_the_server_is_said_too() -> None:
    peer = asyncio.run(session(ServerConfig(fps=30, adapt=False, foveation=False), frames=4, foveation=True))
    stream = peer.messages["welcome_"][0]["stream"]
    assert stream["foveated"] is False and stream["foveation_off"] == "server"


@pytest.mark.parametrize(
    ("hello", "eyes"),
    [
        ({"width": EYE_W, "height": EYE_H, "views": None}, 1),  # the server's mono view
        ({"width": EYE_W, "height": EYE_H, "views": None, "content_viewport": True}, 1),
        ({"foveation": True}, 2),  # packed eyes: the grids cover the unpacked eyes
    ],
    ids=["mono", "mono-boxes", "stereo-foveated"],
)
def test_every_frame_has_one_depth_grid_per_eye_of_its_stream(hello: dict, eyes: int) -> None:
    peer = asyncio.run(session(ServerConfig(fps=30, adapt=False), frames=8, depth=True, **hello))
    welcome = peer.messages["welcome_"][0]
    assert welcome["stream"]["views"] == eyes
    frames = peer.messages["frame"]
    assert len(frames) >= 8
    for meta in frames:
        assert len(meta["depth"]["eyes"]) == eyes, meta["frame"]
        grids = [depth_grid.decode(text, 32, 32) for text in meta["depth"]["eyes"]]
        assert all((g > 0).any() for g in grids), "the figure is in every eye"
    if "foveation" in hello:
        assert welcome["stream"]["foveated"] is True and all(m["foveation"] for m in frames)


def test_the_boxes_video_frame_follows_the_quality_controllers_scale() -> None:
    """With adapt on, a HoloLens-2-class request with content boxes starts at the whole eyes' full size, which this
    box cannot render at 60 fps: the controller steps the scale down and the video frame (what is rendered, read
    back and encoded) shrinks with it, as whole eyes do; it stayed at the start's size before."""
    views = [{"vfov_deg": 29, "eye_offset_m": [-0.032, 0, 0]}, {"vfov_deg": 29, "eye_offset_m": [0.032, 0, 0]}]
    hello = {"width": 2880, "height": 936, "views": views, "fps": 60, "content_viewport": True}
    peer = asyncio.run(session(ServerConfig(fps=60), frames=120, **hello))
    sizes = [(f.shape[1], f.shape[0]) for f in peer.frames]
    assert sizes[0] == (2880, 936), sizes[0]
    assert sizes[-1][0] * sizes[-1][1] < 0.5 * 2880 * 936, f"the video frame kept its size: {sorted(set(sizes))}"
    quality = peer.messages["stats"][-1]["quality"]
    assert quality["content_viewport"] is True and quality["scale"] < 1.0
    encoded_w, encoded_h = quality["encoded"]  # the budget's pixels in the boxes' shape
    assert encoded_w * encoded_h <= 1.25 * quality["width"] * quality["height"], quality
