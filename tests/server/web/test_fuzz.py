"""Fuzzing the protocol: hypothesis against the parser, then 10,000 mutated messages over live sockets while
another session streams. Every message is either accepted or answered with an ``error`` (or, for the few that end
a session by design, a clean close); the server stays healthy, logs no traceback, and the other session's frames
keep coming."""

from __future__ import annotations

import asyncio
import json
import logging
import random
import time
from typing import Any

import aiohttp
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from server_testkit import Peer, running_server
from timed_bounds import record_bound

from server import protocol as p
from server.config import ServerConfig

pytestmark = pytest.mark.timeout(300)

TEMPLATES: list[dict[str, Any]] = [
    {"type": "hello", "version": 1, "client": "fuzz", "convention": "unity", "width": 160, "height": 120},
    {"type": "pose", "seq": 1, "t_ms": 1000.0, "position": [0.0, 1.6, 0.0], "orientation": [0.0, 0.0, 0.0, 1.0]},
    {"type": "shown", "frame": 3, "t_ms": 1000.0},
    {"type": "pong", "id": 1, "server_ms": 1.0, "client_ms": 2.0},
    {"type": "ping", "id": 1, "client_ms": 2.0},
    {"type": "set_predictor", "name": "baseline"},
    {"type": "set_lookahead", "lat_ms": 40},
    {"type": "offer", "sdp": "v=0\r\no=- 0 0 IN IP4 127.0.0.1\r\ns=-\r\nt=0 0\r\n"},
    {
        "type": "hello",
        "version": 1,
        "convention": "webxr",
        "width": 320,
        "height": 120,
        "views": [{"vfov_deg": 90, "eye_offset_m": [-0.03, 0, 0]}, {"projection": [1] * 16}],
    },
]

json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=20),
    lambda children: st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=8), children, max_size=5),
    max_leaves=20,
)


@settings(max_examples=1500, deadline=None)
@given(
    base=st.sampled_from(TEMPLATES),
    changes=st.dictionaries(
        st.sampled_from(
            [
                "type",
                "version",
                "seq",
                "t_ms",
                "position",
                "orientation",
                "frame",
                "id",
                "client_ms",
                "name",
                "lat_ms",
                "sdp",
                "width",
                "height",
                "views",
                "origin_m",
                "codec",
                "client",
                "extra",
            ]
        ),
        json_values,
        max_size=4,
    ),
)
def test_the_parser_returns_a_message_or_a_protocol_error(base, changes):
    obj = {**base, **changes}
    try:
        msg = p.parse_client_message(json.dumps(obj))
    except p.ProtocolError as err:
        assert err.code and err.reason and len(err.reason) < 2000
        return
    assert p.parse_client_message(json.dumps(msg.to_json())) == msg  # what it accepts, it can say again


@settings(max_examples=500, deadline=None)
@given(st.text(max_size=300) | st.binary(max_size=300))
def test_any_text_is_a_message_or_a_protocol_error(data):
    try:
        p.parse_client_message(data)
    except p.ProtocolError:
        pass


# ---- over live sockets -----------------------------------------------------------------------------------

WEIRD: list[Any] = [
    None,
    True,
    0,
    -1,
    2**63,
    10**30,
    1e308,
    -1e-308,
    "",
    "x" * 300,
    [],
    {},
    [None] * 3,
    "\u202e\n",
    {"a": [1, {"b": None}]},
    [0.0, 0.0],
    [1, 2, 3, 4, 5],
    0.5,
    "NaN",
]


def mutate(rng: random.Random) -> str | bytes:
    """One message: a valid template with one to three mutations, or raw text that is not quite JSON."""
    roll = rng.random()
    if roll < 0.03:
        return bytes(rng.randrange(256) for _ in range(rng.randrange(1, 64)))
    if roll < 0.06:
        return "[" * rng.choice([10, 5000]) + "]" * 3
    obj = json.loads(json.dumps(rng.choice(TEMPLATES)))
    for _ in range(rng.randint(1, 3)):
        action = rng.random()
        keys = list(obj)
        if action < 0.3 and keys:
            obj.pop(rng.choice(keys))
        elif action < 0.7 and keys:
            obj[rng.choice(keys)] = rng.choice(WEIRD)
        elif action < 0.8:
            obj["type"] = rng.choice(["hello", "pose", "Pose", "", "frame", "welcome", "x" * 100])
        elif action < 0.9:
            obj[rng.choice(["extra", "seq", "t_ms"])] = rng.choice(WEIRD)
        else:
            obj["position"] = [rng.uniform(-1e6, 1e6) for _ in range(3)]
    text = json.dumps(obj)
    if rng.random() < 0.08:
        text = text[: rng.randrange(len(text))]  # cut off mid-message
    if rng.random() < 0.02:
        text = text + " " * 70000  # over max_message_bytes
    return text


#: the closes docs/protocol.md gives, by code and the start of the reason: a refused hello (1008), a message over the
#: WebSocket layer's size limit (1009), a peer connection that failed (1001; the fuzzer's offers have no media and
#: never connect, so the session ends a while after its offer, whatever message is then in flight)
DOCUMENTED_CLOSES = {1008: "", 1009: "", 1001: "peer connection "}


class Fuzzer:
    """Sends messages one at a time, each followed by a ping barrier: the server answers in order, so whatever
    error a message earned arrives before the barrier's pong. Each message is counted once, by what it was (refused
    by the parser offline, or not) and what came of it (an error, no error, or the socket closed, by code)."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.http = aiohttp.ClientSession()
        self.ws: aiohttp.ClientWebSocketResponse | None = None
        self.barrier = 10**6
        self.sent = 0
        self.refused = 0  # refused offline
        self.answered = 0  # refused, and an error came before the barrier
        self.accepted = 0  # not refused offline, and the session went on (with or without an error)
        self.closed: dict[tuple[bool, int | None, str], int] = {}  # (refused offline, code, reason) -> messages
        # close code -> messages that found the socket already closed by the server (its close frame unread)
        self.send_failed: dict[int | None, int] = {}

    async def _open(self) -> None:
        self.ws = await self.http.ws_connect(self.url + "/ws")
        await self.ws.send_str(json.dumps(TEMPLATES[0]))
        while True:
            msg = await asyncio.wait_for(self.ws.receive(), 20)
            assert msg.type == aiohttp.WSMsgType.TEXT, msg
            if json.loads(msg.data)["type"] == "welcome":
                return

    async def send(self, data: str | bytes) -> None:
        if self.ws is None or self.ws.closed:
            await self._open()
        assert self.ws is not None
        refused = _refused_offline(data)
        self.sent += 1
        self.refused += refused
        self.barrier += 1
        try:
            await (self.ws.send_bytes(data) if isinstance(data, bytes) else self.ws.send_str(data))
            await self.ws.send_str(json.dumps({"type": "ping", "id": self.barrier}))
        except ConnectionError:
            code = self.ws.close_code
            self.send_failed[code] = self.send_failed.get(code, 0) + 1
            self.ws = None
            return
        errors = []
        while True:
            msg = await asyncio.wait_for(self.ws.receive(), 20)
            if msg.type in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED, aiohttp.WSMsgType.CLOSING):
                reason = msg.extra if msg.type == aiohttp.WSMsgType.CLOSE and isinstance(msg.extra, str) else ""
                key = (refused, self.ws.close_code, reason)
                self.closed[key] = self.closed.get(key, 0) + 1
                self.ws = None
                return
            assert msg.type == aiohttp.WSMsgType.TEXT, msg
            reply = json.loads(msg.data)
            if reply["type"] == "error":
                assert reply["code"] != "unavailable", reply  # "internal error": a bug, not bad input
                errors.append(reply)
            elif reply["type"] == "pong" and reply["id"] == self.barrier:
                break
        if refused:
            assert errors, f"{data[:200]!r} was refused offline but got no error"
            self.answered += 1
        else:
            self.accepted += 1

    async def close(self) -> None:
        if self.ws is not None:
            await self.ws.close()
        await self.http.close()


def _refused_offline(data: str | bytes) -> bool:
    try:
        p.parse_client_message(data, p.MessageLimits())
    except p.ProtocolError:
        return True
    return False


FPS = 15  # the streaming session's asked rate


def test_ten_thousand_mutated_messages_over_live_sockets(caplog, request: pytest.FixtureRequest):
    caplog.set_level(logging.INFO)
    config = ServerConfig(fps=FPS, max_messages_per_s=100_000, max_bytes_per_s=10**9, flood_close_per_s=100_000)

    async def main():
        async with running_server(config) as (url, state):
            victim = Peer(url)
            await victim.connect()
            await victim.hello(width=160, height=120)
            await victim.start_video()
            await victim.wait_frames(15, timeout_s=30)
            fuzzer = Fuzzer(url)
            rng = random.Random(20261218)
            t0, frames0 = time.monotonic(), len(victim.frames)
            slowest_gap_s = 0.0
            last_n, last_t = frames0, t0
            for i in range(10_000):
                await fuzzer.send(mutate(rng))
                if i % 200 == 0:
                    now = time.monotonic()
                    if len(victim.frames) == last_n:
                        slowest_gap_s = max(slowest_gap_s, now - last_t)
                    else:
                        last_n, last_t = len(victim.frames), now
            elapsed = time.monotonic() - t0
            fps = (len(victim.frames) - frames0) / elapsed
            await fuzzer.close()
            async with aiohttp.ClientSession() as http, http.get(url + "/healthz") as r:
                assert r.status == 200 and (await r.json())["status"] == "ok"
            assert victim.ws is not None and not victim.ws.closed
            await victim.close()
            return fuzzer, fps, slowest_gap_s, elapsed

    fuzzer, fps, gap_s, elapsed = asyncio.run(main())
    counts = (fuzzer.sent, fuzzer.refused, fuzzer.answered, fuzzer.accepted, fuzzer.closed, fuzzer.send_failed)
    # a message that found the socket closed (the close raced it) still found it closed with a documented code
    assert fuzzer.sent == 10_000 and all(code in DOCUMENTED_CLOSES for code in fuzzer.send_failed), counts
    # every close the fuzzer read came with a code and reason docs/protocol.md gives (send() asserts that each refused
    # message the session went on after was answered with an error)
    assert all(
        code in DOCUMENTED_CLOSES and reason.startswith(DOCUMENTED_CLOSES[code]) for _, code, reason in fuzzer.closed
    ), counts
    assert sum(fuzzer.send_failed.values()) <= sum(fuzzer.closed.values()), counts  # that race is the rare case
    assert fuzzer.answered + fuzzer.accepted + sum(fuzzer.closed.values()) + sum(fuzzer.send_failed.values()) == (
        fuzzer.sent
    ), counts  # each message counted once
    assert fuzzer.answered > 5_000, counts
    tracebacks = [r for r in caplog.records if r.exc_info and r.name.startswith("vvcast")]
    assert not tracebacks, tracebacks[0].getMessage()
    # the streaming session kept streaming: no stall while the fuzzer's messages were handled, and at least 40 % of
    # the asked rate (loopback, 160x120; 2x under the slowest fresh-clone run's 14.1 fps). Not the rate itself: a
    # loaded box's renders and encodes set that, and a bound near it is what a slower box misses with nothing
    # starved; a fuzzed socket holding the event loop is the gap
    record_bound(request.node.nodeid, "victim_fps", fps, 0.4 * FPS, "min")
    record_bound(request.node.nodeid, "victim_gap_s", gap_s, 1.0, "max")
    assert fps >= 0.4 * FPS and gap_s < 1.0, (fps, gap_s, elapsed)
