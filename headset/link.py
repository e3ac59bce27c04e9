"""One session of the fake headset with the server: its WebSocket, ``hello`` -> ``welcome``, the peer connection
that receives the video (and the content's sound, into ``audio``), and the video's receive loop. A replay holds one
link at a time; with ``--reconnect`` it opens a new one when this one is lost (``lost`` is set, ``reason`` says
why)."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import functools
import json
import logging
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit, urlunsplit

import aiohttp
import numpy as np

from headset.audio_sync import PLAYOUT_DELAY_MS, AudioSync, audio_summary, receive_audio
from headset.records import Arrival
from server import protocol as p
from server.protocol import frametag

__all__ = ["Link", "ReplayError", "audio_summary", "ws_url"]  # audio_summary: the replay's summary.audio

if TYPE_CHECKING:
    from headset.display import DisplayClock
    from headset.video_recovery import VideoRecovery

log = logging.getLogger(__name__)


class ReplayError(Exception):
    """A replay that could not run (server unreachable, refused, no video); ``str()`` is the reason."""

    def __init__(self, message: str, exit_code: int = 3) -> None:
        super().__init__(message)
        self.exit_code = exit_code


def ws_url(url: str) -> str:
    """The session WebSocket URL for a server URL: ``http://h:p`` -> ``ws://h:p/ws`` (``https`` -> ``wss``).

    A ``ws://``/``wss://`` URL is used as given (``/ws`` added when it has no path). Raises ``ValueError`` for
    any other scheme or a URL without a host.
    """
    parts = urlsplit(url)
    schemes = {"http": "ws", "https": "wss", "ws": "ws", "wss": "wss"}
    if parts.scheme not in schemes or not parts.hostname:
        raise ValueError(f"server URL {url!r}: need http://HOST:PORT (or https, ws, wss)")
    path = parts.path.rstrip("/")
    if parts.scheme in ("http", "https") or not path:
        path = path + "/ws"
    return urlunsplit((schemes[parts.scheme], parts.netloc, path, "", ""))


def prepare_process(url: str) -> None:
    """The process-wide WebRTC set-up a replay needs, idempotent: DTLS capped at 1.2 (server/stream/dtls.py) and
    127.0.0.1 host candidates for a loopback server (server/stream/ice.py). An aiortc without the private names
    this needs is a :class:`ReplayError` (one line: the version, the names, what to do), not a traceback."""
    from server.rtc.names import RtcSeamError
    from server.stream.dtls import cap_dtls_at_1_2
    from server.stream.ice import prepare_loopback_ice_for_url

    try:
        cap_dtls_at_1_2()
        prepare_loopback_ice_for_url(url)
    except RtcSeamError as exc:
        raise ReplayError(str(exc)) from None


class Link:
    """One session: ``await open(...)`` once, then ``send``; ``on_message(epoch, msg)`` hears the server's messages
    (after pings are answered here) and ``on_shown(epoch, number, shown_ms)`` each received video frame (``number``
    None when its tag did not decode; it says whether the frame was shown: headset.records.Arrival). ``epoch``
    numbers the replay's links from 0."""

    def __init__(
        self,
        epoch: int,
        now_ms: Callable[[], float],
        on_message: Callable[[int, p.ServerMessage], None],
        on_shown: Callable[[int, int | None, float], Arrival],
        decoder: ThreadPoolExecutor,
    ) -> None:
        self.epoch = epoch
        self._now = now_ms
        self._on_message = on_message
        self._on_shown = on_shown
        self._decoder = decoder
        self.ws: aiohttp.ClientWebSocketResponse | None = None
        self.pc: Any = None
        self.welcome: p.Welcome | None = None
        self.lost = asyncio.Event()
        self.reason: str | None = None
        self._welcome: asyncio.Future[p.Welcome] = asyncio.get_running_loop().create_future()
        self._answer: asyncio.Future[p.Answer] = asyncio.get_running_loop().create_future()
        self._tasks: list[asyncio.Task[Any]] = []
        self.recovery: VideoRecovery | None = None  # the receiver's loss recovery, once open
        #: the poses' data channel (docs/protocol.md, "Poses over a data channel"), when asked for in ``open``
        self.pose_channel: Any = None
        self.poses_via: dict[str, int] = {"datachannel": 0, "websocket": 0}
        #: ``(epoch, number, ready_ms, frame)`` for each frame put on the display (the seen-picture score's capture),
        #: ``ready_ms`` the time it was decoded (the capture samples the refreshes itself)
        self.on_picture: Callable[[int, int | None, float, Any], None] | None = None
        #: the headset's display (headset/display.py): a frame is ``shown`` at its first refresh once ready; None
        #: (before the replay's display starts): when it is ready
        self.display: DisplayClock | None = None
        self.audio = AudioSync()  # the server's sound as heard on this link (headset/audio_sync.py)
        self.audio_buffer: Any = None  # its audio jitter buffer (headset/audio_recovery.py), once the offer has one

    # ---- sending and receiving ------------------------------------------------------------------------------

    async def send(self, message: p.ClientMessage) -> bool:
        """Send one message; False when the link is down (the message is dropped)."""
        ws = self.ws
        if ws is None or ws.closed or self.lost.is_set():
            return False
        try:
            await ws.send_str(json.dumps(message.to_json()))
        except (ConnectionError, RuntimeError):
            return False
        return True

    async def send_pose(self, pose: p.PoseMessage) -> bool:
        """Send one pose on the poses' data channel once it is open (unordered, no retransmissions: a lost pose
        is not sent again, the next one follows), before that on the WebSocket; False when the link is down."""
        channel = self.pose_channel
        if channel is not None and channel.readyState == "open" and not self.lost.is_set():
            try:
                channel.send(json.dumps(pose.to_json()))
            except Exception as exc:  # noqa: BLE001  (aiortc raises InvalidStateError once the transport closes)
                log.debug("the poses' channel refused a pose: %s", exc)
            else:
                self.poses_via["datachannel"] += 1
                return True
        if await self.send(pose):
            self.poses_via["websocket"] += 1
            return True
        return False

    def _lose(self, reason: str) -> None:
        if not self.lost.is_set():
            self.reason = reason
            self.lost.set()
        for fut in (self._welcome, self._answer):
            if not fut.done():
                fut.set_exception(ReplayError(reason))

    def _handle(self, msg: p.ServerMessage) -> None:
        if isinstance(msg, p.ServerPing):
            self._tasks.append(asyncio.ensure_future(self.send(p.Pong(msg.id, msg.server_ms, self._now()))))
        elif isinstance(msg, p.Welcome):
            if not self._welcome.done():
                self._welcome.set_result(msg)
        elif isinstance(msg, p.Answer):
            if not self._answer.done():
                self._answer.set_result(msg)
        elif isinstance(msg, p.ErrorMessage):
            for fut in (self._welcome, self._answer):
                if not fut.done():
                    fut.set_exception(ReplayError(f"server refused the session: {msg.code}: {msg.reason}"))
        self._on_message(self.epoch, msg)

    async def _read(self) -> None:
        assert self.ws is not None
        async for msg in self.ws:
            if msg.type == aiohttp.WSMsgType.TEXT:
                try:
                    parsed = p.parse_server_message(msg.data)
                except p.ProtocolError as exc:
                    log.warning("the server sent a message this client cannot read: %s (%.80r)", exc.reason, msg.data)
                    self._on_message(self.epoch, p.ErrorMessage("bad_server_message", exc.reason))
                    continue
                self._handle(parsed)
            elif msg.type in (aiohttp.WSMsgType.ERROR, aiohttp.WSMsgType.CLOSE):
                break
        self._lose(f"the server closed the WebSocket (code {self.ws.close_code})")

    @staticmethod
    def _decode_tag(frame: Any) -> int | None:
        """The tag of a decoded frame, read from its luma plane (no conversion of the picture to RGB: 2-3 ms a frame
        at headset sizes, on the cores the server renders with); other pixel formats through RGB."""
        fmt = frame.format.name
        if fmt in ("yuv420p", "yuvj420p"):
            plane = frame.planes[0]
            y = np.frombuffer(plane, np.uint8).reshape(-1, plane.line_size)
            full_range = fmt == "yuvj420p" or getattr(frame, "color_range", 0) == 2  # AVCOL_RANGE_JPEG
            return frametag.decode_luma(y, frame.width, frame.height, video_range=not full_range)
        return frametag.decode(frame.to_ndarray(format="rgb24"))

    async def _receive_video(self, track: Any) -> None:
        from aiortc.mediastreams import MediaStreamError

        loop = asyncio.get_running_loop()
        while not self.lost.is_set():
            try:
                frame = await track.recv()
            except MediaStreamError:
                self._lose("the video track ended")
                return
            ready_ms = self._now()  # the decoded frame is available to display now...
            shown_ms = ready_ms if self.display is None else self.display.refresh_at_or_after(ready_ms)  # ...seen then
            number = await loop.run_in_executor(self._decoder, self._decode_tag, frame)
            arrival = self._on_shown(self.epoch, number, shown_ms)
            if arrival is Arrival.SHOWN and self.on_picture is not None:
                self.on_picture(self.epoch, number, ready_ms, frame)
            # a frame dropped as late is still reported: how late frames arrive is what the server aims the next by
            if number is not None and arrival is not Arrival.STALE:
                await self.send(p.Shown(number, shown_ms, dropped=arrival is Arrival.LATE))

    def _hear(self, track: Any) -> None:
        if track.kind == "audio":
            on_frame = functools.partial(self.audio.on_frame, self.epoch)
            self._tasks.append(asyncio.ensure_future(receive_audio(track, on_frame, self._now, self.lost)))

    # ---- opening and closing ----------------------------------------------------------------------------------

    async def wait_lost(self, stop: asyncio.Event, timeout_s: float) -> None:
        """Until this link is lost, ``stop`` is set or ``timeout_s`` has passed, whichever comes first."""
        waits = [asyncio.ensure_future(event.wait()) for event in (self.lost, stop)]
        await asyncio.wait(waits, timeout=timeout_s, return_when=asyncio.FIRST_COMPLETED)
        for wait in waits:
            wait.cancel()

    async def open(
        self,
        http: aiohttp.ClientSession,
        url: str,
        token: str | None,
        hello: p.Hello,
        timeout_s: float,
        *,
        relay_only: bool = False,
        pose_channel: bool = True,
    ) -> p.Welcome:
        """Connect, say hello, set up the video; ReplayError when any step fails (the link is then lost).
        ``relay_only``: ICE only through the TURN relay that ``welcome`` names (transport policy "relay");
        ``pose_channel``: open the poses' data channel (``send_pose`` uses it once it is open)."""
        from aiortc import RTCPeerConnection, RTCRtpReceiver, RTCSessionDescription

        from headset import video_recovery
        from server.rtc.names import RtcSeamError
        from server.stream.ice import rtc_configuration

        params = {"token": token} if token else None
        try:
            self.ws = await http.ws_connect(url, params=params, max_msg_size=0)
        except aiohttp.WSServerHandshakeError as exc:
            if exc.status == 401:
                raise ReplayError(f"{url}: the server refused the token (HTTP {exc.status})") from None
            raise ReplayError(f"{url}: WebSocket upgrade refused (HTTP {exc.status} {exc.message})") from None
        except (TimeoutError, aiohttp.ClientError, OSError) as exc:
            raise ReplayError(f"{url}: cannot reach the server ({exc or type(exc).__name__})") from None
        self._tasks.append(asyncio.ensure_future(self._read()))
        if hello.audio and hello.audio_delay_ms is None:  # what this headset's playout adds to the sound's path
            hello = dataclasses.replace(hello, audio_delay_ms=PLAYOUT_DELAY_MS)
        await self.send(hello)
        self.welcome = welcome = await asyncio.wait_for(self._welcome, timeout_s)
        if relay_only and not any(u.startswith("turn") for s in welcome.ice_servers for u in s.urls):
            raise ReplayError("relay only: the server's welcome names no TURN server")
        config = rtc_configuration(welcome.ice_servers, relay_only=relay_only, max_bundle=True)
        self.pc = pc = RTCPeerConnection(config)

        @pc.on("connectionstatechange")
        def _state() -> None:
            if pc.connectionState in ("failed", "closed"):
                self._lose(f"WebRTC connection {pc.connectionState}")

        transceiver = pc.addTransceiver("video", direction="recvonly")
        try:  # give up and re-ask sooner than aiortc; the seam checks the aiortc names it needs first
            self.recovery = video_recovery.install(transceiver.receiver)
        except RtcSeamError as exc:
            raise ReplayError(str(exc)) from None
        transceiver.setCodecPreferences(
            [
                c
                for c in RTCRtpReceiver.getCapabilities("video").codecs
                if c.mimeType.lower() in (f"video/{hello.codec}", "video/rtx")
            ]
        )
        if pose_channel:
            self.pose_channel = pc.createDataChannel(p.POSE_CHANNEL_LABEL, ordered=False, maxRetransmits=0)
        if welcome.audio is not None:  # the content's sound (docs/protocol.md, hello.audio)
            from headset import audio_recovery

            hearing = pc.addTransceiver("audio", direction="recvonly")
            try:  # over a lost packet as a player does; the seam checks the aiortc names it needs first
                self.audio_buffer = audio_recovery.install(hearing.receiver)
            except RtcSeamError as exc:
                raise ReplayError(str(exc)) from None
        tracks: asyncio.Queue[Any] = asyncio.Queue()
        pc.on("track", lambda track: tracks.put_nowait(track) if track.kind == "video" else self._hear(track))
        await pc.setLocalDescription(await pc.createOffer())
        await self.send(p.Offer(pc.localDescription.sdp))
        answer = await asyncio.wait_for(self._answer, timeout_s)
        await pc.setRemoteDescription(RTCSessionDescription(sdp=answer.sdp, type="answer"))
        try:
            track = await asyncio.wait_for(tracks.get(), timeout_s)
        except TimeoutError:
            raise ReplayError("the server's answer carried no video track") from None
        self._tasks.append(asyncio.ensure_future(self._receive_video(track)))
        await self._wait_connected(timeout_s)
        return welcome

    async def _wait_connected(self, timeout_s: float) -> None:
        """Wait until the peer connection is connected; ReplayError when it fails or the time passes."""
        pc = self.pc
        deadline_ms = self._now() + timeout_s * 1000.0
        while pc.connectionState != "connected":
            if pc.connectionState in ("failed", "closed"):
                raise ReplayError(f"WebRTC connection {pc.connectionState} (ICE {pc.iceConnectionState})")
            if self._now() > deadline_ms:
                raise ReplayError(
                    f"WebRTC did not connect within {timeout_s:.0f} s "
                    f"(ICE {pc.iceConnectionState}, connection {pc.connectionState})"
                )
            if self.lost.is_set():
                raise ReplayError(self.reason or "the link was lost")
            await asyncio.sleep(0.02)

    async def close(self) -> None:
        self.lost.set()
        for task in self._tasks:
            task.cancel()
        if self.recovery is not None:
            await self.recovery.stop()
        if self.pc is not None:
            with contextlib.suppress(Exception):
                await self.pc.close()
        if self.ws is not None:
            with contextlib.suppress(Exception):
                await self.ws.close()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        for fut in (self._welcome, self._answer):  # mark failures seen: no "never retrieved" noise
            if fut.done() and not fut.cancelled():
                fut.exception()
            fut.cancel()
