"""One client session: the I/O around a :class:`~server.session.planner.FramePlanner`: its WebSocket control
channel (docs/protocol.md), the render worker, the peer connection with its video track and the poses' data
channel, the ping and stats loops.
Everything it owns is released by :meth:`Session.close`.

Messages are parsed and serialised by :mod:`server.protocol`; each client message type has one handler
(``_HANDLERS``). Poses, look-ahead, M2P and registration scoring are the planner's (pure, unit-tested)."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import secrets
import time
from collections import OrderedDict
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, replace
from typing import Any

from aiohttp import WSCloseCode, web

from predictor.base import Predictor
from server import protocol as p
from server.config import ServerConfig
from server.render.worker import RendererLike, RenderJob, RenderWorker
from server.session.clock import ClockOffsetEstimator
from server.session.lookahead import LookaheadEstimator
from server.session.metrics import ServerMetrics
from server.session.outbox import Outbox
from server.session.planner import FramePlanner
from server.session.pose_channel import DATACHANNEL, WEBSOCKET, PoseIntake, attach_pose_channel
from server.session.pose_phase import PosePhase
from server.session.predictor_choice import new_predictor
from server.session.rate_limit import RateLimiter, Verdict
from server.session.release import release
from server.session.statistics import SessionStatistics
from server.session.views import view_for_hello
from server.stream.foveated_stream import FoveatedStream
from server.stream.peer import answer_offer
from server.stream.quality import QualityController
from server.stream.session_quality import adapt_stream, hello_stream, quality_stats, welcome_stream
from server.stream.turn_credentials import session_ice_servers
from server.stream.video_track import RenderedFrame, SteadyRateVideoTrack

LOG = logging.getLogger("vvcast.session")
PINGS_REMEMBERED = 32
RELEASE_TIMEOUT_S = 2.0  # each resource's close gets this long, so the slot is free within 5 s


def server_ms() -> float:
    """The server's clock for the wire: monotonic, ms."""
    return time.monotonic() * 1000.0


@dataclass
class SessionContext:
    """What all sessions of one app share (read-only to them)."""

    config: ServerConfig
    metrics: ServerMetrics
    renderer_factory: Callable[[], RendererLike]
    make_predictor: Callable[[str], Predictor]
    predictor_names: Callable[[], list[str]]


class _HelloFailed(p.ProtocolError):
    """A refused hello: answered, then the session ends."""


class Session:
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
        self.view: Any = None
        self.quality: QualityController | None = None  # from the hello on (server/stream/quality.py)
        self.foveation = FoveatedStream(None)  # asked for in hello and allowed (docs/foveation.md)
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
        self.statistics = SessionStatistics(self.metrics.video_sent_bytes)  # issue 19: bytes -> /metrics
        self.worker: RenderWorker | None = None
        self.pc: Any = None
        self.track: SteadyRateVideoTrack | None = None
        #: the pose arrivals the ticks follow (server/session/pose_phase.py); None: ticks on the server's clock only
        self.pose_phase = PosePhase() if self.config.pose_sync else None
        self.poses = PoseIntake()  # how the poses came: WebSocket or data channel (server/session/pose_channel.py)
        self.sender: Any = None
        self.outbox = Outbox(ws)
        self._tasks: list[asyncio.Task[None]] = []
        self._pings: OrderedDict[int, float] = OrderedDict()
        self._ping_id = 0
        self._first_tick_s: float | None = None
        self.frames_dropped = 0
        self.closed = False
        self._closing: asyncio.Task[None] | None = None
        self._hello_received = False
        self._watchdog = asyncio.ensure_future(self._watch())

    @property
    def predictor_name(self) -> str:
        return self.planner.predictor_name if self.planner is not None else self.config.predictor

    # ---- outgoing ---------------------------------------------------------------------------------------

    def send(self, message: Any) -> None:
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
                self._on_pose(msg, via)
            elif via == DATACHANNEL:
                raise p.ProtocolError(
                    "bad_type", f"{p.POSE_CHANNEL_LABEL}: only 'pose' messages go on this data channel", msg.TYPE
                )
            else:
                await _HANDLERS[type(msg)](self, msg)
            self.metrics.messages.labels(msg.TYPE).inc()
        except p.ProtocolError as err:
            self.send_error(err)
            if err.code in ("version", "unauthorized") or (self.hello is None and isinstance(err, _HelloFailed)):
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

    def _need_planner(self, kind: str) -> FramePlanner:
        if self.hello is None or self.planner is None:
            raise p.ProtocolError("bad_state", f"'{kind}' before 'hello'", kind)
        return self.planner

    def _predictor(self, name: str, ref: str, error: type[p.ProtocolError]) -> Predictor:
        return new_predictor(self.ctx.predictor_names, self.ctx.make_predictor, name, ref, error)

    async def _on_hello(self, msg: p.Hello) -> None:
        if self.hello is not None:
            raise p.ProtocolError("bad_state", "a second 'hello' in one session", "hello")
        self._hello_received = True  # the deadline is met, though the renderer may take a while to start
        name = msg.predictor or self.config.predictor
        predictor = self._predictor(name, "predictor", _HelloFailed)
        client_convention = p.convention(msg.convention)
        self.codec = msg.codec or self.config.codec
        if msg.width is not None and msg.height is not None:
            self.width, self.height = msg.width, msg.height
        # stream settings (issue 15): the frame rate, scale and bitrate asked for, and the size to start at
        self.quality = hello_stream(msg, self.config, self.width, self.height)
        self.foveation = FoveatedStream(msg.foveation if self.config.foveation else None)
        try:
            self.view = view_for_hello(msg, self.width, self.height, self.config.vfov_deg, client_convention)
            self.width, self.height = self.quality.state.width, self.quality.state.height
            self.view = replace(self.view, width=self.width, height=self.height)
        except ValueError as exc:
            raise _HelloFailed("bad_field", f"hello.views: {exc}", "views") from None
        worker = RenderWorker(self.ctx.renderer_factory, name=f"vvcast-render-{self.id}")
        self.worker = worker
        self.metrics.render_workers.inc()
        try:
            await worker.start()
        except Exception as exc:
            LOG.error("session %s: renderer unavailable: %s", self.id, exc)
            raise _HelloFailed("unavailable", f"the renderer could not start: {exc}", "hello") from None
        self.planner = FramePlanner(
            predictor,
            name,
            self.lookahead,
            self.clock,
            convention=client_convention,
            origin_m=msg.origin_m,
            on_registration=self._observe_registration,
            label=self.id,
        )
        self.hello = msg
        LOG.info(
            "session %s: hello from %s (%s, %dx%d, %d view(s), %s, %s) renderer %s [%s]",
            self.id,
            msg.client,
            msg.convention,
            self.width,
            self.height,
            len(self.view.eyes),
            self.codec,
            name,
            worker.backend_name,
            worker.gl_renderer,
        )
        self.send(
            p.Welcome(
                session=self.id,
                predictor=name,
                predictors=tuple(self.ctx.predictor_names()),
                fps=self.quality.state.fps,
                codec=self.codec,
                width=self.width,
                height=self.height,
                lat_ms_fixed=self.lookahead.fixed_ms,
                ice_servers=self.ice_servers,
                max_message_bytes=self.config.max_message_bytes,
                max_messages_per_s=self.config.max_messages_per_s,
                server_ms=server_ms(),
                stream=welcome_stream(self.quality, self.foveation.layout(self.view) is not None),
            )
        )
        self._tasks.append(asyncio.ensure_future(self._ping_loop()))
        self._tasks.append(asyncio.ensure_future(self._stats_loop()))

    async def _on_offer(self, msg: p.Offer) -> None:
        self._need_planner("offer")
        if self.pc is not None or self.track is not None:
            raise p.ProtocolError(
                "bad_state", "this session already has a peer connection (one offer per session)", "offer"
            )
        fps = self.quality.state.fps if self.quality else self.config.fps
        phase = self.pose_phase.adjustment_s if self.pose_phase is not None else None
        track = SteadyRateVideoTrack(self, fps, phase=phase)
        try:
            peer = await answer_offer(
                msg.sdp, track, self.codec, self.ice_servers, self._peer_state, self._on_datachannel
            )
        except p.ProtocolError:
            track.stop()
            raise
        self.track, self.pc, self.sender = track, peer.pc, peer.sender
        self.send(p.Answer(peer.answer_sdp))

    def _peer_state(self, state: str) -> None:
        LOG.info("session %s: peer connection %s", self.id, state)
        if state in ("failed", "closed") and not self.closed:
            self.request_close(WSCloseCode.GOING_AWAY, f"peer connection {state}")

    def _on_datachannel(self, channel: Any) -> None:
        """The client opened a data channel: the poses' one is read (server/session/pose_channel.py)."""

        async def _message(data: str | bytes) -> None:
            await self.handle(data, DATACHANNEL)

        if attach_pose_channel(channel, self.poses, _message, self.send_error):
            LOG.info("session %s: poses over the data channel %r", self.id, channel.label)

    def _on_pose(self, msg: p.PoseMessage, via: str) -> None:
        planner = self._need_planner("pose")
        try:
            planner.on_pose(msg)
        except p.ProtocolError as err:
            # with a poses' channel open, poses come unordered (and the WebSocket's may lag behind the channel's):
            # one older than the newest is late, dropped and counted, not a client's mistake
            if err.code != "stale_pose" or (via == WEBSOCKET and self.poses.channels_open == 0):
                raise
            self.poses.late += 1
            self.metrics.poses_late.inc()
            return
        self.poses.taken(via)
        self.metrics.poses_received.labels(via).inc()
        if self.pose_phase is not None:
            self.pose_phase.pose_arrived(time.monotonic())

    async def _on_shown(self, msg: p.Shown) -> None:
        report = self._need_planner("shown").on_shown(msg)
        if report.m2p_ms is not None:
            self.metrics.m2p_seconds.observe(report.m2p_ms / 1000.0)

    def _observe_registration(self, angle_deg: float, position_m: float) -> None:
        self.metrics.registration_error_degrees.observe(angle_deg)
        self.metrics.registration_error_meters.observe(position_m)

    async def _on_pong(self, msg: p.Pong) -> None:
        sent = self._pings.pop(msg.id, None)
        if sent is None:
            raise p.ProtocolError("bad_field", f"pong.id {msg.id} answers no outstanding ping", "id")
        try:
            self.clock.add(sent, msg.client_ms, server_ms())
        except ValueError as exc:
            raise p.ProtocolError("bad_field", f"pong: {exc}", "client_ms") from None

    async def _on_ping(self, msg: p.Ping) -> None:
        self.send(p.ServerPong(msg.id, server_ms(), msg.client_ms))

    async def _on_set_predictor(self, msg: p.SetPredictor) -> None:
        planner = self._need_planner("set_predictor")
        planner.set_predictor(self._predictor(msg.name, "name", p.ProtocolError), msg.name)
        LOG.info("session %s: predictor -> %s", self.id, msg.name)

    async def _on_set_lookahead(self, msg: p.SetLookahead) -> None:
        self._need_planner("set_lookahead").fix_lookahead(msg.lat_ms)

    # ---- frames (called by the video track) ---------------------------------------------------------------

    async def render_frame(self, number: int, tick_s: float) -> RenderedFrame | None:
        if self.worker is None or self.planner is None or self.closed:
            return None
        # the tick, or later when the producer runs behind: what the frame's delay counts from
        planned = self.planner.plan(number, server_ms())
        if self._first_tick_s is None:
            self._first_tick_s = tick_s
        # volumetric playback time: from the stream's first frame, so every session starts the content at 0
        layout = self.foveation.layout(self.view)
        job = RenderJob(planned.pose, self.view, tick_s - self._first_tick_s, number, layout)
        try:
            result = await self.worker.render(job)
        except Exception as exc:
            LOG.exception("session %s: rendering failed", self.id)
            self.send_error(p.ProtocolError("unavailable", f"rendering failed: {exc}; closing the session"))
            self.request_close(WSCloseCode.INTERNAL_ERROR, "rendering failed")
            raise
        self.metrics.frames_rendered.inc()
        render_s = result.render_s
        self.metrics.render_seconds.observe(render_s)
        self.statistics.frame_rendered(render_s)
        if self.quality is not None:
            self.quality.frame_rendered(render_s * 1000.0)
        meta = replace(planned.message, foveation=layout, content_frame=result.content_frame)
        return RenderedFrame(number, result.video, tick_s, render_s, meta)

    def frame_sent(self, frame: RenderedFrame, encode_s: float | None) -> None:
        now = server_ms()
        message = replace(frame.meta, server_ms=now)
        self.send(message)
        self.statistics.frame_sent(now, encode_s)
        if self.quality is not None:
            self.quality.frame_sent(None if encode_s is None else encode_s * 1000.0)
        self.metrics.frames_sent.inc()
        self.metrics.lookahead_seconds.observe(message.lookahead_ms / 1000.0)
        if encode_s is not None:
            self.metrics.encode_seconds.observe(encode_s)

    def frame_dropped(self, frame: RenderedFrame | None, reason: str, count: int = 1) -> None:
        self.metrics.frames_dropped.labels(reason).inc(count)
        if frame is not None:
            if self.planner is not None:
                self.planner.forget(frame.number)
            self.frames_dropped += count

    # ---- periodic ---------------------------------------------------------------------------------------

    async def _ping_loop(self) -> None:
        while not self.closed:
            self._ping_id += 1
            now = server_ms()
            self._pings[self._ping_id] = now
            while len(self._pings) > PINGS_REMEMBERED:
                self._pings.popitem(last=False)
            self.send(p.ServerPing(self._ping_id, now))
            await asyncio.sleep(self.config.ping_interval_s)

    async def _stats_loop(self) -> None:
        while not self.closed:
            await asyncio.sleep(self.config.stats_interval_s)
            await self.statistics.update_bitrate(self.sender)
            await adapt_stream(self, self.config.stats_interval_s)  # the quality controller's step
            self.send(self.stats())

    def stats(self) -> p.Stats:
        """The ``stats`` message now (after the hello)."""
        assert self.planner is not None
        quality = None if self.quality is None else quality_stats(self.quality, self.foveation.layout(self.view))
        message = self.statistics.message(server_ms(), self.planner, self.track)
        return replace(message, poses=self.poses.to_json(), quality=quality)

    async def _watch(self) -> None:
        """End a session whose client never says hello (``hello_timeout_s``) or goes silent (``idle_timeout_s``:
        clients answer each ping, so silence means the client is gone or stuck)."""
        cfg = self.config
        while not self.closed and self._closing is None:
            await asyncio.sleep(min(0.5, cfg.hello_timeout_s / 4, cfg.idle_timeout_s / 4))
            now = server_ms()
            if not self._hello_received and now - self.started_ms > cfg.hello_timeout_s * 1000.0:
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


_HANDLERS: dict[type, Callable[[Session, Any], Awaitable[None]]] = {
    p.Hello: Session._on_hello,
    p.Offer: Session._on_offer,
    p.Shown: Session._on_shown,
    p.Pong: Session._on_pong,
    p.Ping: Session._on_ping,
    p.SetPredictor: Session._on_set_predictor,
    p.SetLookahead: Session._on_set_lookahead,
}
