"""The aiohttp application: the web client (client_web/, including its node_modules/) at ``/``, the session
WebSocket at ``/ws`` (signalling included, docs/protocol.md), ``/healthz`` and ``/metrics``.

Each app owns its state (sessions, metrics registry); nothing is global, so tests may run several apps in one
process. :func:`create_app` applies the process-wide media set-up of :func:`configure_process` (DTLS cap,
loopback ICE, bitrate, VP8 settings; idempotent, the last app's bitrate wins) so every app serves as ``vvcast
serve`` does; ``vvcast serve`` also picks the GPU/encoders first (server/stream/hwaccel.py).
"""

from __future__ import annotations

import hmac
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from aiohttp import WSCloseCode, WSMsgType, web

from server.config import ServerConfig
from server.render.worker import RendererLike, default_renderer_factory
from server.session.session import Session, SessionContext, server_ms
from server.web.metrics import ServerMetrics

LOG = logging.getLogger("vvcast.app")
REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_STATIC_DIR = REPO_ROOT / "client_web"


@dataclass
class AppState:
    config: ServerConfig
    metrics: ServerMetrics
    context: SessionContext
    sessions: set[Session] = field(default_factory=set)
    hardware: Any = None


STATE = web.AppKey("vvcast_state", AppState)


def _predictor_registry() -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The registry's predictors that can run live, i.e. be built with no options (found once, on first use;
    e.g. ``autoreg`` needs a training trace and is left out, with the reason logged)."""
    usable: list[str] = []

    def make(name: str) -> Any:
        from predictor.registry import make_predictor

        return make_predictor(name)

    def names() -> list[str]:
        if not usable:
            from predictor.registry import available_predictors

            for name in available_predictors():
                try:
                    make(name)
                except Exception as exc:  # any failure means "not usable live"
                    LOG.warning("predictor %s cannot run live: %s", name, exc)
                else:
                    usable.append(name)
            if not usable:
                raise RuntimeError("no predictor of predictor.registry can be built without options")
        return list(usable)

    return make, names


def create_app(
    config: ServerConfig | None = None,
    *,
    renderer_factory: Callable[[], RendererLike] | None = None,
    hardware: Any = None,
    configure: bool = True,
) -> web.Application:
    """The server app for ``config``. ``renderer_factory`` defaults to the real Renderer with the configured
    asset and backend; ``hardware`` (server.stream.hwaccel.HardwareInfo) is exported in /metrics when given."""
    config = config or ServerConfig()
    if configure:
        configure_process(config, hardware=False)
    metrics = ServerMetrics()
    make_predictor, predictor_names = _predictor_registry()
    context = SessionContext(
        config=config,
        metrics=metrics,
        renderer_factory=renderer_factory or default_renderer_factory(config.asset, config.backend),
        make_predictor=make_predictor,
        predictor_names=predictor_names,
    )
    state = AppState(config, metrics, context, hardware=hardware)
    if hardware is not None:
        metrics.set_hardware(hardware)
    app = web.Application()
    app[STATE] = state
    app.router.add_get("/ws", ws_handler)
    app.router.add_get("/healthz", healthz)
    app.router.add_get("/metrics", metrics_handler)
    static_dir = config.static_dir or DEFAULT_STATIC_DIR
    app.router.add_get("/", _index_handler(static_dir))
    if static_dir.is_dir():
        app.router.add_static("/", static_dir, show_index=False, follow_symlinks=True)
    else:
        LOG.warning("no web client: %s is not a directory", static_dir)
    app.on_shutdown.append(_close_sessions)
    return app


def authorized(request: web.Request, token: str | None) -> bool:
    """The token from ``?token=`` or ``Authorization: Bearer``; constant-time comparison."""
    if token is None:
        return True
    given = request.query.get("token")
    header = request.headers.get("Authorization", "")
    if given is None and header.lower().startswith("bearer "):
        given = header[7:].strip()
    return given is not None and hmac.compare_digest(given.encode(), token.encode())


def _unauthorized() -> web.HTTPUnauthorized:
    return web.HTTPUnauthorized(
        text="unauthorized: this server needs its token (?token=TOKEN or Authorization: Bearer TOKEN)\n",
        headers={"WWW-Authenticate": 'Bearer realm="vvcast"'},
    )


async def ws_handler(request: web.Request) -> web.StreamResponse:
    state = request.app[STATE]
    config = state.config
    if not authorized(request, config.token):
        state.metrics.bad_input.labels("unauthorized").inc()
        raise _unauthorized()
    if len(state.sessions) >= config.max_sessions:
        raise web.HTTPServiceUnavailable(text=f"busy: {config.max_sessions} sessions already open\n")
    # aiohttp closes the socket on frames over max_msg_size: keep that as the hard limit far above ours, so an
    # oversized message gets a `too_large` error and the session goes on
    ws = web.WebSocketResponse(max_msg_size=max(16 * config.max_message_bytes, 1 << 20), heartbeat=20.0)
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
        await session.close()
        state.sessions.discard(session)
        state.metrics.sessions.dec()
        if not ws.closed:
            await ws.close()
    return ws


async def healthz(request: web.Request) -> web.Response:
    state = request.app[STATE]
    hw = state.hardware
    body = {
        "status": "ok",
        "sessions": len(state.sessions),
        "max_sessions": state.config.max_sessions,
        "server_ms": server_ms(),
        "hardware": hw.as_labels() if hasattr(hw, "as_labels") else None,
    }
    return web.json_response(body)


async def metrics_handler(request: web.Request) -> web.Response:
    state = request.app[STATE]
    if not authorized(request, state.config.token):
        raise _unauthorized()
    return web.Response(body=state.metrics.exposition(), headers={"Content-Type": ServerMetrics.CONTENT_TYPE})


def _index_handler(static_dir: Path) -> Callable[[web.Request], Any]:
    async def index(request: web.Request) -> web.StreamResponse:
        page = static_dir / "index.html"
        if not page.is_file():
            raise web.HTTPNotFound(text=f"no web client here: {page} is missing\n")
        return web.FileResponse(page)

    return index


async def _close_sessions(app: web.Application) -> None:
    state = app[STATE]
    for session in list(state.sessions):
        await session.ws.close(code=WSCloseCode.GOING_AWAY, message=b"server shutdown")
        await session.close()


def detect_hardware() -> Any:
    """server.stream.hwaccel's HardwareInfo with its encoders configured, or None without that module."""
    try:
        from server.stream import hwaccel
    except ImportError as exc:
        LOG.warning("hardware detection unavailable (server.stream.hwaccel: %s); using aiortc's own encoders", exc)
        return None
    info = hwaccel.detect_hardware()
    hwaccel.configure_encoders(info)
    LOG.info("hardware: %s", info.summary() if hasattr(info, "summary") else info)
    for reason in getattr(info, "reasons", ()):
        LOG.info("hardware: %s", reason)
    return info


def configure_process(config: ServerConfig, *, hardware: bool = True) -> Any:
    """Process-wide start-up set-up for serving ``config``: DTLS capped at 1.2, loopback ICE candidates when
    bound to loopback (or forced by ``loopback_ice``), encoder bitrates, VP8 without the denoiser, and
    (``hardware``) the GPU/encoder choice. Returns the HardwareInfo (or None). Idempotent; call before the
    first session."""
    from server.stream.bitrate import configure_bitrate
    from server.stream.dtls import cap_dtls_at_1_2
    from server.stream.encoder_tuning import install_vp8_encoder
    from server.stream.ice import prepare_loopback_ice

    cap_dtls_at_1_2()
    if prepare_loopback_ice(config.host, config.loopback_ice):
        LOG.info("ICE: loopback candidates on (bound to %s)", config.host)
    lo, hi = config.bitrate_bounds_kbps
    configure_bitrate(config.bitrate_kbps, lo, hi)
    info = detect_hardware() if hardware else None
    install_vp8_encoder()  # after hwaccel, which may re-point aiortc's get_encoder
    return info
