"""The aiohttp application: the web client (client_web/, including its node_modules/) at ``/``, the session
WebSocket at ``/ws`` (signalling included, docs/protocol.md), ``/healthz`` and ``/metrics``.

Each app owns its state (sessions, metrics registry); nothing is global, so tests may run several apps in one
process. :func:`create_app` applies the process-wide media set-up of
:func:`~server.stream.process_setup.configure_process` (DTLS cap, loopback ICE, bitrate, VP8 settings; idempotent,
the last app's bitrate wins) so every app serves as ``vvcast serve`` does; ``vvcast serve`` also picks the
GPU/encoders first (server/stream/hwaccel.py).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable
from typing import Any

from aiohttp import WSCloseCode, WSMsgType, web

from server.asset import load as load_asset
from server.asset.default import default_asset_path
from server.config import ServerConfig
from server.render.worker import DefaultRendererFactory, RendererLike
from server.session.audio import load_soundtrack
from server.session.metrics import ServerMetrics
from server.session.session import Session, SessionContext
from server.stream.process_setup import configure_process
from server.web.auth import authorized, forbidden_origin, origin_allowed, unauthorized
from server.web.health import healthz, metrics_handler, readyz
from server.web.live_predictors import live_predictors
from server.web.state import STATE, AppState
from server.web.static import add_static_routes, security_headers

LOG = logging.getLogger("vvcast.app")


def create_app(
    config: ServerConfig | None = None,
    *,
    renderer_factory: Callable[[], RendererLike] | None = None,
    asset: Any = None,
    hardware: Any = None,
    configure: bool = True,
    fill_cache: bool = False,
) -> web.Application:
    """The server app for ``config``. ``renderer_factory`` defaults to the real Renderer with ``asset`` (an
    already loaded asset), else the configured one (the default asset, server.asset.default, when none is
    configured), loaded once here and shared by every session's renderer (it is immutable; loading it per session
    cost 1.2 s of each session's start); ``hardware`` (server.stream.hwaccel.HardwareInfo) is exported in /metrics
    when given. ``fill_cache``: decode a volumetric video's frames into the server's decoded-frame cache as the
    app starts, in the background (``vvcast serve`` does; server/render/frame_cache.py ``CacheFill``)."""
    config = config or ServerConfig()
    if configure:
        configure_process(config, hardware=False)
    metrics = ServerMetrics()
    from server.rtc.nvenc_sessions import SESSIONS as encoder_sessions  # the process's streams by encoder

    metrics.registry.register(encoder_sessions)
    make_predictor, predictor_names = live_predictors()
    if renderer_factory is None:
        if asset is None:
            asset = load_asset(config.asset or default_asset_path())
        factory = DefaultRendererFactory(asset, config.backend, config.frame_cache_mb, config.mesh_lod_error_px)
        if factory.frame_cache is not None:
            metrics.watch_frame_cache(factory.frame_cache)
        renderer_factory = factory
        if fill_cache:
            factory.fill_cache()
    context = SessionContext(
        config=config,
        metrics=metrics,
        renderer_factory=renderer_factory,
        make_predictor=make_predictor,
        predictor_names=predictor_names,
        soundtrack=load_soundtrack(asset, config.audio),  # decoded once for every session
    )
    state = AppState(config, metrics, context, hardware=hardware)
    if hardware is not None:
        metrics.set_hardware(hardware)
    app = web.Application(middlewares=[security_headers])
    app[STATE] = state
    app.router.add_get("/ws", ws_handler)
    app.router.add_get("/healthz", healthz)
    app.router.add_get("/readyz", readyz)
    app.router.add_get("/metrics", metrics_handler)
    add_static_routes(app, config.static_dir)
    app.on_shutdown.append(close_sessions)
    close_factory = getattr(renderer_factory, "close", None)
    if callable(close_factory):

        async def stop_building(_: web.Application) -> None:
            close_factory()

        app.on_cleanup.append(stop_building)
    return app


async def ws_handler(request: web.Request) -> web.StreamResponse:
    state = request.app[STATE]
    config = state.config
    if not authorized(request, config.token):
        state.metrics.bad_input.labels("unauthorized").inc()
        raise unauthorized()
    if not origin_allowed(request, config.allowed_origins):
        state.metrics.bad_input.labels("forbidden_origin").inc()
        raise forbidden_origin(request.headers.get("Origin", ""))
    if state.draining:
        raise web.HTTPServiceUnavailable(text="draining: this node takes no new sessions; connect again\n")
    if len(state.sessions) >= config.max_sessions:
        raise web.HTTPServiceUnavailable(text=f"full: {config.max_sessions} sessions already open\n")
    # aiohttp closes the socket on frames over max_msg_size: keep that as the hard limit far above ours, so an
    # oversized message gets a `too_large` error and the session goes on
    ws = web.WebSocketResponse(max_msg_size=max(16 * config.max_message_bytes, 1 << 20), heartbeat=config.heartbeat_s)
    await ws.prepare(request)
    session = Session(state.context, ws)
    state.sessions.add(session)
    state.metrics.sessions.inc()
    state.metrics.sessions_total.inc()
    LOG.info("session %s: WebSocket from %s", session.id, request.remote)
    try:
        async for msg in ws:
            if msg.type in (WSMsgType.TEXT, WSMsgType.BINARY):
                await session.handle(msg.data)
            elif msg.type == WSMsgType.ERROR:
                LOG.info("session %s: WebSocket error %s", session.id, ws.exception())
                break
    finally:
        try:
            await session.close()  # never raises; each part has its own time limit
        finally:
            state.sessions.discard(session)
            state.metrics.sessions.dec()
            if not ws.closed:
                with contextlib.suppress(Exception):
                    await ws.close()
    return ws


async def drain(state: AppState, grace_s: float) -> None:
    """Stop taking sessions (``/readyz`` and ``/ws`` answer 503), ask every client to move (close 1012, "service
    restart": clients reconnect, through the front door, to another node), and wait up to ``grace_s`` for the
    sessions to end."""
    state.draining = True
    sessions = list(state.sessions)
    LOG.info("draining: %d session(s) asked to move", len(sessions))
    await asyncio.gather(
        *(s.ws.close(code=WSCloseCode.SERVICE_RESTART, message=b"draining: reconnect") for s in sessions),
        return_exceptions=True,
    )
    deadline = asyncio.get_running_loop().time() + grace_s
    while state.sessions and asyncio.get_running_loop().time() < deadline:
        await asyncio.sleep(0.05)


async def close_sessions(app: web.Application) -> None:
    """Close every session: its client hears 1001 "server shutdown" first (all at once), then each is released."""
    state = app[STATE]
    sessions = list(state.sessions)
    await asyncio.gather(
        *(s.ws.close(code=WSCloseCode.GOING_AWAY, message=b"server shutdown") for s in sessions),
        return_exceptions=True,
    )
    await asyncio.gather(*(s.close() for s in sessions), return_exceptions=True)
