"""A server restarted under 8 connected fake headsets: `vvcast serve` as a real process on 127.0.0.1, stopped with
SIGTERM and started again on the same port; every `vvcast replay --reconnect` session (real aiortc, real renders)
comes back in a new session within 10 s and the trace goes on."""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from headset import ReplayConfig, ReplaySession
from predictor.traces.loader import load_trace
from predictor.traces.sampling import interpolate

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]
CLIENTS = 8


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve(port: int, log: Path) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--fps", "10", "--max-sessions", "8"]
    return subprocess.Popen(
        cmd, stdout=log.open("ab"), stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"}
    )


async def _healthy(port: int, within_s: float) -> None:
    import aiohttp

    deadline = time.monotonic() + within_s
    async with aiohttp.ClientSession() as http:
        while time.monotonic() < deadline:
            with contextlib.suppress(aiohttp.ClientError, OSError):
                async with http.get(f"http://127.0.0.1:{port}/healthz") as r:
                    if r.status == 200:
                        return
            await asyncio.sleep(0.1)
    raise AssertionError(f"the server on port {port} did not come up within {within_s} s")


def test_eight_replays_come_back_after_a_server_restart(hololens_dir: Path, tmp_path: Path):
    trace = load_trace(hololens_dir / "1.csv")
    port = _free_port()
    log = tmp_path / "serve.log"

    async def main():
        server = _serve(port, log)
        try:
            await _healthy(port, 60)
            config = ReplayConfig(
                url=f"http://127.0.0.1:{port}", duration_s=24.0, width=320, height=240, warmup_s=0.5, reconnect=True
            )
            replays = [
                asyncio.ensure_future(ReplaySession(trace, config, lambda t: interpolate(trace, t)).run())
                for _ in range(CLIENTS)
            ]
            await asyncio.sleep(8.0)
            restart_ms = time.monotonic() * 1000.0
            server.send_signal(signal.SIGTERM)
            await asyncio.to_thread(server.wait, 30)
            down_ms = time.monotonic() * 1000.0
            print(f"server stopped in {down_ms - restart_ms:.0f} ms")
            server = _serve(port, log)
            await _healthy(port, 60)
            up_ms = time.monotonic() * 1000.0
            results = await asyncio.gather(*replays)
            return restart_ms, up_ms, results
        finally:
            server.send_signal(signal.SIGTERM)
            with contextlib.suppress(subprocess.TimeoutExpired):
                server.wait(30)
            server.kill()

    restart_ms, up_ms, results = asyncio.run(main())
    print(f"server down and up again in {up_ms - restart_ms:.0f} ms")
    for result in results:
        s = result.summary
        assert not s["aborted"], s["aborted"]
        assert len(s["sessions"]) == 2 and len(s["reconnects"]) == 1, (
            s["sessions"],
            s["reconnects"],
            log.read_text()[-3000:],
        )
        # streaming again: the first frame of the new session within 10 s of the restart
        second = [f.shown_ms for f in result.frames if f.session == max(f.session for f in result.frames)]
        assert second and min(second) - restart_ms < 10_000, (
            min(second) - restart_ms,
            up_ms - restart_ms,
            s["reconnects"],
        )
        assert s["max_gap_ms"] < 10_000 and s["frames_out_of_order"] == 0
        assert len(second) > 50  # and it went on streaming (about 14 s at 10 fps remain)
