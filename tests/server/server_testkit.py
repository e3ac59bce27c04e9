"""A real aiortc client peer for the server tests: WebSocket + RTCPeerConnection, frames' tags decoded as they
arrive, messages collected by type. Written here (not headset/) so tests can send anything, bad input
included, and report `shown` exactly as they choose."""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from collections import defaultdict
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from typing import Any

import aiohttp
from aiohttp import web
from aiortc import RTCConfiguration, RTCPeerConnection, RTCRtpReceiver, RTCSessionDescription
from aiortc.mediastreams import MediaStreamError

from server.config import ServerConfig
from server.protocol import frametag
from server.stream.process_setup import configure_process
from server.web.app import STATE, create_app

CLIENT_CLOCK_OFFSET_MS = 50_000.0  # the test client's clock runs this far ahead of time.monotonic()


def client_ms() -> float:
    return time.monotonic() * 1000.0 + CLIENT_CLOCK_OFFSET_MS


@dataclass
class ReceivedFrame:
    number: int | None
    t_ms: float  # client clock when decoded
    shape: tuple[int, ...]


@dataclass
class Peer:
    url: str  # http://127.0.0.1:PORT
    token: str | None = None
    http: aiohttp.ClientSession | None = None
    ws: aiohttp.ClientWebSocketResponse | None = None
    pc: RTCPeerConnection | None = None
    messages: dict[str, list[dict[str, Any]]] = field(default_factory=lambda: defaultdict(list))
    frames: list[ReceivedFrame] = field(default_factory=list)
    closed_code: int | None = None
    answer_pongs: bool = True
    last_rgb: Any = None  # the newest decoded picture, (H, W, 3) uint8
    keep_pictures: bool = False  # keep every decoded picture by its tag number in `pictures`
    pictures: dict[int, Any] = field(default_factory=dict)
    channels: dict[str, Any] = field(default_factory=dict)  # data channels opened in start_video, by label
    _tasks: list[asyncio.Task[Any]] = field(default_factory=list)
    _events: dict[str, asyncio.Event] = field(default_factory=lambda: defaultdict(asyncio.Event))

    async def connect(self) -> None:
        self.http = aiohttp.ClientSession()
        params = {"token": self.token} if self.token else None
        self.ws = await self.http.ws_connect(self.url + "/ws", params=params)
        self._tasks.append(asyncio.ensure_future(self._read()))

    async def _read(self) -> None:
        assert self.ws is not None
        async for msg in self.ws:
            if msg.type != aiohttp.WSMsgType.TEXT:
                break
            data = json.loads(msg.data)
            kind = data.get("type", "?")
            self.messages[kind].append(data)
            self._events[kind].set()
            if kind == "ping" and self.answer_pongs:
                await self.send(
                    {
                        "type": "pong",
                        "id": data["id"],
                        "server_ms": data["server_ms"],
                        "client_ms": client_ms(),
                    }
                )
        self.closed_code = self.ws.close_code

    async def send(self, message: dict[str, Any] | str) -> None:
        assert self.ws is not None
        await self.ws.send_str(message if isinstance(message, str) else json.dumps(message))

    async def wait_for(self, kind: str, count: int = 1, timeout_s: float = 10.0) -> list[dict[str, Any]]:
        deadline = time.monotonic() + timeout_s
        while len(self.messages[kind]) < count:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(
                    f"{count} {kind!r} message(s) did not arrive in {timeout_s} s "
                    f"(got {dict((k, len(v)) for k, v in self.messages.items())})"
                )
            self._events[kind].clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._events[kind].wait(), min(left, 0.5))
        return self.messages[kind]

    async def error_after(self, message: dict[str, Any] | str, timeout_s: float = 5.0) -> dict[str, Any]:
        """Send ``message`` and return the next error it got."""
        before = len(self.messages["error"])
        await self.send(message)
        errors = await self.wait_for("error", before + 1, timeout_s)
        return errors[before]

    async def hello(self, **fields: Any) -> dict[str, Any]:
        message = {
            "type": "hello",
            "version": 1,
            "client": "test",
            "convention": "unity",
            "width": 320,
            "height": 240,
            "codec": "vp8",
        }
        message.update(fields)
        await self.send(message)
        return (await self.wait_for("welcome"))[0]

    async def start_video(self, codec: str = "vp8", timeout_s: float = 20.0, channels: tuple[str, ...] = ()) -> None:
        """Offer a recvonly video transceiver (and one unordered data channel without retransmissions per label in
        ``channels``, in ``self.channels``), answer, and receive the frames."""
        from server.stream.ice import loopback_ice

        self.pc = RTCPeerConnection(RTCConfiguration(iceServers=[]))
        for label in channels:
            self.channels[label] = self.pc.createDataChannel(label, ordered=False, maxRetransmits=0)
        transceiver = self.pc.addTransceiver("video", direction="recvonly")
        transceiver.setCodecPreferences(
            [c for c in RTCRtpReceiver.getCapabilities("video").codecs if c.mimeType.lower() == f"video/{codec}"]
        )
        tracks: asyncio.Queue[Any] = asyncio.Queue()
        self.pc.on("track", lambda track: tracks.put_nowait(track))
        with loopback_ice("127.0.0.1"):
            await self.pc.setLocalDescription(await self.pc.createOffer())
        await self.send({"type": "offer", "sdp": self.pc.localDescription.sdp})
        answer = (await self.wait_for("answer", timeout_s=timeout_s))[0]
        await self.pc.setRemoteDescription(RTCSessionDescription(sdp=answer["sdp"], type="answer"))
        track = await asyncio.wait_for(tracks.get(), timeout_s)
        self._tasks.append(asyncio.ensure_future(self._receive(track)))

    async def _receive(self, track: Any) -> None:
        with contextlib.suppress(MediaStreamError):
            while True:
                frame = await track.recv()
                rgb = frame.to_ndarray(format="rgb24")
                self.last_rgb = rgb
                number = frametag.decode(rgb)
                if self.keep_pictures and number is not None:
                    self.pictures[number] = rgb
                self.frames.append(ReceivedFrame(number, client_ms(), rgb.shape))

    async def wait_channel(self, label: str, state: str = "open", timeout_s: float = 20.0) -> Any:
        """The data channel ``label`` once its ``readyState`` is ``state``; TimeoutError when it is not in time."""
        channel = self.channels[label]
        deadline = time.monotonic() + timeout_s
        while channel.readyState != state:
            if time.monotonic() > deadline:
                raise TimeoutError(f"data channel {label!r} not {state} in {timeout_s} s ({channel.readyState})")
            await asyncio.sleep(0.02)
        return channel

    async def wait_frames(self, count: int, timeout_s: float = 30.0) -> list[ReceivedFrame]:
        deadline = time.monotonic() + timeout_s
        while len(self.frames) < count:
            if time.monotonic() > deadline:
                raise TimeoutError(f"{count} frames did not arrive in {timeout_s} s (got {len(self.frames)})")
            await asyncio.sleep(0.05)
        return self.frames

    async def close(self) -> None:
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        if self.pc is not None:
            await self.pc.close()
        if self.ws is not None:
            await self.ws.close()
        if self.http is not None:
            await self.http.close()


@contextlib.asynccontextmanager
async def running_server(config: ServerConfig | None = None, **app_kwargs: Any) -> AsyncIterator[tuple[str, Any]]:
    """Serve ``config`` on 127.0.0.1 (a free port); yields (base URL, the app's state)."""
    config = (config or ServerConfig()).replace(host="127.0.0.1", port=0)
    configure_process(config, hardware=False)
    app = create_app(config, **app_kwargs)
    runner = web.AppRunner(app, access_log=None)
    await runner.setup()
    site = web.TCPSite(runner, "127.0.0.1", 0)
    await site.start()
    port = runner.addresses[0][1]
    try:
        yield f"http://127.0.0.1:{port}", app[STATE]
    finally:
        await runner.cleanup()
