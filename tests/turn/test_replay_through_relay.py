"""`vvcast replay --relay-only` gets the video through coturn with the credential that the server minted for its
session and handed out in `welcome`: the render server on 127.0.0.2 (the relay's one allowed peer), coturn on
127.0.0.1 configured by the TURN image's entrypoint (tests/turn/conftest.py), the replay client allowed only
relayed ICE candidates."""

from __future__ import annotations

import asyncio
import json
import re
import sys
import time
from pathlib import Path

import pytest
from aiohttp import web
from coturn_testkit import RENDER_SERVER_IP, Coturn
from timed_bounds import record_bound

from server.config import IceServer, ServerConfig
from server.web.app import create_app

pytestmark = [pytest.mark.slow, pytest.mark.timeout(120)]


async def _serve_and_replay(config: ServerConfig, replay_args: list[str]) -> tuple[int, str]:
    """The server in this process on 127.0.0.2, `python -m server.cli replay` against it in another."""
    runner = web.AppRunner(create_app(config), access_log=None)
    await runner.setup()
    site = web.TCPSite(runner, RENDER_SERVER_IP, 0)
    await site.start()
    port = runner.addresses[0][1]
    try:
        proc = await asyncio.create_subprocess_exec(
            sys.executable,
            "-m",
            "server.cli",
            "replay",
            *replay_args,
            "--url",
            f"http://{RENDER_SERVER_IP}:{port}",
            stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.STDOUT,
        )
        try:
            out, _ = await asyncio.wait_for(proc.communicate(), 90)
        except TimeoutError:
            proc.kill()
            await proc.wait()
            raise
        return proc.returncode or 0, out.decode(errors="replace")
    finally:
        await runner.cleanup()


def test_replay_gets_frames_through_the_relay_with_its_sessions_credential(
    coturn: Coturn, hololens_dir: Path, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    secret_file = tmp_path / "turn-secret"
    secret_file.write_text(coturn.secret.decode())
    config = ServerConfig(
        host=RENDER_SERVER_IP,
        port=0,
        ice_servers=(IceServer((f"turn:127.0.0.1:{coturn.port}?transport=udp",)),),
        turn_secret_file=secret_file,
        turn_ttl_s=600,
    )
    out_json = tmp_path / "replay.json"
    trace = str(hololens_dir / "1.csv")
    args = [trace, "--duration", "4", "--relay-only", "--json", str(out_json), "--connect-timeout", "30"]
    started = time.time()
    rc, output = asyncio.run(_serve_and_replay(config, args))
    assert rc == 0, output
    summary = json.loads(out_json.read_text())["summary"]
    assert summary["aborted"] is None and summary["server_errors"] == {}, summary
    # video came through the relay (none comes without it): 4 s at 30 fps less the relayed connection's start-up, which
    # a loaded box makes long, so the bound asks for a sixth of them: this checks the path, not its speed
    record_bound(request.node.nodeid, "frames_received_total", summary["frames_received_total"], 20.0, "min")
    record_bound(request.node.nodeid, "frames_measured", summary["frames_measured"], 10.0, "min")
    assert summary["frames_received_total"] >= 20, summary
    assert summary["frames_measured"] >= 10, summary

    # coturn saw this session's minted username, relayed to 127.0.0.2 only, and carried the video (it logs an
    # allocation's usage when the allocation is deleted, just after the replay ends)
    session = summary["session"]
    # "peer usage": what the allocation received from its peers, i.e. the server's video
    user = re.compile(r"peer usage: realm=<vvcast>, username=<(\d+):" + re.escape(session) + r">, rp=\d+, rb=(\d+)")
    # The session has more than one allocation under its username (the server's own peer connection allocates one
    # too, and relays nothing: the replay's relayed candidates reach the server's host candidate), and coturn logs
    # each as it is deleted, in no set order: wait for the one that carried the video, not just the first.
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        log = coturn.log()
        usage = [(int(m.group(1)), int(m.group(2))) for m in user.finditer(log)]
        if any(rb > 100_000 for _, rb in usage):
            break
        time.sleep(0.2)
    assert usage, f"coturn logged no usage for session {session}:\n{log[-3000:]}"
    (expiry,) = {expiry for expiry, _ in usage}
    assert expiry == int(summary_expiry(log, session)) and started + 600 - 2 <= expiry <= time.time() + 600
    print(f"session {session}: {summary['frames_received_total']} frames, {summary['fps']:.1f} fps; relayed {usage}")
    assert max(rb for _, rb in usage) > 100_000, f"bytes relayed from the render server: {usage}"
    assert re.search(rf"session \d+: peer {re.escape(RENDER_SERVER_IP)}:\d+ lifetime updated", log)


def summary_expiry(log: str, session: str) -> str:
    """The expiry in the username coturn accepted for ``session`` (one username per session)."""
    (expiry,) = set(re.findall(r"new, realm=<vvcast>, username=<(\d+):" + re.escape(session) + ">", log))
    return expiry


def test_relay_only_without_turn_in_welcome_says_so(hololens_dir: Path) -> None:
    config = ServerConfig(host=RENDER_SERVER_IP, port=0)
    args = [str(hololens_dir / "1.csv"), "--duration", "1", "--relay-only"]
    rc, output = asyncio.run(_serve_and_replay(config, args))
    assert rc == 3 and "relay only: the server's welcome names no TURN server" in output, output
