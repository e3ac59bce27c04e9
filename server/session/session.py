"""One client session: its WebSocket control channel, predictor, look-ahead, clock sync, render worker, peer
connection and video track, per docs/protocol.md. Everything it owns is released by :meth:`Session.close`.

Poses arrive in the client's convention and are converted to the Unity frame (docs/conventions.md) before the
predictor sees them; predicted poses are converted back for the ``frame`` message. Predictors are fed client
time in seconds (``t_ms / 1000``)."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import secrets
import statistics
import time
from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from aiohttp import WSCloseCode, web

from predictor.base import Predictor
from predictor.pose import Pose
from server.config import ServerConfig
from server.protocol import messages as m
from server.render.worker import RendererLike, RenderJob, RenderWorker
from server.session.clock import ClockOffsetEstimator
from server.session.lookahead import LookaheadEstimator, sorted_quantile, tick_to_client_ms
from server.session.pose_history import PoseHistory, angle_between_deg, distance_m
from server.session.rate_limit import RateLimiter, Verdict
from server.stream.video_track import RenderedFrame, SteadyRateVideoTrack
from server.web.metrics import ServerMetrics

LOG = logging.getLogger("vvcast.session")

#: where a head starts before the first pose: standing at the origin, eyes 1.6 m up, looking along +z (Unity)
DEFAULT_POSITION_M = (0.0, 1.6, 0.0)
DEFAULT_ORIENTATION_XYZW = (0.0, 0.0, 0.0, 1.0)
FRAME_RECORDS = 600  # frames remembered for `shown` (20 s at 30 fps)
PENDING_REGISTRATION = 300
OUTGOING_QUEUE = 1000


def server_ms() -> float:
    """The server's clock for the wire: monotonic, ms."""
    return time.monotonic() * 1000.0


def mirror_z(
    position: tuple[float, float, float], orientation_xyzw: tuple[float, float, float, float]
) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """WebXR <-> Unity (docs/conventions.md): p = (x, y, -z), q = (-qx, -qy, qz, qw); its own inverse."""
    x, y, z = position
    qx, qy, qz, qw = orientation_xyzw
    return (x, y, -z), (-qx, -qy, qz, qw)


@dataclass
class SessionContext:
    """What all sessions of one app share (read-only to them)."""

    config: ServerConfig
    metrics: ServerMetrics
    renderer_factory: Callable[[], RendererLike]
    make_predictor: Callable[[str], Predictor]
    predictor_names: Callable[[], list[str]]


@dataclass
class FrameRecord:
    """What a rendered frame was rendered from and for (Unity frame)."""

    pose_seq: int | None
    pose_t_ms: float | None
    lookahead_ms: float
    position_m: tuple[float, float, float]
    orientation_xyzw: tuple[float, float, float, float]
    tick_server_ms: float  # server clock (ms) when the frame's render started: what its look-ahead aims from


class Session:
    def __init__(self, ctx: SessionContext, ws: web.WebSocketResponse) -> None:
        self.ctx = ctx
        self.config = ctx.config
        self.metrics = ctx.metrics
        self.ws = ws
        self.id = secrets.token_hex(4)
        self.started_ms = server_ms()
        self.limits = m.MessageLimits(self.config.max_message_bytes, self.config.max_width, self.config.max_height)
        self.rate = RateLimiter(self.config.max_messages_per_s, self.config.flood_close_per_s)
        self.hello: m.Hello | None = None
        self.convention = "unity"
        self.origin_m = (0.0, 0.0, 0.0)  # the client's tracking origin in the content's space, Unity frame
        self.codec = self.config.codec
        self.width = self.config.width
        self.height = self.config.height
        self.view: Any = None
        self.predictor_name = self.config.predictor
        self.predictor: Predictor | None = None
        self.predictor_updates = 0
        self.prediction_failures = 0
        self.lookahead = LookaheadEstimator(
            min_ms=self.config.lat_min_ms,
            max_ms=self.config.lat_max_ms,
            init_ms=self.config.lat_init_ms,
            window=self.config.lat_window,
            quantile=self.config.lat_quantile,
            fixed_ms=self.config.lat_ms,
        )
        self.clock = ClockOffsetEstimator()
        self.history = PoseHistory()
        self.last_seq: int | None = None
        self.newest: tuple[int, float, tuple[float, float, float], tuple[float, float, float, float]] | None = None
        self.frames: OrderedDict[int, FrameRecord] = OrderedDict()
        self.pending_registration: deque[tuple[float, FrameRecord]] = deque(maxlen=PENDING_REGISTRATION)
        self.worker: RenderWorker | None = None
        self.pc: Any = None
        self.track: SteadyRateVideoTrack | None = None
        self.sender: Any = None
        self._outgoing: asyncio.Queue[dict[str, Any] | None] = asyncio.Queue(OUTGOING_QUEUE)
        self._writer = asyncio.ensure_future(self._write_loop())
        self._tasks: list[asyncio.Task[None]] = []
        self._pings: OrderedDict[int, float] = OrderedDict()
        self._ping_id = 0
        self._render_ms: deque[float] = deque(maxlen=90)
        self._registration: deque[tuple[float, float]] = deque(maxlen=90)
        self._pose_age_ms: deque[float] = deque(maxlen=90)
        self._lookahead_used_ms: deque[float] = deque(maxlen=30)  # the look-aheads of the last frames rendered
        self._encode_ms: deque[float] = deque(maxlen=90)
        self._sent_times: deque[float] = deque(maxlen=400)
        self._bytes_sent: tuple[float, int] | None = None
        self.bitrate_kbps: float | None = None
        self._first_tick_s: float | None = None
        self.frames_dropped = 0
        self.outgoing_dropped = 0
        self.closed = False
        self._closing: asyncio.Task[None] | None = None

    # ---- outgoing ---------------------------------------------------------------------------------------

    def send(self, message: dict[str, Any]) -> None:
        """Queue a message for the client; never blocks (dropped, counted, if the client stops reading)."""
        if self.closed:
            return
        try:
            self._outgoing.put_nowait(message)
        except asyncio.QueueFull:
            self.outgoing_dropped += 1

    async def _write_loop(self) -> None:
        while True:
            message = await self._outgoing.get()
            if message is None:
                return
            try:
                await self.ws.send_json(message)
            except (ConnectionError, RuntimeError):
                return

    def send_error(self, err: m.ProtocolError) -> None:
        self.metrics.bad_input.labels(err.code).inc()
        self.send(err.to_json())

    # ---- incoming ---------------------------------------------------------------------------------------

    async def handle(self, data: str | bytes) -> None:
        """Handle one WebSocket message; protocol errors are answered, never raised."""
        if self.closed or self._closing is not None:
            return  # closing: the rest is not read
        verdict = self.rate.check()
        if verdict is not Verdict.ACCEPT:
            self.metrics.bad_input.labels("rate_limited").inc()
            if verdict is Verdict.REFUSE:
                self.send(
                    m.ProtocolError(
                        "rate_limited",
                        f"more than {self.config.max_messages_per_s} messages a second; messages are being dropped",
                    ).to_json()
                )
            elif verdict is Verdict.FLOOD:
                self.send(
                    m.ProtocolError(
                        "rate_limited",
                        f"flood: more than {self.config.flood_close_per_s} messages refused in a "
                        "second; closing the session",
                    ).to_json()
                )
                self.request_close(WSCloseCode.POLICY_VIOLATION, "flood")
            return
        try:
            msg = m.parse_message(data, self.limits)
            await self._dispatch(msg)
        except m.ProtocolError as err:
            self.send_error(err)
            if err.code in ("version", "unauthorized") or (self.hello is None and isinstance(err, _HelloFailed)):
                self.request_close(WSCloseCode.POLICY_VIOLATION, err.code)
        except Exception as exc:  # a bug must cost one message, not the session or the server
            LOG.exception("session %s: failed to handle a message", self.id)
            self.send_error(m.ProtocolError("unavailable", f"internal error handling this message: {exc}"))

    async def _dispatch(self, msg: m.Message) -> None:
        kind = type(msg)
        if kind is m.PoseMessage:
            self._on_pose(msg)  # type: ignore[arg-type]
        elif kind is m.Shown:
            self._on_shown(msg)  # type: ignore[arg-type]
        elif kind is m.Pong:
            self._on_pong(msg)  # type: ignore[arg-type]
        elif kind is m.Ping:
            self._on_ping(msg)  # type: ignore[arg-type]
        elif kind is m.Hello:
            await self._on_hello(msg)  # type: ignore[arg-type]
        elif kind is m.Offer:
            await self._on_offer(msg)  # type: ignore[arg-type]
        elif kind is m.SetPredictor:
            self._on_set_predictor(msg)  # type: ignore[arg-type]
        elif kind is m.SetLookahead:
            self._on_set_lookahead(msg)  # type: ignore[arg-type]
        self.metrics.messages.labels(_TYPE_NAMES[kind]).inc()

    def _need_hello(self, kind: str) -> None:
        if self.hello is None:
            raise m.ProtocolError("bad_state", f"'{kind}' before 'hello'", kind)

    async def _on_hello(self, msg: m.Hello) -> None:
        if self.hello is not None:
            raise m.ProtocolError("bad_state", "a second 'hello' in one session", "hello")
        name = msg.predictor or self.config.predictor
        try:
            names = self.ctx.predictor_names()
        except Exception as exc:  # the predictor package is broken or missing
            raise _HelloFailed("unavailable", f"no predictors: {exc}", "predictor") from None
        if name not in names:
            raise _HelloFailed(
                "unknown_predictor",
                f"predictor {name!r} is unknown or cannot run live; available: {', '.join(names)}",
                "predictor",
            )
        self.convention = msg.convention
        ox, oy, oz = msg.origin_m
        self.origin_m = (ox, oy, -oz) if msg.convention == "webxr" else (ox, oy, oz)
        self.codec = msg.codec or self.config.codec
        if msg.width is not None and msg.height is not None:
            self.width, self.height = msg.width, msg.height
        try:
            self.view = self._build_view(msg)
        except ValueError as exc:
            raise _HelloFailed("bad_field", f"hello.views: {exc}", "views") from None
        try:
            self.predictor = self.ctx.make_predictor(name)
        except Exception as exc:
            raise _HelloFailed("unavailable", f"predictor {name!r} cannot start: {exc}", "predictor") from None
        self.predictor_name = name
        worker = RenderWorker(self.ctx.renderer_factory, name=f"vvcast-render-{self.id}")
        self.worker = worker
        self.metrics.render_workers.inc()
        try:
            await worker.start()
        except Exception as exc:
            LOG.error("session %s: renderer unavailable: %s", self.id, exc)
            raise _HelloFailed("unavailable", f"the renderer could not start: {exc}", "hello") from None
        self.hello = msg
        LOG.info(
            "session %s: hello from %s (%s, %dx%d, %d view(s), %s, %s) renderer %s [%s]",
            self.id,
            msg.client,
            self.convention,
            self.width,
            self.height,
            len(self.view.eyes),
            self.codec,
            name,
            worker.backend_name,
            worker.gl_renderer,
        )
        self.send(
            {
                "type": "welcome",
                "version": m.PROTOCOL_VERSION,
                "session": self.id,
                "predictor": name,
                "predictors": names,
                "fps": self.config.fps,
                "codec": self.codec,
                "width": self.width,
                "height": self.height,
                "lat_ms_fixed": self.lookahead.fixed_ms,
                "ice_servers": [s.to_json() for s in self.config.ice_servers],
                "limits": {
                    "max_message_bytes": self.config.max_message_bytes,
                    "max_messages_per_s": self.config.max_messages_per_s,
                },
                "server_ms": server_ms(),
            }
        )
        self._tasks.append(asyncio.ensure_future(self._ping_loop()))
        self._tasks.append(asyncio.ensure_future(self._stats_loop()))

    def _build_view(self, msg: m.Hello) -> Any:
        from server.render.view import EyeView, View, perspective

        if not msg.views:
            return View.mono(self.width, self.height, self.config.vfov_deg)
        eye_width = self.width / len(msg.views)
        eyes = []
        for spec in msg.views:
            if spec.projection is not None:
                projection = np.array(spec.projection, dtype=float)
            else:
                assert spec.vfov_deg is not None
                projection = perspective(spec.vfov_deg, eye_width / self.height)
            x, y, z = spec.eye_offset_m
            offset = (x, y, -z) if self.convention == "webxr" else (x, y, z)
            eyes.append(EyeView(projection=projection, eye_offset_m=np.array(offset, dtype=float)))
        return View(self.width, self.height, tuple(eyes))

    async def _on_offer(self, msg: m.Offer) -> None:
        self._need_hello("offer")
        if self.pc is not None:
            raise m.ProtocolError(
                "bad_state", "this session already has a peer connection (one offer per session)", "offer"
            )
        from aiortc import RTCPeerConnection, RTCRtpSender, RTCSessionDescription

        from server.stream.ice import rtc_configuration

        pc = RTCPeerConnection(rtc_configuration(self.config.ice_servers))
        self.pc = pc

        @pc.on("connectionstatechange")
        async def _state() -> None:
            LOG.info("session %s: peer connection %s", self.id, pc.connectionState)
            if pc.connectionState in ("failed", "closed") and not self.closed:
                self.request_close(WSCloseCode.GOING_AWAY, f"peer connection {pc.connectionState}")

        try:
            await pc.setRemoteDescription(RTCSessionDescription(sdp=msg.sdp, type="offer"))
        except Exception as exc:
            raise m.ProtocolError("bad_field", f"offer.sdp: not a usable offer: {exc}", "sdp") from None
        video = [t for t in pc.getTransceivers() if t.kind == "video"]
        if not video:
            raise m.ProtocolError("bad_field", "offer.sdp: no video m-line to send the stream on", "sdp")
        self.track = SteadyRateVideoTrack(self, self.config.fps)
        self.sender = pc.addTrack(self.track)
        transceiver = next(t for t in pc.getTransceivers() if t.sender is self.sender)
        mime = f"video/{self.codec}"
        codecs = [c for c in RTCRtpSender.getCapabilities("video").codecs if c.mimeType.lower() == mime]
        transceiver.setCodecPreferences(codecs)
        try:
            answer = await pc.createAnswer()
            await pc.setLocalDescription(answer)
        except Exception as exc:
            raise m.ProtocolError("bad_field", f"offer.sdp: cannot answer with {self.codec}: {exc}", "sdp") from None
        self.send({"type": "answer", "sdp": pc.localDescription.sdp})

    def _on_pose(self, msg: m.PoseMessage) -> None:
        self._need_hello("pose")
        if self.last_seq is not None and msg.seq <= self.last_seq:
            what = "duplicate" if msg.seq == self.last_seq else "out of order"
            raise m.ProtocolError("stale_pose", f"pose.seq {msg.seq} is {what} (last accepted {self.last_seq})", "seq")
        if self.newest is not None and msg.t_ms <= self.newest[1]:
            raise m.ProtocolError(
                "stale_pose", f"pose.t_ms {msg.t_ms} is not after the last pose's {self.newest[1]}", "t_ms"
            )
        if self.convention == "webxr":
            position, orientation = mirror_z(msg.position_m, msg.orientation_xyzw)
        else:
            position, orientation = msg.position_m, msg.orientation_xyzw
        o = self.origin_m
        position = (position[0] + o[0], position[1] + o[1], position[2] + o[2])
        self.last_seq = msg.seq
        self.newest = (msg.seq, msg.t_ms, position, orientation)
        self.history.add(msg.t_ms, position, orientation)
        assert self.predictor is not None
        self.predictor.update(msg.t_ms / 1000.0, np.array(position), np.array(orientation))
        self.predictor_updates += 1
        self._score_pending()

    def _on_shown(self, msg: m.Shown) -> None:
        self._need_hello("shown")
        record = self.frames.pop(msg.frame, None)
        if record is None:
            raise m.ProtocolError(
                "bad_field",
                f"shown.frame {msg.frame} was not sent in this session, was reported already, or is too old",
                "frame",
            )
        if record.pose_t_ms is not None:
            m2p_ms = msg.t_ms - record.pose_t_ms
            if not self.lookahead.add(m2p_ms):
                raise m.ProtocolError(
                    "bad_field",
                    f"shown.t_ms {msg.t_ms} gives an implausible M2P of {m2p_ms:.1f} ms for frame {msg.frame}",
                    "t_ms",
                )
        offset = self.clock.offset_ms
        if offset is not None:  # the current offset, the one the next targets are computed with
            self.lookahead.add_tick_to_shown(msg.t_ms - tick_to_client_ms(record.tick_server_ms, offset))
        if record.pose_t_ms is None:
            return  # rendered before the first pose: no M2P, no registration error
        self.metrics.m2p_seconds.observe(m2p_ms / 1000.0)
        self.pending_registration.append((msg.t_ms, record))
        self._score_pending()

    def _score_pending(self) -> None:
        """Registration error of shown frames whose shown time the received poses now cover."""
        newest = self.history.newest_ms
        while self.pending_registration and newest is not None and self.pending_registration[0][0] <= newest:
            t_ms, record = self.pending_registration.popleft()
            truth = self.history.at(t_ms)
            if truth is None:
                continue
            angle_deg = angle_between_deg(record.orientation_xyzw, truth[1])
            dist_m = distance_m(record.position_m, truth[0])
            self.metrics.registration_error_degrees.observe(angle_deg)
            self.metrics.registration_error_meters.observe(dist_m)
            self._registration.append((angle_deg, dist_m))

    def _on_pong(self, msg: m.Pong) -> None:
        sent = self._pings.pop(msg.id, None)
        if sent is None:
            raise m.ProtocolError("bad_field", f"pong.id {msg.id} answers no outstanding ping", "id")
        try:
            self.clock.add(sent, msg.client_ms, server_ms())
        except ValueError as exc:
            raise m.ProtocolError("bad_field", f"pong: {exc}", "client_ms") from None

    def _on_ping(self, msg: m.Ping) -> None:
        reply: dict[str, Any] = {"type": "pong", "id": msg.id, "server_ms": server_ms()}
        if msg.client_ms is not None:
            reply["client_ms"] = msg.client_ms
        self.send(reply)

    def _on_set_predictor(self, msg: m.SetPredictor) -> None:
        self._need_hello("set_predictor")
        names = self.ctx.predictor_names()
        if msg.name not in names:
            raise m.ProtocolError(
                "unknown_predictor",
                f"predictor {msg.name!r} is unknown or cannot run live; available: {', '.join(names)}",
                "name",
            )
        try:
            predictor = self.ctx.make_predictor(msg.name)
        except Exception as exc:
            raise m.ProtocolError("unavailable", f"predictor {msg.name!r} cannot start: {exc}", "name") from None
        self.predictor = predictor
        self.predictor_name = msg.name
        self.predictor_updates = 0
        LOG.info("session %s: predictor -> %s", self.id, msg.name)

    def _on_set_lookahead(self, msg: m.SetLookahead) -> None:
        self._need_hello("set_lookahead")
        self.lookahead.fix(msg.lat_ms)
        self._lookahead_used_ms.clear()  # stats report the new mode's look-ahead only

    # ---- frames (called by the video track) ---------------------------------------------------------------

    async def render_frame(self, number: int, tick_s: float) -> RenderedFrame | None:
        if self.worker is None or self.closed:
            return None
        tick_ms = server_ms()  # the tick, or later when the producer runs behind: what the frame's delay counts from
        offset = self.clock.offset_ms
        tick_client_ms = None if offset is None else tick_to_client_ms(tick_ms, offset)
        if self.newest is None:
            seq, pose_t_ms = None, None
            position, orientation = DEFAULT_POSITION_M, DEFAULT_ORIENTATION_XYZW
            target_t_ms = None
            lookahead_ms = self.lookahead.value_ms
        else:
            seq, pose_t_ms, position, orientation = self.newest
            lookahead_ms = self.lookahead.for_frame(pose_t_ms, tick_client_ms)
            target_t_ms = pose_t_ms + lookahead_ms
            self._lookahead_used_ms.append(lookahead_ms)
            if tick_client_ms is not None:
                self._pose_age_ms.append(tick_client_ms - pose_t_ms)
            if self.predictor is not None and self.predictor_updates > 0:
                try:
                    predicted = self.predictor.predict(target_t_ms / 1000.0)
                    position = tuple(float(v) for v in predicted.position_m)  # type: ignore[assignment]
                    orientation = tuple(float(v) for v in predicted.orientation_xyzw)  # type: ignore[assignment]
                except Exception:  # a predictor bug must not stop the video: render the newest pose
                    self.prediction_failures += 1
                    if self.prediction_failures == 1:
                        LOG.exception(
                            "session %s: predictor %s failed; rendering unpredicted poses", self.id, self.predictor_name
                        )
        pose = Pose(0.0 if target_t_ms is None else target_t_ms / 1000.0, np.array(position), np.array(orientation))
        if self._first_tick_s is None:
            self._first_tick_s = tick_s
        # volumetric playback time: from the stream's first frame, so every session starts the content at 0
        job = RenderJob(pose, self.view, t_s=tick_s - self._first_tick_s, frame_number=number)
        try:
            result = await self.worker.render(job)
        except Exception as exc:
            LOG.exception("session %s: rendering failed", self.id)
            self.send_error(m.ProtocolError("unavailable", f"rendering failed: {exc}; closing the session"))
            self.request_close(WSCloseCode.INTERNAL_ERROR, "rendering failed")
            raise
        self.metrics.frames_rendered.inc()
        render_s = result.render_s + result.convert_s
        self.metrics.render_seconds.observe(render_s)
        self._render_ms.append(render_s * 1000.0)
        record = FrameRecord(seq, pose_t_ms, lookahead_ms, position, orientation, tick_ms)  # type: ignore[arg-type]
        self.frames[number] = record
        while len(self.frames) > FRAME_RECORDS:
            self.frames.popitem(last=False)
        o = self.origin_m
        client_p = (position[0] - o[0], position[1] - o[1], position[2] - o[2])
        if self.convention == "webxr":
            out_p, out_q = mirror_z(client_p, orientation)  # type: ignore[arg-type]
        else:
            out_p, out_q = client_p, orientation
        meta = {
            "type": "frame",
            "frame": number,
            "pose_seq": seq,
            "pose_t_ms": pose_t_ms,
            "lookahead_ms": round(lookahead_ms, 3),
            "target_t_ms": target_t_ms,
            "position": list(out_p),
            "orientation": list(out_q),
        }
        return RenderedFrame(number, result.video, tick_s, render_s, meta)

    def frame_sent(self, frame: RenderedFrame, encode_s: float | None) -> None:
        now = server_ms()
        frame.meta["server_ms"] = now
        self.send(frame.meta)
        self._sent_times.append(now)
        self.metrics.frames_sent.inc()
        self.metrics.lookahead_seconds.observe(frame.meta["lookahead_ms"] / 1000.0)
        if encode_s is not None:
            self.metrics.encode_seconds.observe(encode_s)
            self._encode_ms.append(encode_s * 1000.0)

    def frame_dropped(self, frame: RenderedFrame | None, reason: str, count: int = 1) -> None:
        self.metrics.frames_dropped.labels(reason).inc(count)
        if frame is not None:
            self.frames.pop(frame.number, None)
            self.frames_dropped += count

    # ---- periodic ---------------------------------------------------------------------------------------

    async def _ping_loop(self) -> None:
        while not self.closed:
            self._ping_id += 1
            now = server_ms()
            self._pings[self._ping_id] = now
            while len(self._pings) > 32:
                self._pings.popitem(last=False)
            self.send({"type": "ping", "id": self._ping_id, "server_ms": now})
            await asyncio.sleep(self.config.ping_interval_s)

    async def _stats_loop(self) -> None:
        while not self.closed:
            await asyncio.sleep(self.config.stats_interval_s)
            await self._update_bitrate()
            self.send(self.stats())

    async def _update_bitrate(self) -> None:
        if self.sender is None:
            return
        with contextlib.suppress(Exception):
            report = await self.sender.getStats()
            sent = sum(s.bytesSent for s in report.values() if getattr(s, "type", "") == "outbound-rtp")
            now = time.monotonic()
            if self._bytes_sent is not None and now > self._bytes_sent[0]:
                self.bitrate_kbps = 8.0 * (sent - self._bytes_sent[1]) / (now - self._bytes_sent[0]) / 1000.0
            self._bytes_sent = (now, sent)

    def stats(self) -> dict[str, Any]:
        now = server_ms()
        window_ms = 1000.0
        recent = sum(1 for t in self._sent_times if t > now - window_ms)
        track = self.track
        offset = self.clock.offset_ms
        return {
            "type": "stats",
            "fps": round(recent * 1000.0 / window_ms, 2),
            "frames_rendered": track.frames_rendered if track else 0,
            "frames_sent": track.frames_sent if track else 0,
            "frames_dropped": (track.frames_stale + track.ticks_late) if track else 0,
            "frames_dropped_stale": track.frames_stale if track else 0,
            "frames_dropped_late": track.ticks_late if track else 0,
            "m2p_ms": self.lookahead.summary().to_json(),
            "lookahead_ms": round(self._lookahead_p50_ms(), 2),
            "lat_ms_fixed": self.lookahead.fixed_ms,
            "tick_to_shown_ms": self.lookahead.tick_to_shown_summary().to_json(),
            "predictor": self.predictor_name,
            "clock_offset_ms": None if offset is None else round(offset, 3),
            "rtt_ms": None if self.clock.rtt_ms is None else round(self.clock.rtt_ms, 3),
            "pose_age_ms": {"p50": _median(self._pose_age_ms)},
            "render_ms": {"p50": _median(self._render_ms)},
            "encode_ms": {"p50": _median(self._encode_ms)},
            "bitrate_kbps": None if self.bitrate_kbps is None else round(self.bitrate_kbps, 1),
            "registration_error": self._registration_summary(),
            "server_ms": now,
        }

    def _lookahead_p50_ms(self) -> float:
        """The median look-ahead of the last frames rendered (it varies per frame with the pose's age at the tick);
        the fixed one, or the fallback, before any."""
        if self.lookahead.fixed_ms is not None or not self._lookahead_used_ms:
            return self.lookahead.value_ms
        return statistics.median(self._lookahead_used_ms)

    def _registration_summary(self) -> dict[str, Any]:
        if not self._registration:
            return {"angle_deg": {"mean": None, "p95": None}, "position_m": {"mean": None, "p95": None}, "n": 0}
        angles = sorted(a for a, _ in self._registration)
        dists = sorted(d for _, d in self._registration)

        def summary(values: list[float], digits: int) -> dict[str, float]:
            return {
                "mean": round(sum(values) / len(values), digits),
                "p95": round(sorted_quantile(values, 0.95), digits),
            }

        return {"angle_deg": summary(angles, 3), "position_m": summary(dists, 5), "n": len(angles)}

    # ---- closing ----------------------------------------------------------------------------------------

    def request_close(self, code: int, reason: str) -> None:
        """End the session from inside (flood, failed peer connection): close the WebSocket after the queued
        messages; the app's handler then calls :meth:`close`."""
        if self._closing is None:
            self._closing = asyncio.ensure_future(self._close_ws(code, reason))

    async def _close_ws(self, code: int, reason: str) -> None:
        with contextlib.suppress(asyncio.QueueFull):
            self._outgoing.put_nowait(None)
        with contextlib.suppress(Exception):
            await asyncio.wait_for(self._writer, 2.0)
        with contextlib.suppress(Exception):
            await self.ws.close(code=code, message=reason.encode()[:120])

    async def close(self) -> None:
        """Release everything: tasks, track, peer connection, render worker (its thread and GL context)."""
        if self.closed:
            return
        self.closed = True
        for task in self._tasks:
            task.cancel()
        if self.track is not None:
            await self.track.wait_stopped()
        if self.pc is not None:
            with contextlib.suppress(Exception):
                await self.pc.close()
        if self.worker is not None:
            try:
                await self.worker.close()
            finally:
                self.metrics.render_workers.dec()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        self._writer.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await self._writer
        if self._closing is not None and not self._closing.done():
            self._closing.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._closing
        LOG.info("session %s: closed", self.id)


class _HelloFailed(m.ProtocolError):
    """A refused hello: answered, then the session ends."""


def _median(values: deque[float]) -> float | None:
    return round(statistics.median(values), 2) if values else None


_TYPE_NAMES = {
    m.Hello: "hello",
    m.Offer: "offer",
    m.PoseMessage: "pose",
    m.Shown: "shown",
    m.Pong: "pong",
    m.Ping: "ping",
    m.SetPredictor: "set_predictor",
    m.SetLookahead: "set_lookahead",
}
