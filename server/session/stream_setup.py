"""A session's stream, set up by two of the client's messages: the ``hello`` (the view, the stream settings and
their quality controller, foveation, the render worker, the frame planner; answered with ``welcome``) and the
``offer`` (the video track and the peer connection; answered with ``answer``; docs/protocol.md says what each field
means); then changed by the quality controller's decisions (:func:`apply_quality`)."""

from __future__ import annotations

import logging
import time
from dataclasses import replace
from typing import TYPE_CHECKING

from server import protocol as p
from server.render.worker import RenderWorker
from server.session.audio import new_track, soundtrack_for
from server.session.clock import server_ms
from server.session.planner import FramePlanner
from server.session.viewport import DEPTH_CELLS, content_viewport_for, shaped_video_size
from server.session.views import view_for_hello
from server.stream.bitrate import set_encoder_bitrate
from server.stream.foveated_stream import FoveatedStream
from server.stream.peer import answer_offer
from server.stream.session_quality import QualityDecision, hello_stream, welcome_stream
from server.stream.video_track import SteadyRateVideoTrack

if TYPE_CHECKING:
    from server.render.view import View
    from server.session.session import Session

LOG = logging.getLogger("vvcast.session")
QUALITY_LOG = logging.getLogger("vvcast.quality")


class HelloFailed(p.ProtocolError):
    """A refused hello: answered, then the session ends."""


async def on_hello(session: Session, msg: p.Hello) -> None:
    """Set the session's stream up as ``msg`` asks, start its render worker and planner, and welcome the client;
    :class:`HelloFailed` when it cannot be (a bad view, an unknown predictor, no renderer)."""
    if session.hello is not None:
        raise p.ProtocolError("bad_state", "a second 'hello' in one session", "hello")
    session.hello_received = True  # the deadline is met, though the renderer may take a while to start
    config = session.config
    name = msg.predictor or config.predictor
    predictor = session.new_predictor(name, "predictor", HelloFailed)
    client_convention = p.convention(msg.convention)
    session.codec = msg.codec or config.codec
    if msg.width is not None and msg.height is not None:
        session.width, session.height = msg.width, msg.height
    # stream settings: the frame rate, scale and bitrate asked for, and the size to start at
    quality = session.quality = hello_stream(msg, config, session.width, session.height)
    try:
        full_view = view_for_hello(msg, session.width, session.height, config.vfov_deg, client_convention)
        session.width, session.height = quality.state.width, quality.state.height
        view = session.view = replace(full_view, width=session.width, height=session.height)
    except ValueError as exc:
        raise HelloFailed("bad_field", f"hello.views: {exc}", "views") from None
    # the content viewport (docs/protocol.md): not combined with foveation, which it wins over (docs/foveation.md,
    # "With content boxes": the boxes already leave the periphery's background out, at one density)
    viewport = session.content_viewport = content_viewport_for(
        msg.content_viewport, config.content_viewport, full_view, (session.width, session.height)
    )
    session.foveation = FoveatedStream(msg.foveation if config.foveation and viewport is None else None)
    foveation_off = None  # why a hello's foveation is not applied: welcome.stream.foveation_off
    if msg.foveation is not None:
        foveation_off = "server" if not config.foveation else "content_viewport" if viewport is not None else None
    session.depth_cells = DEPTH_CELLS if msg.depth else None
    worker = RenderWorker(session.ctx.renderer_factory, name=f"vvcast-render-{session.id}")
    session.worker = worker
    session.metrics.render_workers.inc()
    try:
        await worker.start()
    except Exception as exc:
        LOG.error("session %s: renderer unavailable: %s", session.id, exc)
        raise HelloFailed("unavailable", f"the renderer could not start: {exc}", "hello") from None
    session.planner = FramePlanner(
        predictor,
        name,
        session.lookahead,
        session.clock,
        convention=client_convention,
        origin_m=msg.origin_m,
        on_registration=session.observe_registration,
        label=session.id,
    )
    session.hello = msg
    session.soundtrack = soundtrack_for(session, msg)
    LOG.info(
        "session %s: hello from %s (%s, %dx%d, %d view(s), %s, %s) renderer %s [%s]",
        session.id,
        msg.client,
        msg.convention,
        session.width,
        session.height,
        len(view.eyes),
        session.codec,
        name,
        worker.backend_name,
        worker.gl_renderer,
    )
    session.send(
        p.Welcome(
            session=session.id,
            predictor=name,
            predictors=tuple(session.ctx.predictor_names()),
            fps=quality.state.fps,
            codec=session.codec,
            width=session.width,
            height=session.height,
            lat_ms_fixed=session.lookahead.fixed_ms,
            ice_servers=session.ice_servers,
            max_message_bytes=config.max_message_bytes,
            max_messages_per_s=config.max_messages_per_s,
            server_ms=server_ms(),
            audio=None if session.soundtrack is None else session.soundtrack.welcome(msg),
            stream=_welcome_stream(session, view, foveation_off),
        )
    )
    session.start_loops()


def _welcome_stream(session: Session, view: View, foveation_off: str | None) -> dict[str, object]:
    """``welcome.stream``, with ``foveation_off`` (docs/protocol.md) when the hello asked for foveation and the
    stream is not foveated for a reason known now: ``"server"`` (``--no-foveation``) or ``"content_viewport"``."""
    assert session.quality is not None
    stream = welcome_stream(
        session.quality, session.foveation.layout(view) is not None, session.content_viewport is not None
    )
    if foveation_off is not None:
        stream["foveation_off"] = foveation_off
    return stream


async def on_offer(session: Session, msg: p.Offer) -> None:
    """Answer the client's offer: the session's video track (ticking at the stream's rate, moved by the poses'
    arrivals when the server is run so) on a new peer connection."""
    session.need_planner("offer")
    if session.pc is not None or session.track is not None:
        raise p.ProtocolError(
            "bad_state", "this session already has a peer connection (one offer per session)", "offer"
        )
    phase = session.pose_phase.adjustment_s if session.pose_phase is not None else None
    track = SteadyRateVideoTrack(session, session.stream_fps, phase=phase)
    sound = None if session.soundtrack is None else new_track(session, session.soundtrack)
    try:
        peer = await answer_offer(
            msg.sdp,
            track,
            session.codec,
            session.ice_servers,
            session.peer_state_changed,
            session.datachannel_opened,
            audio_track=sound,
        )
    except p.ProtocolError:
        track.stop()
        if sound is not None:
            sound.stop()
        raise
    session.track, session.pc, session.sender = track, peer.pc, peer.sender
    if sound is not None and peer.audio_sender is None:  # the offer has no audio m-line: no sound
        sound.stop()
        sound = None
    session.audio_track = sound
    session.send(p.Answer(peer.answer_sdp))


def apply_quality(session: Session, decision: QualityDecision) -> None:
    """Run the session's stream as its quality controller decided: the view's size, the track's rate, the
    encoder's bitrate; and count it."""
    if decision.size is not None and session.view is not None and session.content_viewport is None:
        session.width, session.height = decision.size
        session.view = replace(session.view, width=session.width, height=session.height)
    elif decision.size is not None and session.content_viewport is not None:
        # the boxes' video frame follows the pixel budget: kept at the start's size (the whole eyes at full
        # resolution), every frame rendered, read back, converted and encoded all of it, mostly black, whatever
        # the budget, and a HoloLens-2-class session with boxes fell to 17 fps where whole eyes held 59
        # and takes the boxes' shape (server/session/viewport.py shaped_video_size)
        session.content_viewport = replace(
            session.content_viewport,
            video_size=shaped_video_size(decision.size, session.viewport_boxes),
            budget_size=decision.size,
            shaped_at_s=time.monotonic(),
        )
    if decision.fps is not None and session.track is not None:
        session.track.set_fps(decision.fps)
    if session.sender is not None:
        set_encoder_bitrate(session.sender, decision.bitrate_kbps)
    state = decision.state
    if decision.change is not None:
        session.metrics.quality_changes.labels(decision.change).inc()
        if decision.change != "bitrate":
            QUALITY_LOG.info(
                "session %s: %s (%dx%d @ %g, %d kbit/s)",
                session.id,
                state.reason,
                state.width,
                state.height,
                state.fps,
                state.bitrate_kbps,
            )
    session.metrics.stream_scale.observe(state.scale)
    session.metrics.stream_fps.observe(state.fps)
    session.metrics.stream_bitrate_kbps.observe(state.bitrate_kbps)
