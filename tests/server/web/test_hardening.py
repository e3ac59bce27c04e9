"""The server against bad headers, foreign origins, static-file tricks, silent or vanished clients, and renderers
that fail or hang: every case is answered (400/401/403/404 or a protocol error), and the session's slot is free
within 5 s. Real app on 127.0.0.1, real aiohttp clients, a real client process killed with SIGKILL."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import aiohttp
import pytest
from server_testkit import Peer, running_server
from timed_bounds import record_bound

from server.asset.default import default_asset_path
from server.config import ServerConfig
from server.render.worker import DefaultRendererFactory
from server.session.pose_history import PoseHistory
from server.session.rate_limit import RateLimiter, Verdict

pytestmark = pytest.mark.timeout(180)
SMALL = {"width": 160, "height": 120}


def run(coro):
    return asyncio.run(coro)


async def raw_request(url: str, request: bytes) -> bytes:
    """Send ``request`` as it is (bytes no HTTP client would send) and return the status line and headers."""
    host, port = url.removeprefix("http://").split(":")
    reader, writer = await asyncio.open_connection(host, int(port))
    writer.write(request)
    await writer.drain()
    head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), 10)
    writer.close()
    return head


async def wait_sessions(state, count: int, within_s: float) -> float:
    """Seconds until the app holds ``count`` sessions (fails after ``within_s``)."""
    t0 = time.monotonic()
    while len(state.sessions) != count:
        if time.monotonic() - t0 > within_s:
            raise AssertionError(f"{len(state.sessions)} sessions still open after {within_s} s (want {count})")
        await asyncio.sleep(0.05)
    return time.monotonic() - t0


# ---- headers, origins, static files ----------------------------------------------------------------------


def test_a_token_header_that_is_not_utf8_is_refused_not_an_error():
    async def main():
        async with running_server(ServerConfig(token="secret")) as (url, _):
            for header in (b"Authorization: Bearer \xff\xfe\xfd", b"Authorization: \xc3\x28"):
                head = await raw_request(url, b"GET /metrics HTTP/1.1\r\nHost: x\r\n" + header + b"\r\n\r\n")
                assert head.startswith(b"HTTP/1.1 401"), head
            head = await raw_request(url, b"GET /ws?token=%FF%FE HTTP/1.1\r\nHost: x\r\n\r\n")
            assert head.startswith(b"HTTP/1.1 401"), head

    run(main())


def test_metrics_may_have_its_own_token():
    async def main():
        async with running_server(ServerConfig(token="session", metrics_token="scrape")) as (url, _):
            async with aiohttp.ClientSession() as http:
                for token, status in (("scrape", 200), ("session", 401), (None, 401)):
                    headers = {"Authorization": f"Bearer {token}"} if token else {}
                    async with http.get(url + "/metrics", headers=headers) as r:
                        assert r.status == status, (token, r.status)

    run(main())


def test_ws_origin_allow_list():
    async def main():
        config = ServerConfig(allowed_origins=("https://app.example",))
        async with running_server(config) as (url, _):
            port = url.rsplit(":", 1)[1]
            async with aiohttp.ClientSession() as http:
                for origin, ok in (
                    (None, True),  # not a browser
                    (f"http://127.0.0.1:{port}", True),  # the server's own page
                    ("https://app.example", True),  # configured
                    ("https://evil.example", False),
                    (f"http://127.0.0.1:{int(port) + 1}", False),  # another port is another origin
                    ("null", False),  # a sandboxed or file:// page
                ):
                    headers = {"Origin": origin} if origin else {}
                    try:
                        ws = await http.ws_connect(url + "/ws", headers=headers)
                    except aiohttp.WSServerHandshakeError as exc:
                        assert not ok and exc.status == 403, (origin, exc.status)
                    else:
                        assert ok, origin
                        await ws.close()

    run(main())


def test_static_files_are_only_the_client(tmp_path: Path):
    client = tmp_path / "client"
    (client / "js").mkdir(parents=True)
    (client / "index.html").write_text("<!doctype html><title>client</title>")
    (client / "js" / "main.js").write_text("export {};")
    (client / "js" / ".hidden.js").write_text("secret")
    (client / ".env").write_text("TOKEN=secret")
    (client / "package.json").write_text("{}")
    secret = tmp_path / "secret.txt"
    secret.write_text("outside the root")
    (client / "js" / "link.js").symlink_to(secret)

    async def main():
        async with running_server(ServerConfig(static_dir=client)) as (url, _):
            async with aiohttp.ClientSession() as http:
                for path, status in (
                    ("/", 200),
                    ("/js/main.js", 200),
                    ("/js/link.js", 404),  # a symlink out of the root
                    ("/js/.hidden.js", 404),
                    ("/.env", 404),
                    ("/package.json", 404),  # not a file the page loads
                    ("/js/%2e%2e/.env", 404),
                    ("/js/../package.json", 404),
                ):
                    async with http.get(url + path) as r:
                        body = await r.read()
                        assert r.status == status, (path, r.status, body[:80])
                        assert b"secret" not in body and b"outside the root" not in body
                        assert r.headers.get("Referrer-Policy") == "no-referrer"

    run(main())


# ---- deadlines and vanished clients ----------------------------------------------------------------------


def test_a_socket_that_never_says_hello_is_closed():
    async def main():
        async with running_server(ServerConfig(hello_timeout_s=0.5, max_sessions=1)) as (url, state):
            idle = Peer(url)
            await idle.connect()
            error = (await idle.wait_for("error", timeout_s=5))[0]
            assert error["code"] == "timeout" and "hello" in error["reason"]
            await wait_sessions(state, 0, 5)
            other = Peer(url)  # the one slot is free again
            await other.connect()
            assert (await other.hello(**SMALL))["type"] == "welcome"
            await idle.close()
            await other.close()

    run(main())


def test_a_silent_client_loses_its_session(request: pytest.FixtureRequest):
    async def main():
        config = ServerConfig(idle_timeout_s=1.5, ping_interval_s=0.5)
        async with running_server(config) as (url, state):
            peer = Peer(url, answer_pongs=False)
            await peer.connect()
            await peer.hello(**SMALL)
            assert len(state.sessions) == 1
            freed_s = await wait_sessions(state, 0, 30)  # measured past the bound, so that a slow run is recorded
            record_bound(request.node.nodeid, "slot_freed_s", freed_s, 5.0, "max")
            assert freed_s < 5
            await peer.close()

    run(main())


def test_a_client_killed_with_sigkill_frees_its_slot_within_5_s(tmp_path: Path, request: pytest.FixtureRequest):
    client = tmp_path / "client.py"
    client.write_text(
        "import asyncio, json, sys, aiohttp\n"
        "async def main():\n"
        "    async with aiohttp.ClientSession() as http:\n"
        "        ws = await http.ws_connect(sys.argv[1] + '/ws')\n"
        "        await ws.send_str(json.dumps({'type': 'hello', 'version': 1, 'width': 160, 'height': 120}))\n"
        "        print((await ws.receive()).data[:20], flush=True)\n"
        "        await asyncio.sleep(600)\n"
        "asyncio.run(main())\n"
    )

    async def main():
        async with running_server(ServerConfig(max_sessions=1)) as (url, state):
            proc = await asyncio.create_subprocess_exec(sys.executable, str(client), url, stdout=subprocess.PIPE)
            try:
                line = await asyncio.wait_for(proc.stdout.readline(), 30)
                assert b"welcome" in line, line
                assert len(state.sessions) == 1
                os.kill(proc.pid, signal.SIGKILL)
                freed_s = await wait_sessions(state, 0, 30)
                record_bound(request.node.nodeid, "slot_freed_s", freed_s, 5.0, "max")
                assert freed_s < 5
            finally:
                with contextlib.suppress(ProcessLookupError):
                    proc.kill()
                await proc.wait()

    run(main())


# ---- renderers that fail or hang -------------------------------------------------------------------------


class _FaultyRenderer:
    """The real renderer with a fault injected: at start, after ``fail_after`` frames, at close, or a hang at
    close (the test's stand-in for a driver that never returns)."""

    def __init__(self, fault: str) -> None:
        if fault == "start":
            raise RuntimeError("injected: no GL context")
        self.fault = fault
        self.real = DefaultRendererFactory(default_asset_path())()
        self.frames = 0
        self.backend_name = self.real.backend_name
        self.gl_renderer = self.real.gl_renderer

    def render(self, *args, **kwargs):
        self.frames += 1
        if self.fault == "mid" and self.frames > 5:
            raise RuntimeError("injected: the GPU went away")
        return self.real.render(*args, **kwargs)

    def close(self) -> None:
        self.real.close()
        if self.fault == "close":
            raise RuntimeError("injected: close failed")
        if self.fault == "hang":
            time.sleep(30)


@pytest.mark.parametrize("fault", ["start", "mid", "close", "hang"])
def test_renderer_faults_end_the_session_and_free_the_slot(fault, request: pytest.FixtureRequest):
    async def main():
        config = ServerConfig(max_sessions=1, fps=15)
        async with running_server(config, renderer_factory=lambda: _FaultyRenderer(fault)) as (url, state):
            peer = Peer(url)
            await peer.connect()
            if fault == "start":
                error = await peer.error_after({"type": "hello", "version": 1, **SMALL})
                assert error["code"] == "unavailable" and "renderer" in error["reason"]
            else:
                await peer.hello(**SMALL)
                await peer.start_video()
                if fault == "mid":
                    error = (await peer.wait_for("error", timeout_s=20))[0]
                    assert error["code"] == "unavailable" and "rendering failed" in error["reason"]
                else:
                    await peer.wait_frames(3)
                    await peer.close()  # the client leaves; the renderer's close fails or hangs
            t = await wait_sessions(state, 0, 30)
            record_bound(request.node.nodeid, "slot_freed_s", t, 5.0, "max")
            assert t < 5
            again = Peer(url)
            await again.connect()
            if fault != "start":
                assert (await again.hello(**SMALL))["type"] == "welcome"
            await again.close()
            await peer.close()

    run(main())


# ---- bounded inputs --------------------------------------------------------------------------------------


def test_huge_numbers_and_control_characters_are_answered_and_the_session_goes_on():
    async def main():
        async with running_server() as (url, state):
            peer = Peer(url)
            await peer.connect()
            welcome = await peer.hello(client="evil\nclient\x1b[31m\u202e", **SMALL)
            (session,) = state.sessions
            assert session.hello.client == "evilclient[31m"  # nothing that could forge a log line
            for number in ("1" * 5000, "1." + "0" * 5000, "1e" + "9" * 100):
                pose = '{"type": "pose", "seq": 1, "t_ms": N, "position": [0, 0, 0], "orientation": [0, 0, 0, 1]}'
                pose = pose.replace("N", number)
                error = await peer.error_after(pose)
                assert error["code"] in ("not_json", "bad_field"), error
            ok = {"type": "ping", "id": 5}
            await peer.send(ok)
            pong = await peer.wait_for("pong")
            assert pong[-1]["id"] == 5 and welcome["session"] == session.id
            await peer.close()

    run(main())


def test_the_byte_budget_refuses_large_fast_messages():
    clock = [0.0]
    limiter = RateLimiter(1000, 5000, lambda: clock[0], bytes_per_s=10_000, max_message_bytes=4_000)
    verdicts = [limiter.check(4_000) for _ in range(4)]  # 12 KB at once against a 10 KB budget
    assert verdicts[:2] == [Verdict.ACCEPT, Verdict.ACCEPT] and verdicts[2] is Verdict.REFUSE
    assert limiter.last_refusal == "bytes"
    clock[0] += 1.0
    assert limiter.check(4_000) is Verdict.ACCEPT  # refilled


def test_the_pose_history_is_capped_by_count():
    history = PoseHistory(span_ms=5000.0, max_poses=100)
    for i in range(10_000):
        history.add(i * 1e-6, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))  # a microsecond apart: time alone keeps all
    assert len(history) == 100 and history.newest_ms == pytest.approx(9999e-6)


def test_the_defaults_admit_a_120_hz_headset():
    config = ServerConfig()
    pose = json.dumps({"type": "pose", "seq": 10**9, "t_ms": 1.0e9, "position": [1.0] * 3, "orientation": [0.5] * 4})
    per_s = 120 * 2 + 1  # a pose and a shown report per display frame, a pong
    assert config.max_messages_per_s >= 1.5 * per_s
    assert config.max_bytes_per_s >= 1.5 * per_s * len(pose)


def test_readiness_follows_capacity_and_drain():
    from server.web.app import drain

    async def main():
        async with running_server(ServerConfig(max_sessions=1)) as (url, state):
            async with aiohttp.ClientSession() as http:

                async def ready() -> tuple[int, str]:
                    async with http.get(url + "/readyz") as r:
                        return r.status, (await r.json())["status"]

                assert await ready() == (200, "ready")
                peer = Peer(url)
                await peer.connect()
                await peer.hello(**SMALL)
                assert await ready() == (503, "full")
                await drain(state, 5.0)
                assert peer.ws.close_code == 1012  # asked to move
                assert not state.sessions and await ready() == (503, "draining")
                with pytest.raises(aiohttp.WSServerHandshakeError) as refused:
                    await http.ws_connect(url + "/ws")
                assert refused.value.status == 503
                await peer.close()

    run(main())
