"""The soak's short form (the 20-minute run is `python -m benchmarks.stress soak`): four sessions come and
go five times on one server; after two rounds of warm-up, its threads, open file descriptors and render workers
(GL contexts) are back to what they were after each round, and its resident memory has grown by no more than
30 MB over the last three rounds."""

from __future__ import annotations

import asyncio
import os
import threading

import pytest
from server_testkit import Peer, running_server
from test_server import send_poses

from server.config import ServerConfig

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]


def _rss_mb() -> float:
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise AssertionError("no VmRSS")


def _threads() -> list[str]:
    """Threads other than the loop's default executor (a pool bounded at min(32, cores + 4), so not a leak)."""
    return [t.name for t in threading.enumerate() if not t.name.startswith("asyncio_")]


def _fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def test_sessions_come_and_go_and_leave_nothing_behind():
    async def round_of_four(url: str) -> None:
        peers = [Peer(url) for _ in range(4)]
        stop = asyncio.Event()
        senders = []
        for peer in peers:
            await peer.connect()
            await peer.hello(width=320, height=240)
            await peer.start_video()
            senders.append(asyncio.ensure_future(send_poses(peer, stop, rate_hz=60.0)))
        for peer in peers:
            await peer.wait_frames(60, timeout_s=60)  # 4 s of frames each at 15 fps
        stop.set()
        await asyncio.gather(*senders)
        for peer in peers:
            await peer.close()

    async def main():
        # adapt off: the quality controller's size changes on a busy box would be memory churn, not a leak
        async with running_server(ServerConfig(fps=15, adapt=False)) as (url, state):
            for _ in range(2):  # warm-up: the pools that stay (the loop's default executor), the allocator's arenas
                await round_of_four(url)
            await asyncio.sleep(5.0)
            # the server's one-time mesh levels of detail (the demo's: 57 MB, built in the background in a low-priority
            # child unless kept from an earlier start) land before the measured rounds, as its decoded frames do
            levels = state.context.renderer_factory.mesh_levels
            for _ in range(3000):
                if levels is None or levels.settled:
                    break
                await asyncio.sleep(0.1)
            assert levels is None or levels.settled, "the mesh levels were not built within 300 s"
            idle = (len(_threads()), _fds())
            rss = [_rss_mb()]
            for _ in range(3):
                await round_of_four(url)
                for _ in range(100):  # each session releases within 5 s
                    if not state.sessions and len(_threads()) <= idle[0] and _fds() <= idle[1]:
                        break
                    await asyncio.sleep(0.1)
                rss.append(_rss_mb())
                assert not state.sessions
                assert len(_threads()) <= idle[0], _threads()
                assert _fds() <= idle[1], (idle, _fds())
                assert state.metrics.render_workers._value.get() == 0
            assert rss[-1] - rss[0] <= 30.0, rss

    asyncio.run(main())
