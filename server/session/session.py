"""One client session: the I/O around a :class:`~server.session.planner.FramePlanner`: its WebSocket control
channel (docs/protocol.md), the render worker, the peer connection with its video track and the poses' data
channel, the ping and stats loops.
Everything it owns is released by :meth:`Session.close`.

Messages are parsed and serialised by :mod:`server.protocol`; each client message type has one handler
(server/session/handlers.py; the stream is set up by the hello and the offer, server/session/stream_setup.py).
Poses, look-ahead, M2P, registration scoring and each frame's ``frame`` message are the planner's (pure,
unit-tested); the quality controller decides the stream's size, rate and bitrate and the session applies them."""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import logging
import secrets
import time
from collections import OrderedDict
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, replace
from typing import Any

from aiohttp import WSCloseCode, web
from aiortc import RTCDataChannel, RTCPeerConnection, RTCRtpSender

from predictor.base import Predictor
from server import protocol as p
from server.config import ServerConfig
from server.protocol.viewport import DepthGrid, ViewportBox
from server.render.view import View
from server.render.worker import RendererLike, RenderJob, RenderWorker
from server.session.audio import Soundtrack
from server.session.clock import ClockOffsetEstimator, server_ms
from server.session.handlers import HANDLERS, on_pose
from server.session.lookahead import LookaheadEstimator, SlidingQuantile
from server.session.metrics import ServerMetrics
from server.session.outbox import Outbox, Serialisable
from server.session.planner import FramePlanner
from server.session.pose_channel import DATACHANNEL, WEBSOCKET, PoseIntake, attach_pose_channel
from server.session.pose_phase import PosePhase
from server.session.predictor_choice import new_predictor
from server.session.rate_limit import RateLimiter, Verdict
from server.session.release import release
from server.session.statistics import SessionStatistics
from server.session.stream_setup import HelloFailed, apply_quality
from server.session.viewport import ContentViewport
from server.session.viewport import density as viewport_density
from server.stream.audio_track import SoundtrackTrack
from server.stream.foveated_stream import FoveatedStream
from server.stream.quality import QualityController
from server.stream.session_quality import quality_stats, quality_step
from server.stream.turn_credentials import session_ice_servers
from server.stream.video_track import RenderedFrame, SteadyRateVideoTrack

__all__ = ["Session", "SessionContext", "server_ms"]

LOG = logging.getLogger("vvcast.session")
PINGS_REMEMBERED = 32
RELEASE_TIMEOUT_S = 2.0  # each resource's close gets this long, so the slot is free within 5 s


@dataclass
class SessionContext:
    """What all sessions of one app share (read-only to them)."""

    config: ServerConfig
    metrics: ServerMetrics
    renderer_factory: Callable[[], RendererLike]
    make_predictor: Callable[[str], Predictor]
    predictor_names: Callable[[], list[str]]
    soundtrack: Soundtrack | None = None  # the content's sound, decoded once (None: silent, or --no-audio)


class Session:
    """One client's session, from its WebSocket's upgrade to :meth:`close` (see the module docstring)."""

    def __init__(self, ctx: SessionContext, ws: web.WebSocketResponse) -> None:
        self.ctx = ctx
        self.config = ctx.config
        self.metrics = ctx.metrics
        self.ws = ws
        self.id = secrets.token_hex(4)
        self.ice_servers = session_ice_servers(self.config, self.id)  # TURN credentials minted for this session
        self.started_ms = server_ms()
        self.limits = p.MessageLimits(self.config.max_message_bytes, self.config.max_width, self.config.max_height)
        self.rate = RateLimiter(
            self.config.max_messages_per_s,
            self.config.flood_close_per_s,
            bytes_per_s=self.config.max_bytes_per_s,
            max_message_bytes=self.config.max_message_bytes,
        )
        self.last_message_ms = self.started_ms
        self.hello: p.Hello | None = None
        self.codec = self.config.codec
        self.width = self.config.width
        self.height = self.config.height
        self.view: View | None = None  # from the hello on: the eyes rendered, at the stream's size
        self.quality: QualityController | None = None  # from the hello on (server/stream/quality.py)
        self.foveation = FoveatedStream(None)  # asked for in hello and allowed (docs/foveation.md)
        self.content_viewport: ContentViewport | None = None  # asked for in hello and allowed (docs/protocol.md)
        self.depth_cells: tuple[int, int] | None = None  # the depth grid's (rows, cols) when hello asked for it
        self.viewport_density: float | None = None  # the last content boxes' density (video px per eye px)
        self.viewport_boxes: tuple[ViewportBox, ...] | None = None  # the last frame's content boxes
        self.lookahead = LookaheadEstimator(
            min_ms=self.config.lat_min_ms,
            max_ms=self.config.lat_max_ms,
            init_ms=self.config.lat_init_ms,
            window=self.config.lat_window,
            quantile=self.config.lat_quantile,
            fixed_ms=self.config.lat_ms,
        )
        self.clock = ClockOffsetEstimator()
        self.planner: FramePlanner | None = None  # from the hello on
        self.statistics = SessionStatistics(self.metrics.video_sent_bytes)  # the video bytes sent -> /metrics
        self.worker: RenderWorker | None = None
        self.pc: RTCPeerConnection | None = None
        self.track: SteadyRateVideoTrack | None = None
        self.soundtrack: Soundtrack | None = None  # the content's sound, when this session gets it (session/audio.py)
        self.audio_track: SoundtrackTrack | None = None  # from the offer on, when the offer has an audio m-line
        self.render_lag = SlidingQuantile(self.config.lat_window)  # ms from each frame's tick to its render start
        #: the pose arrivals the ticks follow (server/session/pose_phase.py); None: ticks on the server's clock only
        self.pose_phase = PosePhase() if self.config.pose_sync else None
        self.poses = PoseIntake()  # how the poses came: WebSocket or data channel (server/session/pose_channel.py)
        self.sender: RTCRtpSender | None = None
        self.outbox = Outbox(ws)
        self._tasks: list[asyncio.Task[None]] = []
        self.pings: OrderedDict[int, float] = OrderedDict()  # outstanding pings: id -> server time sent (ms)
        self._ping_id = 0
        self._first_tick_s: float | None = None
        self.frames_dropped = 0
        self.closed = False
        self._closing: asyncio.Task[None] | None = None
        self.hello_received = False
        self._watchdog = asyncio.ensure_future(self._watch())

    @property
    def first_tick_s(self) -> float | None:
        """The server monotonic time (s) of the stream's first frame: content time 0; None before it."""
        return self._first_tick_s

    @property
    def predictor_name(self) -> str:
        return self.planner.predictor_name if self.planner is not None else self.config.predictor

    @property
    def stream_fps(self) -> float:
        """The rate the video streams at now: the quality controller's (which moves the track with it), else the
        server's default."""
        return self.quality.state.fps if self.quality is not None else self.config.fps

    # ---- outgoing ---------------------------------------------------------------------------------------

    def send(self, message: Serialisable) -> None:
        """Queue a protocol message for the client; never blocks (dropped, counted, if the client stops reading)."""
        if not self.closed:
            self.outbox.send(message)

    def send_error(self, err: p.ProtocolError) -> None:
        self.metrics.bad_input.labels(err.code).inc()
        self.send(p.ErrorMessage.of(err))

    # ---- incoming ---------------------------------------------------------------------------------------

    async def handle(self, data: str | bytes, via: str = WEBSOCKET) -> None:
        """Handle one message from the WebSocket or (``via`` ``DATACHANNEL``) the poses' data channel, which carries
        only ``pose`` messages; protocol errors are answered on the WebSocket, never raised."""
        if self.closed or self._closing is not None:
            return  # closing: the rest is not read
        self.last_message_ms = server_ms()
        verdict = self.rate.check(len(data))
        if verdict is not Verdict.ACCEPT:
            self._refuse_rate(verdict)
            return
        try:
            msg = p.parse_client_message(data, self.limits)
            if isinstance(msg, p.PoseMessage):
                on_pose(self, msg, via)
            elif via == DATACHANNEL:
                raise p.ProtocolError(
                    "bad_type", f"{p.POSE_CHANNEL_LABEL}: only 'pose' messages go on this data channel", msg.TYPE
                )
            else:
                await HANDLERS[type(msg)](self, msg)
            self.metrics.messages.labels(msg.TYPE).inc()
        except p.ProtocolError as err:
            self.send_error(err)
            if err.code in ("version", "unauthorized") or (self.hello is None and isinstance(err, HelloFailed)):
                self.request_close(WSCloseCode.POLICY_VIOLATION, err.code)
        except Exception as exc:  # a bug must cost one message, not the session or the server
            LOG.exception("session %s: failed to handle a message", self.id)
            self.send_error(p.ProtocolError("unavailable", f"internal error handling this message: {exc}"))

    def _refuse_rate(self, verdict: Verdict) -> None:
        self.metrics.bad_input.labels("rate_limited").inc()
        if verdict is Verdict.REFUSE:
            if self.rate.last_refusal == "bytes":
                limit = f"more than {self.config.max_bytes_per_s} bytes a second"
            else:
                limit = f"more than {self.config.max_messages_per_s} messages a second"
            self.send(p.ErrorMessage("rate_limited", f"{limit}; messages are being dropped"))
        elif verdict is Verdict.FLOOD:
            reason = (
                f"flood: more than {self.config.flood_close_per_s} messages refused in a second; closing the session"
            )
            self.send(p.ErrorMessage("rate_limited", reason))
            self.request_close(WSCloseCode.POLICY_VIOLATION, "flood")

    def need_planner(self, kind: str) -> FramePlanner:
        """The planner, once the hello has set it up; ``bad_state`` for a ``kind`` message before."""
        if self.hello is None or self.planner is None:
            raise p.ProtocolError("bad_state", f"'{kind}' before 'hello'", kind)
        return self.planner

    def new_predictor(self, name: str, ref: str, error: type[p.ProtocolError]) -> Predictor:
        """A new predictor ``name``; ``error`` (with ``ref``) when the server has none of that name."""
        return new_predictor(self.ctx.predictor_names, self.ctx.make_predictor, name, ref, error)

    def observe_registration(self, angle_deg: float, position_m: float) -> None:
        self.metrics.registration_error_degrees.observe(angle_deg)
        self.metrics.registration_error_meters.observe(position_m)

    # ---- the peer connection's events -------------------------------------------------------------------

    def peer_state_changed(self, state: str) -> None:
        LOG.info("session %s: peer connection %s", self.id, state)
        if state in ("failed", "closed") and not self.closed:
            self.request_close(WSCloseCode.GOING_AWAY, f"peer connection {state}")

    def datachannel_opened(self, channel: RTCDataChannel) -> None:
        """The client opened a data channel: the poses' one is read (server/session/pose_channel.py)."""

        async def _message(data: str | bytes) -> None:
            await self.handle(data, DATACHANNEL)

        if attach_pose_channel(channel, self.poses, _message, self.send_error):
            LOG.info("session %s: poses over the data channel %r", self.id, channel.label)

    # ---- frames (called by the video track) ---------------------------------------------------------------

    async def render_frame(self, number: int, tick_s: float) -> RenderedFrame | None:
        if self.worker is None or self.planner is None or self.view is None or self.closed:
            return None
        # volumetric playback time: from the stream's first frame, so every session starts the content at 0
        if self._first_tick_s is None:
            self._first_tick_s = tick_s
        layout = self.foveation.layout(self.view)
        # the tick, or later when the producer runs behind: what the frame's delay counts from
        start_ms = server_ms()
        planned = self.planner.plan(number, start_ms, layout)
        self.render_lag.add(start_ms - tick_s * 1000.0)  # the content clock's part of the delay (session/audio.py)
        view, request = self.view, None
        if self.content_viewport is not None:
            scale = 1.0 if self.quality is None else self.quality.state.scale
            view = self.content_viewport.view
            lookahead_ms = planned.message.lookahead_ms
            request = self.content_viewport.request(
                scale,
                lookahead_ms,
                self.planner.registration,
                planned.pose.position_m,
                angular_speed_deg_s=self.planner.angular_speed_deg_s(),
                hold_s=1.0 / self.stream_fps,
            )
        t_s = tick_s - self._first_tick_s
        job = RenderJob(planned.pose, view, t_s, number, layout, viewport=request, depth_cells=self.depth_cells)
        try:
            result = await self.worker.render(job)
        except Exception as exc:
            LOG.exception("session %s: rendering failed", self.id)
            self.send_error(p.ProtocolError("unavailable", f"rendering failed: {exc}; closing the session"))
            self.request_close(WSCloseCode.INTERNAL_ERROR, "rendering failed")
            raise
        self.planner.rendered(number, result.content_frame, result.viewport)
        ready = None
        if result.depth_future is not None:
            ready = asyncio.ensure_future(self._depth_reduced(number, result.depth_future))
        if result.viewport:
            self.viewport_density = viewport_density(result.viewport)
            self.viewport_boxes = result.viewport
            if self.content_viewport is not None:  # the boxes' shape moved away from the frame's: reshape it
                self.content_viewport = self.content_viewport.reshaped(result.viewport, time.monotonic()) or (
                    self.content_viewport
                )
        self.metrics.frames_rendered.inc()
        render_s = result.render_s
        self.metrics.render_seconds.observe(render_s)
        self.statistics.frame_rendered(render_s)
        if self.quality is not None:
            self.quality.frame_rendered(render_s * 1000.0)
        return RenderedFrame(number, result.video, tick_s, render_s, ready)

    async def _depth_reduced(self, number: int, depth: concurrent.futures.Future[DepthGrid]) -> None:
        """Frame ``number``'s depth grid, reduced on the render worker's depth thread, into its record (the frame's
        message carries it). A failure is logged and the frame goes without one."""
        try:
            grid = await asyncio.wrap_future(depth)
        except Exception:
            LOG.exception("session %s: frame %d's depth grid failed; the frame goes without one", self.id, number)
            return
        if self.planner is not None:
            self.planner.depth_reduced(number, grid)

    def frame_sent(self, frame: RenderedFrame, encode_s: float | None) -> None:
        """Announce the frame the encoder takes now with its ``frame`` message (from the planner's record of it)."""
        now = server_ms()
        message = None if self.planner is None else self.planner.frame_message(frame.number, server_ms=now)
        if message is not None:  # None only for a frame a client reported shown before it was sent
            self.send(message)
            self.metrics.lookahead_seconds.observe(message.lookahead_ms / 1000.0)
        self.statistics.frame_sent(now, encode_s)
        if self.quality is not None:
            self.quality.frame_sent(None if encode_s is None else encode_s * 1000.0)
        self.metrics.frames_sent.inc()
        if encode_s is not None:
            self.metrics.encode_seconds.observe(encode_s)

    def frame_dropped(self, frame: RenderedFrame | None, reason: str, count: int = 1) -> None:
        self.metrics.frames_dropped.labels(reason).inc(count)
        if frame is not None:
            if self.planner is not None:
                self.planner.forget(frame.number)
            self.frames_dropped += count

    # ---- periodic ---------------------------------------------------------------------------------------

    def start_loops(self) -> None:
        """Start pinging the client and sending it ``stats`` (from the hello on)."""
        self._tasks.append(asyncio.ensure_future(self._ping_loop()))
        self._tasks.append(asyncio.ensure_future(self._stats_loop()))

    async def _ping_loop(self) -> None:
        while not self.closed:
            self._ping_id += 1
            now = server_ms()
            self.pings[self._ping_id] = now
            while len(self.pings) > PINGS_REMEMBERED:
                self.pings.popitem(last=False)
            self.send(p.ServerPing(self._ping_id, now))
            await asyncio.sleep(self.config.ping_interval_s)

    async def _stats_loop(self) -> None:
        interval_s = self.config.stats_interval_s
        while not self.closed:
            await asyncio.sleep(interval_s)
            await self.statistics.update_bitrate(self.sender)
            if self.quality is not None:  # the quality controller's step
                if self.content_viewport is not None:  # the boxes' frame: the pixels rendered, not the budget
                    self.quality.frame_used(*self.content_viewport.video_size)
                decision = await quality_step(self.quality, interval_s, self.sender, self.statistics.bitrate_kbps)
                apply_quality(self, decision)
            self.send(self.stats())

    def stats(self) -> p.Stats:
        """The ``stats`` message now (after the hello)."""
        assert self.planner is not None
        video_size = None if self.content_viewport is None else self.content_viewport.video_size
        quality = None
        if self.quality is not None:
            layout = self.foveation.layout(self.view)
            quality = quality_stats(self.quality, layout, video_size, self.viewport_density, sender=self.sender)
        message = self.statistics.message(server_ms(), self.planner, self.track)
        audio = None if self.audio_track is None else self.audio_track.stats()
        return replace(message, poses=self.poses.to_json(), quality=quality, audio=audio)

    async def _watch(self) -> None:
        """End a session whose client never says hello (``hello_timeout_s``) or goes silent (``idle_timeout_s``:
        clients answer each ping, so silence means the client is gone or stuck)."""
        cfg = self.config
        while not self.closed and self._closing is None:
            await asyncio.sleep(min(0.5, cfg.hello_timeout_s / 4, cfg.idle_timeout_s / 4))
            now = server_ms()
            if not self.hello_received and now - self.started_ms > cfg.hello_timeout_s * 1000.0:
                self.metrics.bad_input.labels("timeout").inc()
                self.send(p.ErrorMessage("timeout", f"no 'hello' within {cfg.hello_timeout_s:g} s; closing", "hello"))
                self.request_close(WSCloseCode.POLICY_VIOLATION, "no hello")
            elif self.hello is not None and now - self.last_message_ms > cfg.idle_timeout_s * 1000.0:
                LOG.info("session %s: client silent for %.1f s; closing", self.id, (now - self.last_message_ms) / 1e3)
                self.request_close(WSCloseCode.GOING_AWAY, "client silent")

    # ---- closing ----------------------------------------------------------------------------------------

    def request_close(self, code: int, reason: str) -> None:
        """End the session from inside (flood, failed peer connection): close the WebSocket after the queued
        messages; the app's handler then calls :meth:`close`."""
        if self._closing is None:
            self._closing = asyncio.ensure_future(self._close_ws(code, reason))

    async def _close_ws(self, code: int, reason: str) -> None:
        await self.outbox.flush(2.0)
        with contextlib.suppress(Exception):
            await self.ws.close(code=code, message=reason.encode()[:120])

    async def close(self) -> None:
        """Release everything: tasks, track, peer connection, render worker (its thread and GL context). Each part
        is released on its own, with a time limit, so that one that fails or hangs never keeps the others (or the
        session's slot); never raises."""
        if self.closed:
            return
        self.closed = True
        self._watchdog.cancel()
        for task in self._tasks:
            task.cancel()
        if self.track is not None:
            await self._release("video track", self.track.wait_stopped())
        if self.audio_track is not None:
            self.audio_track.stop()
        if self.pc is not None:
            await self._release("peer connection", self.pc.close())
        if self.worker is not None:
            try:
                await self._release("render worker", self.worker.close())
            finally:
                self.metrics.render_workers.dec()
        for task in [*self._tasks, self._watchdog]:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        await self._release("outbox", self.outbox.close())
        if self._closing is not None and not self._closing.done():
            self._closing.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._closing
        LOG.info("session %s: closed", self.id)

    async def _release(self, what: str, closing: Awaitable[Any]) -> None:
        await release(f"session {self.id}: the {what}", closing, RELEASE_TIMEOUT_S)
