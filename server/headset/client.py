"""The fake headset's client: replays a recorded head-motion trace against a vvcast server and measures what it
sees.

It speaks docs/protocol.md (through server.protocol) like any headset: a WebSocket client (aiohttp) for the control
channel and an aiortc peer that receives the video. Poses go out at the trace's recorded timing
(server.headset.trace_clock); each received frame's tag (server.protocol.frametag) is decoded and reported back as
``shown``; per frame it measures the motion-to-photon latency (M2P) and the registration error between the pose the
frame was rendered for and the trace's true pose at the moment the frame was shown (server.headset.records).

A trace shorter than the requested duration ends the replay at its last sample (no looping: the jump from the end
back to the start would be a head motion that never happened). Poses are in the HoloLens/Unity convention
(``"unity"`` in ``hello``), quaternions scalar last ``(x, y, z, w)``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from typing import Any
from urllib.parse import urlsplit, urlunsplit

import aiohttp
import numpy as np

from server import protocol as p
from server.headset.records import FrameRecord, ShownFrame, TruePoses, build_records, percentile
from server.headset.summary import summarize
from server.headset.trace_clock import TraceClock, client_clock_ms, pose_schedule
from server.protocol import frametag

log = logging.getLogger(__name__)


class ReplayError(Exception):
    """A replay that could not run (server unreachable, refused, no video); ``str()`` is the reason."""

    def __init__(self, message: str, exit_code: int = 3) -> None:
        super().__init__(message)
        self.exit_code = exit_code


#: where a HoloLens trace's tracking origin (the head's start pose) is put in the content, Unity frame, m: standing
#: eye height, so that the demo figure (docs/assets.md) is in view as it would be for a person wearing the headset.
STANDING_ORIGIN_M: tuple[float, float, float] = p.DEFAULT_HEAD_POSITION_M


@dataclass(frozen=True)
class ReplayConfig:
    """What to replay and how (units in the names)."""

    url: str
    token: str | None = None
    duration_s: float | None = None
    start_s: float = 0.0
    predictor: str | None = None
    codec: str = "vp8"
    lat_ms: float | None = None
    width: int = 640
    height: int = 480
    warmup_s: float = 1.0
    connect_timeout_s: float = 20.0
    drain_s: float = 0.3
    origin_m: tuple[float, float, float] = STANDING_ORIGIN_M  # hello.origin_m (docs/protocol.md)
    relay_only: bool = False  # ICE through welcome's TURN relay only (iceTransportPolicy "relay")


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


@dataclass
class ReplayResult:
    """Per-frame records and the summary of one replay."""

    frames: list[FrameRecord]
    summary: dict[str, Any]
    stats: list[dict[str, Any]] = field(default_factory=list)

    def as_json(self) -> dict[str, Any]:
        """JSON-ready (non-finite numbers become ``None``: JSON has no NaN)."""
        return _finite_only({"frames": [asdict(r) for r in self.frames], "summary": self.summary, "stats": self.stats})


def _finite_only(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite_only(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite_only(v) for v in value]
    return value


class ReplaySession:
    """One replay of one trace against one server (build it, then ``await run()`` once).

    ``trace`` is a ``predictor.trace.Trace`` (``name``, ``t_s``, ``position_m``, ``orientation_xyzw``);
    ``true_poses(t_s)`` interpolates it (``predictor.trace.interpolate`` with the trace bound).
    """

    def __init__(
        self,
        trace: Any,
        config: ReplayConfig,
        true_poses: TruePoses,
        clock_ms: Callable[[], float] = client_clock_ms,
    ) -> None:
        if config.codec not in p.CODECS:
            raise ValueError(f"codec {config.codec!r}: choose from {', '.join(p.CODECS)}")
        self._trace = trace
        self._cfg = config
        self._true_poses = true_poses
        self._now = clock_ms
        self._t_s = np.asarray(trace.t_s, dtype=float)
        self._schedule = pose_schedule(self._t_s, config.start_s, config.duration_s)
        self._metas: dict[int, p.FrameMessage] = {}
        self._shown: list[ShownFrame] = []
        self._stats: list[dict[str, Any]] = []
        self._server_errors: dict[str, int] = {}
        self._welcome: asyncio.Future[p.Welcome] | None = None
        self._answer: asyncio.Future[p.Answer] | None = None
        self._ws: aiohttp.ClientWebSocketResponse | None = None
        self._stop = asyncio.Event()
        self._aborted: str | None = None
        self._poses_sent = 0
        self._pose_late_ms: list[float] = []
        self._clock: TraceClock | None = None
        self._decoder = ThreadPoolExecutor(max_workers=1, thread_name_prefix="replay-tag")
        self._tasks: list[asyncio.Task[Any]] = []

    # ----- WebSocket -----
    async def _send(self, message: p.ClientMessage) -> None:
        ws = self._ws
        if ws is None or ws.closed:
            return
        with contextlib.suppress(ConnectionError, RuntimeError):
            await ws.send_str(json.dumps(message.to_json()))

    def _on_message(self, msg: p.ServerMessage) -> None:
        if isinstance(msg, p.FrameMessage):
            self._metas[msg.frame % (1 << frametag.NUMBER_BITS)] = msg
        elif isinstance(msg, p.ServerPing):
            pong = p.Pong(msg.id, msg.server_ms, self._now())
            self._tasks.append(asyncio.ensure_future(self._send(pong)))
        elif isinstance(msg, p.Stats):
            self._stats.append(msg.to_json())
        elif isinstance(msg, p.Welcome):
            if self._welcome is not None and not self._welcome.done():
                self._welcome.set_result(msg)
        elif isinstance(msg, p.Answer):
            if self._answer is not None and not self._answer.done():
                self._answer.set_result(msg)
        elif isinstance(msg, p.ErrorMessage):
            self._server_errors[msg.code] = self._server_errors.get(msg.code, 0) + 1
            log.warning("server error %s: %s", msg.code, msg.reason)
            for fut in (self._welcome, self._answer):
                if fut is not None and not fut.done():
                    fut.set_exception(ReplayError(f"server refused the session: {msg.code}: {msg.reason}"))

    async def _read_ws(self) -> None:
        assert self._ws is not None
        async for msg in self._ws:
            if msg.type == aiohttp.WSMsgType.TEXT:
                try:
                    self._on_message(p.parse_server_message(msg.data))
                except p.ProtocolError as exc:
                    self._server_errors["bad_server_message"] = self._server_errors.get("bad_server_message", 0) + 1
                    log.warning("the server sent a message this client cannot read: %s (%.80r)", exc.reason, msg.data)
            elif msg.type in (aiohttp.WSMsgType.ERROR, aiohttp.WSMsgType.CLOSE):
                break
        if not self._stop.is_set():
            self._aborted = f"the server closed the WebSocket (code {self._ws.close_code})"
            self._stop.set()
        for fut in (self._welcome, self._answer):
            if fut is not None and not fut.done():
                fut.set_exception(ReplayError(f"the server closed the WebSocket (code {self._ws.close_code})"))

    # ----- poses -----
    async def _send_poses(self) -> None:
        assert self._clock is not None
        pos = np.asarray(self._trace.position_m, dtype=float)
        quat = np.asarray(self._trace.orientation_xyzw, dtype=float)
        for seq, i in enumerate(self._schedule, start=1):
            if self._stop.is_set():
                return
            t_ms = self._clock.client_ms(float(self._t_s[i]))
            delay_s = (t_ms - self._now()) / 1000.0
            if delay_s > 0:
                with contextlib.suppress(asyncio.TimeoutError):
                    await asyncio.wait_for(self._stop.wait(), delay_s)
                if self._stop.is_set():
                    return
            self._pose_late_ms.append(self._now() - t_ms)  # this client's own scheduling delay
            px, py, pz = (float(v) for v in pos[i])
            qx, qy, qz, qw = (float(v) for v in quat[i])
            await self._send(p.PoseMessage(seq, t_ms, (px, py, pz), (qx, qy, qz, qw)))
            self._poses_sent = seq

    # ----- video -----
    @staticmethod
    def _decode_tag(frame: Any) -> int | None:
        return frametag.decode(frame.to_ndarray(format="rgb24"))

    async def _receive_video(self, track: Any) -> None:
        from aiortc.mediastreams import MediaStreamError

        loop = asyncio.get_running_loop()
        index = 0
        while not self._stop.is_set():
            try:
                frame = await track.recv()
            except MediaStreamError:
                return
            shown_ms = self._now()  # the decoded frame is available to display now
            number = await loop.run_in_executor(self._decoder, self._decode_tag, frame)
            self._shown.append(ShownFrame(frame=number, shown_ms=shown_ms, index=index))
            index += 1
            if number is not None:
                await self._send(p.Shown(number, shown_ms))

    # ----- the run -----
    async def run(self) -> ReplayResult:
        """Connect, replay, disconnect; the measurements. Raises :class:`ReplayError` when it cannot run."""
        from aiortc import RTCPeerConnection, RTCRtpReceiver, RTCSessionDescription

        from server.stream.dtls import cap_dtls_at_1_2
        from server.stream.ice import prepare_loopback_ice_for_url, rtc_configuration

        cap_dtls_at_1_2()  # process-wide start-up configuration, idempotent (server/stream/dtls.py)
        prepare_loopback_ice_for_url(self._cfg.url)  # 127.0.0.1 host candidates for a loopback server

        cfg = self._cfg
        loop = asyncio.get_running_loop()
        self._welcome = loop.create_future()
        self._answer = loop.create_future()
        url = ws_url(cfg.url)
        params = {"token": cfg.token} if cfg.token else None
        timeout = aiohttp.ClientTimeout(total=None, connect=cfg.connect_timeout_s)
        pc: RTCPeerConnection | None = None
        reader: asyncio.Task[None] | None = None
        video_tasks: list[asyncio.Task[None]] = []
        async with aiohttp.ClientSession(timeout=timeout) as http:
            try:
                self._ws = await http.ws_connect(url, params=params, max_msg_size=0)
            except aiohttp.WSServerHandshakeError as exc:
                if exc.status in (401, 403):
                    raise ReplayError(f"{url}: the server refused the token (HTTP {exc.status})") from None
                raise ReplayError(f"{url}: WebSocket upgrade refused (HTTP {exc.status} {exc.message})") from None
            except (TimeoutError, aiohttp.ClientError, OSError) as exc:
                raise ReplayError(f"{url}: cannot reach the server ({exc or type(exc).__name__})") from None
            try:
                reader = asyncio.ensure_future(self._read_ws())
                hello = p.Hello(
                    client="replay",
                    convention=p.UNITY.name,
                    width=cfg.width,
                    height=cfg.height,
                    predictor=cfg.predictor or None,
                    codec=cfg.codec,
                    origin_m=cfg.origin_m,
                )
                await self._send(hello)
                welcome = await asyncio.wait_for(self._welcome, cfg.connect_timeout_s)
                if cfg.lat_ms is not None:
                    await self._send(p.SetLookahead(cfg.lat_ms))

                if cfg.relay_only and not any(u.startswith("turn") for s in welcome.ice_servers for u in s.urls):
                    raise ReplayError("relay only: the server's welcome names no TURN server")
                pc = RTCPeerConnection(rtc_configuration(welcome.ice_servers, relay_only=cfg.relay_only))
                transceiver = pc.addTransceiver("video", direction="recvonly")
                codecs = [
                    c
                    for c in RTCRtpReceiver.getCapabilities("video").codecs
                    if c.mimeType.lower() in (f"video/{cfg.codec}", "video/rtx")
                ]
                transceiver.setCodecPreferences(codecs)
                tracks: asyncio.Queue[Any] = asyncio.Queue()
                pc.on("track", lambda track: tracks.put_nowait(track) if track.kind == "video" else None)
                await pc.setLocalDescription(await pc.createOffer())
                await self._send(p.Offer(pc.localDescription.sdp))
                answer = await asyncio.wait_for(self._answer, cfg.connect_timeout_s)
                await pc.setRemoteDescription(RTCSessionDescription(sdp=answer.sdp, type="answer"))
                try:
                    track = await asyncio.wait_for(tracks.get(), cfg.connect_timeout_s)
                except TimeoutError:
                    raise ReplayError("the server's answer carried no video track") from None

                video_tasks.append(asyncio.ensure_future(self._receive_video(track)))
                await self._wait_connected(pc, self._now() + cfg.connect_timeout_s * 1000.0)
                start_ms = self._now() + 20.0  # the first pose is measured 20 ms from now
                self._clock = TraceClock(trace_start_s=float(self._t_s[self._schedule[0]]), client_start_ms=start_ms)
                end_ms = self._clock.client_ms(float(self._t_s[self._schedule[-1]]))
                video_tasks.append(asyncio.ensure_future(self._send_poses()))
                with contextlib.suppress(asyncio.TimeoutError):
                    await asyncio.wait_for(self._stop.wait(), max(end_ms - self._now(), 0.0) / 1000.0 + cfg.drain_s)
                self._stop.set()
                predictor = welcome.predictor
                if self._stats and self._stats[-1].get("predictor"):
                    predictor = self._stats[-1]["predictor"]
                result = self._result(welcome, predictor, start_ms, end_ms)
            finally:
                self._stop.set()
                for task in video_tasks:
                    task.cancel()
                if pc is not None:
                    await pc.close()
                if self._ws is not None:
                    await self._ws.close()
                if reader is not None:
                    reader.cancel()
                    with contextlib.suppress(asyncio.CancelledError):
                        await reader
                for task in self._tasks:
                    task.cancel()
                for fut in (self._welcome, self._answer):  # mark failures seen: no "never retrieved" noise
                    if fut.done() and not fut.cancelled():
                        fut.exception()
                    fut.cancel()
                self._decoder.shutdown(wait=True)
        return result

    async def _wait_connected(self, pc: Any, deadline_ms: float) -> None:
        """Wait until the peer connection is connected; ReplayError when it fails or the deadline passes."""
        while pc.connectionState != "connected":
            if pc.connectionState in ("failed", "closed"):
                raise ReplayError(f"WebRTC connection {pc.connectionState} (ICE {pc.iceConnectionState})")
            if self._now() > deadline_ms:
                raise ReplayError(
                    f"WebRTC did not connect within {self._cfg.connect_timeout_s:.0f} s "
                    f"(ICE {pc.iceConnectionState}, connection {pc.connectionState})"
                )
            if self._stop.is_set() and self._aborted:
                raise ReplayError(self._aborted)
            await asyncio.sleep(0.02)

    def _result(self, welcome: p.Welcome, predictor: Any, start_ms: float, end_ms: float) -> ReplayResult:
        assert self._clock is not None
        cfg = self._cfg
        warmup_end_ms = start_ms + cfg.warmup_s * 1000.0
        span = (float(self._t_s[self._schedule[0]]), float(self._t_s[self._schedule[-1]]))
        offsets = [m["clock_offset_ms"] for m in self._stats if m.get("clock_offset_ms") is not None]
        records = build_records(
            self._shown,
            self._metas,
            self._clock,
            self._true_poses,
            span,
            warmup_end_ms,
            clock_offset_ms=offsets[-1] if offsets else None,
        )
        extra = {
            "predictor": predictor,
            "trace": getattr(self._trace, "name", None),
            "url": cfg.url,
            "session": welcome.session,
            "codec": welcome.codec,
            "width": welcome.width,
            "height": welcome.height,
            "server_fps": welcome.fps,
            "lat_ms": cfg.lat_ms,
            "start_s": cfg.start_s,
            "clock": asdict(self._clock),  # trace time (s) <-> client time (ms), TraceClock
            "duration_s": (end_ms - start_ms) / 1000.0,
            "warmup_s": cfg.warmup_s,
            "poses_sent": self._poses_sent,
            "pose_send_late_ms": {  # how late this client sent poses after their measured time
                "p50": percentile(self._pose_late_ms, 50),
                "p95": percentile(self._pose_late_ms, 95),
                "max": max(self._pose_late_ms) if self._pose_late_ms else None,
            },
            "server_errors": dict(self._server_errors),
            "aborted": self._aborted,
            "last_stats": self._stats[-1] if self._stats else None,
        }
        summary = summarize(
            records, self._shown, (warmup_end_ms, end_ms), frames_rendered=len(self._metas), extra=extra
        )
        return ReplayResult(frames=records, summary=summary, stats=self._stats)
