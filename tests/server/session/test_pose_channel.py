"""Poses over the unordered data channel (docs/protocol.md, "Poses over a data channel"): a real app on 127.0.0.1
and a real aiortc peer that opens the channel in its offer."""

from __future__ import annotations

import asyncio
import json
import math
from typing import Any

import aiohttp
import pytest
from server_testkit import Peer, client_ms, running_server
from timed_bounds import record_bound

from server.config import ServerConfig
from server.protocol import POSE_CHANNEL_LABEL

pytestmark = pytest.mark.timeout(180)
SMALL = {"width": 160, "height": 120}


def _pose(seq: int, t_ms: float, yaw_deg: float = 0.0) -> dict[str, object]:
    half = math.radians(yaw_deg) / 2
    return {
        "type": "pose",
        "seq": seq,
        "t_ms": t_ms,
        "position": [0.0, 1.6, 0.0],
        "orientation": [0.0, math.sin(half), 0.0, math.cos(half)],
    }


async def _stats_where(peer: Peer, check, timeout_s: float = 15.0) -> dict:
    """The first ``stats`` (from now on) whose ``poses`` satisfy ``check``."""
    seen = len(peer.messages["stats"])
    deadline = asyncio.get_running_loop().time() + timeout_s
    while True:
        stats = await peer.wait_for("stats", seen + 1, timeout_s=max(0.1, deadline - asyncio.get_running_loop().time()))
        seen = len(stats)
        if check(stats[-1]["poses"]):
            return stats[-1]


async def _peer_with_pose_channel(url: str) -> tuple[Peer, Any]:
    """A session that said hello and opened the video with the poses' channel; the peer and the open channel."""
    peer = Peer(url)
    await peer.connect()
    await peer.hello(**SMALL)
    await peer.start_video(channels=(POSE_CHANNEL_LABEL,))
    return peer, await peer.wait_channel(POSE_CHANNEL_LABEL)


async def _metrics(url: str) -> str:
    async with aiohttp.ClientSession() as http, http.get(url + "/metrics") as resp:
        return await resp.text()


def test_poses_on_the_channel_are_taken_and_late_ones_dropped_without_an_error():
    async def main():
        async with running_server(ServerConfig(adapt=False)) as (url, state):
            peer, channel = await _peer_with_pose_channel(url)
            t0 = client_ms()
            for seq in range(1, 31):
                channel.send(json.dumps(_pose(seq, t0 + seq * 16.7, yaw_deg=seq)))
                await asyncio.sleep(1 / 60)
            stats = await _stats_where(peer, lambda p: p["datachannel"] == 30)
            assert stats["poses"] == {"websocket": 0, "datachannel": 30, "late": 0, "channel_open": True}
            # the frames are rendered from them: the newest pose's seq reaches the frame metadata
            await peer.wait_frames(len(peer.frames) + 5)
            assert max(m["pose_seq"] or 0 for m in peer.messages["frame"]) == 30

            # an older pose (unordered delivery) is late: dropped and counted, never a stale_pose error; with the
            # channel open the same holds for one that lagged behind on the WebSocket
            channel.send(json.dumps(_pose(12, t0 + 12 * 16.7)))
            await peer.send(_pose(20, t0 + 20 * 16.7))
            stats = await _stats_where(peer, lambda p: p["late"] == 2)
            assert stats["poses"]["datachannel"] == 30 and stats["poses"]["websocket"] == 0
            # a newer pose on the WebSocket is still taken (a client's fallback before the channel opens)
            await peer.send(_pose(31, t0 + 31 * 16.7))
            stats = await _stats_where(peer, lambda p: p["websocket"] == 1)

            # only poses go on the channel; bad input there is answered on the WebSocket and the session goes on
            errors_before = len(peer.messages["error"])
            channel.send(json.dumps({"type": "ping", "id": 1, "client_ms": client_ms()}))
            channel.send("{not json")
            channel.send(json.dumps({**_pose(32, t0 + 32 * 16.7), "orientation": [0, 0, 0, 0]}))
            errors = (await peer.wait_for("error", errors_before + 3))[errors_before:]
            assert [(e["code"], e.get("ref")) for e in errors] == [
                ("bad_type", "ping"),
                ("not_json", None),
                ("bad_quaternion", "orientation"),
            ], errors
            assert "only 'pose' messages" in errors[0]["reason"]
            assert all(e["code"] != "stale_pose" for e in peer.messages["error"])
            channel.send(json.dumps(_pose(33, t0 + 33 * 16.7)))
            stats = await _stats_where(peer, lambda p: p["datachannel"] == 31)

            text = await _metrics(url)
            assert 'vvcast_poses_received_total{via="datachannel"} 31.0' in text
            assert 'vvcast_poses_received_total{via="websocket"} 1.0' in text
            assert "vvcast_poses_late_total 2.0" in text
            await peer.close()

    asyncio.run(main())


def test_another_data_channel_is_refused_and_closed_and_a_websocket_session_keeps_its_stale_rule():
    async def main():
        async with running_server(ServerConfig(adapt=False)) as (url, state):
            peer = Peer(url)
            await peer.connect()
            await peer.hello(**SMALL)
            await peer.start_video(channels=("chat",))
            error = (await peer.wait_for("error", 1, timeout_s=20.0))[0]
            assert (error["code"], error["ref"]) == ("bad_state", "datachannel"), error
            assert "'chat'" in error["reason"] and POSE_CHANNEL_LABEL in error["reason"]
            await peer.wait_channel("chat", "closed", timeout_s=10.0)
            # without a poses' channel the WebSocket's poses must come in order (docs/protocol.md, pose)
            t0 = client_ms()
            await peer.send(_pose(5, t0))
            stale = await peer.error_after(_pose(4, t0 + 10))
            assert stale["code"] == "stale_pose", stale
            stats = await _stats_where(peer, lambda p: p["websocket"] == 1)
            assert stats["poses"]["channel_open"] is False and stats["poses"]["late"] == 0
            await peer.close()

    asyncio.run(main())


def test_a_flood_on_the_channel_counts_against_the_sessions_limits_and_ends_it(request: pytest.FixtureRequest):
    """The channel is one more way in for an attacker: its messages share the session's rate limit and flood rule."""

    async def main():
        config = ServerConfig(adapt=False, max_messages_per_s=50, flood_close_per_s=200)
        async with running_server(config) as (url, state):
            peer, channel = await _peer_with_pose_channel(url)
            t0 = client_ms()
            for seq in range(1, 401):
                channel.send(json.dumps(_pose(seq, t0 + seq)))
            for _ in range(100):
                if peer.ws.closed:
                    break
                await asyncio.sleep(0.05)
            errors = [e for e in peer.messages["error"] if e["code"] == "rate_limited"]
            assert 1 <= len(errors) <= 3 and "flood" in errors[-1]["reason"], peer.messages["error"]
            assert peer.ws.closed and peer.closed_code == aiohttp.WSCloseCode.POLICY_VIOLATION
            text = await _metrics(url)
            taken = float(text.split('vvcast_poses_received_total{via="datachannel"} ')[1].split()[0])
            # the bucket's burst of 50, plus its refill of 50 a second while the 400 arrive (over how long is the box's:
            # see docs/measurements.md), the rest refused: at most half of them, where without the shared limit all 400
            record_bound(request.node.nodeid, "poses_taken", taken, 200.0, "max")
            assert 40 <= taken <= 200, taken
            await peer.close()

    asyncio.run(main())
