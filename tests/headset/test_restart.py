"""A server restarted under 8 connected fake headsets: `vvcast serve` as a real process on 127.0.0.1, stopped with
SIGTERM and started again on the same port; every `vvcast replay --reconnect` session (real aiortc, real renders)
reconnects once, into a new session, and streams on. The reconnect schedule (headset/reconnect.py) bounds when each
headset tries again after the new server answers /readyz; the time the attempt itself takes is the box's, and its
speed is python -m benchmarks.restart's to measure, so the bound on it here is wide: it fails a headset that does
not come back, or comes back only after a wait the schedule does not allow."""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from serve_kit import free_port
from timed_bounds import record_bound

from headset import ReplayConfig, ReplaySession
from headset.reconnect import RECONNECT
from predictor.traces.loader import load_trace
from predictor.traces.sampling import interpolate

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]
CLIENTS = 8
FPS = 10
DURATION_S = 120.0  # at most (trace 1 ends sooner): the replays are ended STREAM_ON_S after the last is back
STREAM_ON_S = 5.0
DONE = "the restart test is done"
#: how late after /readyz a headset's successful attempt may begin: the schedule's longest wait, and the event
#: loop's lag on a loaded box (eight replays share this process) on top, as much again
ATTEMPT_BY_S = 2.0 * RECONNECT.longest_wait_s
#: how long the attempt (WebSocket, hello, ICE, DTLS) and the new session's first frame may take on top: generous,
#: the box's speed is the benchmark's; a headset that does not come back, or waits out a long backoff, still fails
SETUP_WITHIN_S = 10.0 * RECONNECT.longest_wait_s


def _serve(port: int, log: Path) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--fps", str(FPS), "--max-sessions", "8"]
    return subprocess.Popen(
        cmd, stdout=log.open("ab"), stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"}
    )


async def _get(port: int, path: str) -> dict | None:
    import aiohttp

    with contextlib.suppress(aiohttp.ClientError, OSError, asyncio.TimeoutError):
        async with aiohttp.ClientSession(timeout=aiohttp.ClientTimeout(total=1.0)) as http:
            async with http.get(f"http://127.0.0.1:{port}{path}") as r:
                if r.status == 200:
                    return await r.json()
    return None


async def _ready_ms(port: int, within_s: float) -> float:
    """When /readyz first answered 200 (client clock, ms)."""
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        if await _get(port, "/readyz") is not None:
            return time.monotonic() * 1000.0
        await asyncio.sleep(0.02)
    raise AssertionError(f"the server on port {port} did not answer /readyz within {within_s} s")


async def _until(check, within_s: float, what: str) -> None:
    deadline = time.monotonic() + within_s
    while not check():
        if time.monotonic() > deadline:
            raise AssertionError(f"not within {within_s} s: {what}")
        await asyncio.sleep(0.1)


def test_eight_replays_come_back_after_a_server_restart(
    hololens_dir: Path, tmp_path: Path, request: pytest.FixtureRequest
):
    trace = load_trace(hololens_dir / "1.csv")
    port = free_port()
    log = tmp_path / "serve.log"

    async def main():
        server = _serve(port, log)
        try:
            await _ready_ms(port, 120)
            config = ReplayConfig(
                url=f"http://127.0.0.1:{port}",
                duration_s=DURATION_S,
                width=320,
                height=240,
                warmup_s=0.5,
                reconnect=True,
                late_drop_ms=None,  # every frame that comes is counted: the mechanism here, not how late it is
            )
            sessions = [ReplaySession(trace, config, lambda t: interpolate(trace, t)) for _ in range(CLIENTS)]
            replays = [asyncio.ensure_future(r.run()) for r in sessions]
            await _until(lambda: all(r.live().shown >= 10 for r in sessions), 90, "every replay streaming")
            stop_ms = time.monotonic() * 1000.0
            server.send_signal(signal.SIGTERM)
            await asyncio.to_thread(server.wait, 30)
            server = _serve(port, log)
            ready_ms = await _ready_ms(port, 120)
            # every replay back (or the time up), then STREAM_ON_S of streaming, then they end (stop(): the partial
            # result, marked with the reason given)
            with contextlib.suppress(AssertionError):  # the checks below say which did not come back
                await _until(lambda: all(r.live().reconnects and r.live().connected for r in sessions), 60, "")
            await asyncio.sleep(STREAM_ON_S)
            for r in sessions:
                r.stop(DONE)
            results = await asyncio.gather(*replays)
            return stop_ms, ready_ms, results
        finally:
            server.send_signal(signal.SIGTERM)
            with contextlib.suppress(subprocess.TimeoutExpired):
                server.wait(30)
            server.kill()

    stop_ms, ready_ms, results = asyncio.run(main())
    print(f"server stopped and answering /readyz again in {ready_ms - stop_ms:.0f} ms")
    print("headset: attempts, successful attempt began / session up / first frame shown (ms after /readyz), frames")
    ways_back = []
    for n, result in enumerate(results):
        s = result.summary
        assert s["aborted"] in (DONE, None), s["aborted"]  # None: the trace ran out first (a slow, loaded box)
        losses = [(round(e["lost_ms"] - ready_ms), e["reason"], e["attempts"]) for e in s["reconnects"]]
        assert len(s["sessions"]) == 2 and len(s["reconnects"]) == 1, (n, s["sessions"], losses, log.read_text()[-800:])
        assert s["sessions"][0] != s["sessions"][1]
        back = s["reconnects"][0]
        assert back["back_ms"] is not None, back
        new = max((f.session for f in result.frames), default=-1)
        shown = [f.shown_ms for f in result.frames if f.session == new]
        assert shown and new > 0, f"headset {n}: no frame of its new session shown"
        first_ms = min(shown)
        ways_back.append((back["tried_ms"] - ready_ms, first_ms - ready_ms))
        print(
            f"{n}: {back['attempts']}, {back['tried_ms'] - ready_ms:+.0f} / {back['back_ms'] - ready_ms:+.0f} / "
            f"{first_ms - ready_ms:+.0f}, {len(shown)}"
        )
        # and it streamed on to the end, from the poses the trace went on with: frames still coming in the last 2 s,
        # at least one a second (the server's rate is FPS: a loaded box gives less), the new session's rendered from
        # poses measured after the attempt that opened it (none is sent while no session is up) and moving on
        end_ms = s["clock"]["client_start_ms"] + s["duration_s"] * 1000.0  # ended by stop(): when it was
        record_bound(request.node.nodeid, "last_frame_before_end_ms", end_ms - max(shown), 2000.0, "max")
        record_bound(request.node.nodeid, "new_session_fps", len(shown) / ((end_ms - first_ms) / 1000.0), 1.0, "min")
        assert max(shown) > end_ms - 2000.0, (max(shown), end_ms)
        assert len(shown) >= (end_ms - first_ms) / 1000.0, (len(shown), end_ms - first_ms)
        poses_ms = [f.pose_t_ms for f in result.frames if f.session == new and f.pose_t_ms is not None]
        assert poses_ms and min(poses_ms) >= back["tried_ms"], (min(poses_ms, default=None), back)
        assert max(poses_ms) > min(poses_ms), poses_ms
        assert s["frames_out_of_order"] == 0
    tried_s = max(t for t, _ in ways_back) / 1000.0
    first_s = max(f for _, f in ways_back) / 1000.0
    print(f"/readyz to the last attempt begun {tried_s:.2f} s (bound {ATTEMPT_BY_S:.2f} s)")
    print(f"/readyz to the last headset streaming {first_s:.2f} s (bound {ATTEMPT_BY_S + SETUP_WITHIN_S:.2f} s)")
    record_bound(request.node.nodeid, "attempt_after_readyz_s", tried_s, ATTEMPT_BY_S, "max")
    record_bound(request.node.nodeid, "first_frame_after_readyz_s", first_s, ATTEMPT_BY_S + SETUP_WITHIN_S, "max")
    assert tried_s <= ATTEMPT_BY_S, ways_back
    assert first_s <= ATTEMPT_BY_S + SETUP_WITHIN_S, ways_back
