"""The live server end to end: a real app on 127.0.0.1, real aiortc client peers, the real renderer (Mesa).

Each test runs one asyncio loop (asyncio.run) holding both the server and the test's client peer."""

from __future__ import annotations

import asyncio
import json
import threading
import time

import aiohttp
import pytest
from server_testkit import Peer, client_ms, running_server
from timed_bounds import record_bound

from server.config import ServerConfig

pytestmark = pytest.mark.timeout(180)
SMALL = {"width": 160, "height": 120}  # too small for the frame tag: for tests that do not read it
TAGGED = {"width": 320, "height": 240}


def run(coro):
    return asyncio.run(coro)


async def send_poses(peer: Peer, stop: asyncio.Event, rate_hz: float = 60.0, start_seq: int = 1) -> int:
    """Poses at ``rate_hz``: a head turning about y at 30 deg/s from (0, 1.6, 0)."""
    import math

    seq = start_seq
    t0 = client_ms()
    while not stop.is_set():
        t = client_ms()
        half = math.radians(30.0 * (t - t0) / 1000.0) / 2
        await peer.send(
            {
                "type": "pose",
                "seq": seq,
                "t_ms": t,
                "position": [0.0, 1.6, 0.0],
                "orientation": [0.0, math.sin(half), 0.0, math.cos(half)],
            }
        )
        seq += 1
        await asyncio.sleep(1.0 / rate_hz)
    return seq


def test_frames_arrive_with_tags_in_order_and_metadata(request: pytest.FixtureRequest):
    async def main():
        # adapt off: this checks the frames' size and tags, which the quality controller would change on a busy box
        async with running_server(ServerConfig(fps=30, adapt=False)) as (url, state):
            peer = Peer(url)
            await peer.connect()
            welcome = await peer.hello(**TAGGED)
            assert welcome["version"] == 1 and welcome["fps"] == 30 and welcome["codec"] == "vp8"
            assert welcome["predictor"] == "kalman" and "baseline" in welcome["predictors"]
            assert "autoreg" not in welcome["predictors"]  # needs a training trace: cannot run live
            assert welcome["width"] == 320 and welcome["ice_servers"] == []
            await peer.start_video()
            stop = asyncio.Event()
            poses = asyncio.ensure_future(send_poses(peer, stop))
            frames = await peer.wait_frames(60)
            stop.set()
            await poses
            numbers = [f.number for f in frames]
            decoded = [n for n in numbers if n is not None]
            assert len(decoded) >= 0.95 * len(numbers), numbers
            assert decoded == sorted(decoded) and len(set(decoded)) == len(decoded), decoded
            assert frames[0].shape == (240, 320, 3)
            meta = {m["frame"]: m for m in peer.messages["frame"]}
            assert set(decoded) <= set(meta), "every video frame was announced by a `frame` message"
            last = meta[decoded[-1]]
            assert last["pose_seq"] is not None
            assert last["target_t_ms"] == pytest.approx(last["pose_t_ms"] + last["lookahead_ms"])
            assert abs(sum(q * q for q in last["orientation"]) - 1) < 1e-9
            stats = (await peer.wait_for("stats"))[-1]
            assert stats["frames_sent"] > 0 and stats["predictor"] == "kalman"
            assert stats["clock_offset_ms"] == pytest.approx(50_000.0, abs=5.0)
            record_bound(request.node.nodeid, "pose_age_p50_ms", stats["pose_age_ms"]["p50"], 200.0, "max")
            assert 0 <= stats["pose_age_ms"]["p50"] < 200  # poses every 16.7 ms, frames every 33 ms
            await peer.close()

    run(main())


def test_lookahead_converges_to_the_measured_m2p():
    """The client reports each frame shown 80 ms after it decoded it (a slow display): the look-ahead must
    move from its 50 ms start to the median M2P the client itself measures (pose time -> shown time)."""

    async def main():
        config = ServerConfig(fps=30, lat_init_ms=50.0, lat_window=30)
        async with running_server(config) as (url, state):
            peer = Peer(url)
            await peer.connect()
            await peer.hello(**TAGGED)
            await peer.start_video()
            stop = asyncio.Event()
            poses = asyncio.ensure_future(send_poses(peer, stop))
            reported = 0
            m2p = []
            deadline = time.monotonic() + 90
            while len(m2p) < 75 and time.monotonic() < deadline:
                await asyncio.sleep(0.05)
                meta = {m["frame"]: m for m in peer.messages["frame"]}
                for f in peer.frames[reported:]:
                    if f.number is None or f.number not in meta or meta[f.number]["pose_t_ms"] is None:
                        continue
                    shown = f.t_ms + 80.0
                    await peer.send({"type": "shown", "frame": f.number, "t_ms": shown})
                    m2p.append(shown - meta[f.number]["pose_t_ms"])
                reported = len(peer.frames)
            await asyncio.sleep(1.5)
            stop.set()
            await poses
            stats = peer.messages["stats"][-1]
            expected = sorted(m2p[-30:])[15]
            assert stats["m2p_ms"]["n"] == 30
            assert stats["lookahead_ms"] == pytest.approx(expected, abs=8.0), (stats, expected)
            # moved away from the 50 ms start: each M2P is at least the 80 ms display delay
            assert min(m2p[-30:]) >= 80.0
            assert stats["lookahead_ms"] > 75.0
            # each frame's look-ahead is its own (aimed from its render start, so it carries the pose's age at
            # that moment); their median over the recent frames is what stats reports
            late = [m["lookahead_ms"] for m in peer.messages["frame"] if m["pose_t_ms"] is not None][-30:]
            assert sorted(late)[len(late) // 2] == pytest.approx(stats["lookahead_ms"], abs=8.0), (late, stats)
            # fixing it overrides the estimate; null returns to it. A stats message already queued may overtake
            # set_lookahead, so wait (bounded) for the first one that reflects it.
            await peer.send({"type": "set_lookahead", "lat_ms": 20})
            fixed = None
            for _ in range(5):
                await peer.wait_for("stats", len(peer.messages["stats"]) + 1)
                if peer.messages["stats"][-1]["lat_ms_fixed"] == 20:
                    fixed = peer.messages["stats"][-1]
                    break
            assert fixed is not None and fixed["lookahead_ms"] == 20, peer.messages["stats"][-3:]
            assert not peer.messages["error"], peer.messages["error"]
            metrics = await (await peer.http.get(url + "/metrics")).text()
            assert "vvcast_m2p_seconds_count" in metrics
            count = float(
                next(
                    line.split()[1]
                    for line in metrics.splitlines()
                    if line.startswith("vvcast_registration_error_degrees_count")
                )
            )
            assert count > 30
            reg = peer.messages["stats"][-1]["registration_error"]
            assert reg["n"] > 30 and 0 <= reg["angle_deg"]["mean"] < 5.0 and reg["position_m"]["mean"] < 0.01
            await peer.close()

    run(main())


BAD_INPUTS = [
    ("not json", "not_json"),
    ('{"type": "pose", "seq": 1', "not_json"),
    ("[1, 2]", "not_object"),
    ('{"no_type": 1}', "bad_type"),
    ('{"type": "warp"}', "unknown_type"),
    ({"type": "pose", "seq": 1, "t_ms": 1.0, "position": [0, 1.6], "orientation": [0, 0, 0, 1]}, "bad_field"),
    (
        {"type": "pose", "seq": 1, "t_ms": "soon", "position": [0, 1.6, 0], "orientation": [0, 0, 0, 1]},
        "bad_field",
    ),
    (
        '{"type": "pose", "seq": 1, "t_ms": NaN, "position": [0, 1.6, 0], "orientation": [0, 0, 0, 1]}',
        "bad_field",
    ),
    (
        '{"type": "pose", "seq": 1, "t_ms": 1, "position": [0, Infinity, 0], "orientation": [0, 0, 0, 1]}',
        "bad_field",
    ),
    (
        {"type": "pose", "seq": 1, "t_ms": 1.0, "position": [0, 1.6, 0], "orientation": [0, 0, 0, 0]},
        "bad_quaternion",
    ),
    (
        {"type": "pose", "seq": 1, "t_ms": 1.0, "position": [0, 1.6, 0], "orientation": [0, 0, 0.5, 1]},
        "bad_quaternion",
    ),
    ({"type": "shown", "frame": 99999, "t_ms": 1.0}, "bad_field"),
    ({"type": "pong", "id": 4242, "client_ms": 1.0}, "bad_field"),
    ({"type": "set_predictor", "name": "oracle"}, "unknown_predictor"),
    ({"type": "set_predictor", "name": "autoreg"}, "unknown_predictor"),
    ({"type": "hello", "version": 1}, "bad_state"),
    ('{"type": "pose", "pad": "' + "x" * 70000 + '"}', "too_large"),
]


def test_each_bad_input_is_answered_counted_and_survived():
    async def main():
        async with running_server(ServerConfig(fps=15)) as (url, state):
            peer = Peer(url)
            await peer.connect()
            err = await peer.error_after(
                {"type": "pose", "seq": 1, "t_ms": 1.0, "position": [0, 1.6, 0], "orientation": [0, 0, 0, 1]}
            )
            assert err["code"] == "bad_state" and "before 'hello'" in err["reason"]
            await peer.hello(**SMALL)
            await peer.start_video()
            t = client_ms()
            good = {
                "type": "pose",
                "seq": 10,
                "t_ms": t,
                "position": [0, 1.6, 0],
                "orientation": [0, 0, 0, 1],
            }
            await peer.send(good)
            for data, code in BAD_INPUTS:
                err = await peer.error_after(data)
                assert err["code"] == code, (data if isinstance(data, dict) else data[:80], err)
                assert err["reason"]
            for seq, code in ((10, "stale_pose"), (9, "stale_pose")):
                err = await peer.error_after({**good, "seq": seq, "t_ms": t + 5})
                assert err["code"] == code and ("duplicate" in err["reason"] or "out of order" in err["reason"])
            err = await peer.error_after({**good, "seq": 11, "t_ms": t - 1})
            assert err["code"] == "stale_pose" and "t_ms" in err["reason"]
            # binary frame
            before = len(peer.messages["error"])
            await peer.ws.send_bytes(b"\x00\x01")
            assert (await peer.wait_for("error", before + 1))[-1]["code"] == "not_json"
            # the session goes on: poses accepted, frames keep coming, predictor switch works
            await peer.send({**good, "seq": 12, "t_ms": client_ms()})
            n = len(peer.frames)
            await peer.wait_frames(n + 10)
            await peer.send({"type": "set_predictor", "name": "baseline"})
            await peer.send({**good, "seq": 13, "t_ms": client_ms()})
            count = len(peer.messages["stats"])
            await peer.wait_for("stats", count + 2)
            assert peer.messages["stats"][-1]["predictor"] == "baseline"
            assert not peer.ws.closed
            metrics = await (await peer.http.get(url + "/metrics")).text()
            for code in {c for _, c in BAD_INPUTS} | {"stale_pose"}:
                assert f'vvcast_bad_input_total{{code="{code}"}}' in metrics, code
            await peer.close()
            # and the server serves the next client
            other = Peer(url)
            await other.connect()
            await other.hello(**SMALL)
            await other.close()

    run(main())


def test_flood_ends_only_that_session(request: pytest.FixtureRequest):
    async def main():
        config = ServerConfig(max_messages_per_s=50, flood_close_per_s=200)
        async with running_server(config) as (url, state):
            peer = Peer(url)
            await peer.connect()
            await peer.hello(**SMALL)
            for i in range(400):
                await peer.send({"type": "ping", "id": i})
            await asyncio.sleep(1.0)
            errors = [e for e in peer.messages["error"] if e["code"] == "rate_limited"]
            assert 1 <= len(errors) <= 3 and "flood" in errors[-1]["reason"]
            assert peer.ws.closed and peer.closed_code == aiohttp.WSCloseCode.POLICY_VIOLATION
            # the bucket's burst, plus its refill while the 400 pings arrive (how long they take is the box's), the rest
            # refused: at most half of them, where no limit would answer all 400
            record_bound(request.node.nodeid, "pongs", len(peer.messages["pong"]), 200.0, "max")
            assert 45 <= len(peer.messages["pong"]) <= 200
            await peer.close()
            other = Peer(url)
            await other.connect()
            await other.hello(**SMALL)
            await other.send({"type": "ping", "id": 1, "client_ms": 5.0})
            pong = (await other.wait_for("pong"))[0]
            assert pong["client_ms"] == 5.0 and pong["id"] == 1
            await other.close()

    run(main())


def test_hello_failures_end_the_session_with_an_error():
    async def main():
        async with running_server() as (url, state):
            for hello, code in (
                ({"type": "hello", "version": 2}, "version"),
                ({"type": "hello", "version": 1, "predictor": "psychic"}, "unknown_predictor"),
            ):
                peer = Peer(url)
                await peer.connect()
                err = await peer.error_after(hello)
                assert err["code"] == code
                await asyncio.sleep(0.3)
                assert peer.ws.closed
                await peer.close()

    run(main())


def test_token_is_enforced_on_ws_and_metrics():
    async def main():
        async with running_server(ServerConfig(token="tok3n")) as (url, state):
            async with aiohttp.ClientSession() as http:
                for params in (None, {"token": "wrong"}):
                    with pytest.raises(aiohttp.WSServerHandshakeError) as info:
                        await http.ws_connect(url + "/ws", params=params)
                    assert info.value.status == 401
                assert (await http.get(url + "/metrics")).status == 401
                ok = await http.get(url + "/metrics", headers={"Authorization": "Bearer tok3n"})
                assert ok.status == 200 and 'vvcast_bad_input_total{code="unauthorized"} 2.0' in await ok.text()
                assert (await http.get(url + "/healthz")).status == 200
            peer = Peer(url, token="tok3n")
            await peer.connect()
            assert (await peer.hello(**SMALL))["type"] == "welcome"
            await peer.close()

    run(main())


def test_healthz_metrics_and_static_client(tmp_path):
    (tmp_path / "index.html").write_text("<!doctype html><title>vvcast</title>")
    (tmp_path / "node_modules" / "iwer" / "build").mkdir(parents=True)
    (tmp_path / "node_modules" / "iwer" / "build" / "iwer.module.js").write_text("export const x = 1;")

    async def main():
        hardware = {"gpu": "none", "render_backend": "egl", "egl_vendor": "mesa", "h264_encoder": "libx264"}
        async with running_server(ServerConfig(static_dir=tmp_path), hardware=hardware) as (url, state):
            async with aiohttp.ClientSession() as http:
                health = await (await http.get(url + "/healthz")).json()
                assert health["status"] == "ok" and health["sessions"] == 0
                text = await (await http.get(url + "/metrics")).text()
                for name in (
                    "vvcast_sessions_open",
                    "vvcast_frames_rendered_total",
                    "vvcast_frames_sent_total",
                    "vvcast_render_seconds_bucket",
                    "vvcast_encode_seconds_bucket",
                    "vvcast_m2p_seconds_bucket",
                    "vvcast_registration_error_degrees_bucket",
                    'vvcast_hardware_info{egl_vendor="mesa",gpu="none",h264_encoder="libx264"',
                ):
                    assert name in text, name
                page = await http.get(url + "/")
                assert page.status == 200 and "vvcast" in await page.text()
                js = await http.get(url + "/node_modules/iwer/build/iwer.module.js")
                assert js.status == 200 and "export" in await js.text()
                assert (await http.get(url + "/nothing.js")).status == 404

    run(main())


def test_twenty_sessions_leave_nothing_behind():
    from server.asset.default import default_asset_path
    from server.render.worker import DefaultRendererFactory

    opened = []
    closed = []
    real = DefaultRendererFactory(default_asset_path())
    # render threads of earlier tests still running (test_hardening's renderer that hangs for 30 s at close is left
    # behind on purpose) are not this test's
    earlier = {t.name for t in threading.enumerate()}

    def counting_factory():
        renderer = real()
        opened.append(renderer)
        original_close = renderer.close

        def close():
            closed.append(renderer)
            original_close()

        renderer.close = close
        return renderer

    async def main():
        async with running_server(ServerConfig(fps=30), renderer_factory=counting_factory) as (url, state):
            for i in range(20):
                peer = Peer(url)
                await peer.connect()
                await peer.hello(**SMALL)
                if i % 2 == 0:  # half with video flowing, half closing right after hello
                    await peer.start_video()
                    await peer.wait_frames(3)
                await peer.close()
            deadline = time.monotonic() + 10
            while state.sessions and time.monotonic() < deadline:
                await asyncio.sleep(0.1)
            assert not state.sessions
            text = state.metrics.exposition().decode()
            assert "vvcast_sessions_open 0.0" in text and "vvcast_render_workers 0.0" in text
            assert "vvcast_sessions_opened_total 20.0" in text

    run(main())
    assert len(opened) == 20 and len(closed) == 20, "every GL context was closed"
    leftover = [t.name for t in threading.enumerate() if t.name.startswith("vvcast-render") and t.name not in earlier]
    assert not leftover, leftover


def test_stereo_webxr_hello_renders_side_by_side():
    async def main():
        async with running_server(ServerConfig(fps=15)) as (url, state):
            peer = Peer(url)
            await peer.connect()
            f = 1.0 / 0.577
            proj = [f / 1.0, 0, 0, 0, 0, f, 0, 0, 0, 0, -1.001, -1, 0, 0, -0.1, 0]
            welcome = await peer.hello(
                convention="webxr",
                width=320,
                height=160,
                views=[
                    {"projection": proj, "eye_offset_m": [-0.032, 0, 0]},
                    {"projection": proj, "eye_offset_m": [0.032, 0, 0]},
                ],
            )
            assert welcome["width"] == 320
            await peer.start_video()
            t = client_ms()
            # WebXR pose: turned 20 deg to the left about +y (right-handed)
            import math

            q = [0, math.sin(math.radians(10)), 0, math.cos(math.radians(10))]
            await peer.send({"type": "pose", "seq": 1, "t_ms": t, "position": [0, 1.6, 0.1], "orientation": q})
            await peer.send({"type": "set_lookahead", "lat_ms": 0})
            await peer.wait_frames(10)
            meta = [m for m in peer.messages["frame"] if m["pose_seq"] == 1]
            assert meta, "frames rendered from the pose"
            # the predicted pose comes back in the client's convention (webxr) and matches what was sent
            assert meta[-1]["position"] == pytest.approx([0, 1.6, 0.1], abs=1e-6)
            assert meta[-1]["orientation"] == pytest.approx(q, abs=1e-6)
            assert peer.frames[-1].shape == (160, 320, 3)
            await peer.close()

    run(main())


def test_protocol_doc_lists_every_error_code(repo_root):
    text = (repo_root / "docs" / "protocol.md").read_text()
    for code in (
        "not_json",
        "not_object",
        "bad_type",
        "unknown_type",
        "bad_field",
        "bad_quaternion",
        "stale_pose",
        "too_large",
        "rate_limited",
        "unknown_predictor",
        "bad_state",
        "unauthorized",
        "version",
        "unavailable",
    ):
        assert f"`{code}`" in text, code
    assert json.loads("{}") == {}


def test_h264_and_two_concurrent_sessions_with_their_own_frames():
    async def main():
        async with running_server(ServerConfig(fps=20, max_sessions=2)) as (url, state):
            a, b = Peer(url), Peer(url)
            await a.connect()
            await b.connect()
            assert (await a.hello(**TAGGED, codec="h264"))["codec"] == "h264"
            assert (await b.hello(**TAGGED))["codec"] == "vp8"
            async with aiohttp.ClientSession() as http:  # a third one is refused: busy
                with pytest.raises(aiohttp.WSServerHandshakeError) as info:
                    await http.ws_connect(url + "/ws")
            assert info.value.status == 503
            await a.start_video(codec="h264")
            await b.start_video(codec="vp8")
            await a.wait_frames(30)
            await b.wait_frames(30)
            assert len(state.sessions) == 2
            for peer in (a, b):
                numbers = [f.number for f in peer.frames if f.number is not None]
                assert len(numbers) >= 0.95 * len(peer.frames) and numbers == sorted(numbers)
                assert numbers[0] <= 3  # each session numbers its own frames from 1
            await a.close()
            await b.close()

    run(main())


def test_origin_moves_the_client_into_the_content_and_frames_report_client_coordinates():
    """A HoloLens-style client (origin at its start pose) with origin_m [0, 1.6, 0] at (0, 0, 0) sees the same
    picture as a floor-origin client at (0, 1.6, 0); each gets the predicted pose back in its own coordinates."""
    import numpy as np

    async def picture(origin, position):
        from assets import static_asset_path

        # the static figure: the animated one would make the pictures depend on playback timing
        config = ServerConfig(fps=10, lat_ms=0.0, asset=static_asset_path("drc"))
        async with running_server(config) as (url, state):
            peer = Peer(url, keep_pictures=True)
            await peer.connect()
            extra = {"origin_m": origin} if origin is not None else {}
            await peer.hello(**TAGGED, **extra)
            await peer.start_video()
            await peer.send(
                {"type": "pose", "seq": 1, "t_ms": client_ms(), "position": position, "orientation": [0, 0, 0, 1]}
            )
            await peer.wait_frames(22)  # frame 20 is rendered from the pose
            meta = {m["frame"]: m for m in peer.messages["frame"]}
            assert meta[20]["pose_seq"] == 1 and 20 in peer.pictures
            await peer.close()
            return peer.pictures[20].astype(float), meta[20]["position"]

    async def main():
        hololens, reported = await picture([0, 1.6, 0], [0, 0, 0])
        assert reported == pytest.approx([0, 0, 0], abs=1e-9)
        floor, reported = await picture(None, [0, 1.6, 0])
        assert reported == pytest.approx([0, 1.6, 0], abs=1e-9)
        low, _ = await picture(None, [0, 0, 0])
        body = slice(16, None)  # below the frame tag
        assert (floor[body] > 40).mean() > 0.02, "the figure is in view"
        assert np.abs(hololens[body] - floor[body]).mean() < 0.5
        assert np.abs(low[body] - floor[body]).mean() > 3 * np.abs(hololens[body] - floor[body]).mean() + 1.0

    run(main())
