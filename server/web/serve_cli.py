"""``vvcast serve``: the render server. Every option also comes from ``VVCAST_<OPTION>`` (docs/server.md)."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
import ssl
import sys
from pathlib import Path
from typing import Any

from server.config import BACKENDS, CODECS, ConfigError, ServerConfig, from_sources, parse_ice_servers

LOG = logging.getLogger("vvcast.serve")


def configure(parser: argparse.ArgumentParser) -> None:
    d = ServerConfig()
    parser.epilog = (
        "Every option can also be set with an environment variable VVCAST_<OPTION> (e.g. VVCAST_TOKEN, "
        "VVCAST_PORT, VVCAST_ICE_SERVERS); options on the command line win. See docs/server.md."
    )
    a = parser.add_argument
    a("--host", help=f"address to bind (default {d.host}; 0.0.0.0 for all interfaces)")
    a("--port", type=int, help=f"TCP port (default {d.port}; 0 picks a free one)")
    a(
        "--asset",
        type=Path,
        help="the content to render: a volumetric video directory, .drc(+.png) or .glb (default: the demo asset)",
    )
    a("--predictor", help=f"default pose predictor (default {d.predictor}); clients may pick another")
    a("--fps", type=float, help=f"frames rendered and sent per second (default {d.fps:g})")
    a("--lat-ms", type=float, help="fix the look-ahead at this many ms (default: the measured M2P)")
    a("--lat-min-ms", type=float, help=f"lower bound of the measured look-ahead (default {d.lat_min_ms:g})")
    a("--lat-max-ms", type=float, help=f"upper bound of the measured look-ahead (default {d.lat_max_ms:g})")
    a(
        "--lat-init-ms",
        type=float,
        help=f"look-ahead before the first M2P measurement (default {d.lat_init_ms:g})",
    )
    a("--codec", choices=CODECS, help=f"default video codec (default {d.codec}); clients may pick another")
    a("--width", type=int, help=f"default frame width when the client gives none (default {d.width})")
    a("--height", type=int, help=f"default frame height (default {d.height})")
    a("--backend", choices=BACKENDS, help=f"OpenGL backend (default {d.backend}: EGL, else OSMesa)")
    a("--token", help="require this token on /ws and /metrics (?token= or Authorization: Bearer)")
    a("--cert", type=Path, help="TLS certificate (PEM); serves https/wss with --key")
    a("--key", type=Path, help="TLS private key (PEM)")
    a(
        "--ice-server",
        action="append",
        dest="ice_server",
        metavar="URL",
        help="a STUN/TURN server for both peers, repeatable: stun:HOST:PORT, turn:USER:PASS@HOST:PORT "
        "or a JSON list of RTCIceServer objects",
    )
    a(
        "--turn-secret-file",
        type=Path,
        help="file with the TURN relay's shared secret (coturn static-auth-secret): TURN servers given without "
        "credentials get time-limited ones minted per session (or VVCAST_TURN_SECRET; never the secret itself here)",
    )
    a("--turn-ttl-s", type=int, help=f"how long a minted TURN credential stays valid, s (default {d.turn_ttl_s})")
    a(
        "--loopback-ice",
        choices=("auto", "on", "off"),
        help="offer 127.0.0.1 ICE candidates (default auto: when "
        "bound to loopback or the machine has no other address)",
    )
    a("--bitrate-kbps", type=int, help=f"video encoder target bitrate (default {d.bitrate_kbps})")
    a(
        "--bitrate-min-kbps",
        type=int,
        help="lowest bitrate the receiver's estimate may push it to (default: fixed)",
    )
    a("--bitrate-max-kbps", type=int, help="highest bitrate (default: fixed at --bitrate-kbps)")
    a(
        "--no-foveation",
        dest="foveation",
        action="store_const",
        const=False,
        help="never pack frames foveated, even when a client asks (hello.foveation; default: as the client asks)",
    )
    a(
        "--no-pose-sync",
        dest="pose_sync",
        action="store_const",
        const=False,
        help="render on the server's own clock, not just after each pose arrives (default: in step with the poses)",
    )
    a(
        "--frame-cache-mb",
        type=float,
        help=f"keep a volumetric video's decoded frames for every session when they fit in this many MB "
        f"(default {d.frame_cache_mb:g}; 0: decode as played)",
    )
    a("--max-message-bytes", type=int, help=f"largest client message (default {d.max_message_bytes})")
    a("--max-messages-per-s", type=int, help=f"client message rate limit (default {d.max_messages_per_s})")
    a(
        "--flood-close-per-s",
        type=int,
        help=f"refused messages per second that end a session (default {d.flood_close_per_s})",
    )
    a("--max-bytes-per-s", type=int, help=f"client byte rate limit (default {d.max_bytes_per_s})")
    a(
        "--hello-timeout-s",
        type=float,
        help=f"close sockets that send no hello for this long (default {d.hello_timeout_s:g})",
    )
    a(
        "--idle-timeout-s",
        type=float,
        help=f"close sessions whose client is silent this long (default {d.idle_timeout_s:g})",
    )
    a(
        "--heartbeat-s",
        type=float,
        help=f"WebSocket ping interval; unanswered, the peer is dropped (default {d.heartbeat_s:g})",
    )
    a(
        "--allowed-origins",
        type=lambda text: tuple(p.strip() for p in text.split(",") if p.strip()),
        help="browser origins allowed on /ws besides the server's own, comma separated (e.g. https://app.example)",
    )
    a("--drain-s", type=float, help=f"on SIGTERM, how long to let sessions move to other nodes (default {d.drain_s:g})")
    a("--metrics-token", help="a separate token for /metrics (default: the server's --token)")
    a("--max-sessions", type=int, help=f"concurrent sessions (default {d.max_sessions})")
    a("--vfov-deg", type=float, help=f"default vertical field of view (default {d.vfov_deg:g})")
    a("--lat-window", type=int, help=f"M2P samples in the sliding estimate (default {d.lat_window})")
    a("--lat-quantile", type=float, help=f"quantile of the window used (default {d.lat_quantile:g})")
    a("--max-width", type=int, help=f"largest frame width a client may ask for (default {d.max_width})")
    a("--max-height", type=int, help=f"largest frame height (default {d.max_height})")
    a("--ping-interval-s", type=float, help=f"clock-sync ping period (default {d.ping_interval_s:g})")
    a("--stats-interval-s", type=float, help=f"stats message period (default {d.stats_interval_s:g})")
    a("--static-dir", type=Path, help="the web client's directory (default client_web/)")
    a("--log-level", choices=("debug", "info", "warning", "error"), help=f"default {d.log_level}")


def config_from_args(args: argparse.Namespace, environ: Any = None) -> ServerConfig:
    overrides = {k: v for k, v in vars(args).items() if k not in ("ice_server", "loopback_ice", "command")}
    if args.ice_server:
        servers: tuple = ()
        for item in args.ice_server:
            servers += parse_ice_servers(item, "--ice-server")
        overrides["ice_servers"] = servers
    if args.loopback_ice is not None:
        overrides["loopback_ice"] = {"auto": None, "on": True, "off": False}[args.loopback_ice]
        if overrides["loopback_ice"] is None:
            overrides.pop("loopback_ice")
    return from_sources(overrides, environ)


def _ssl_context(config: ServerConfig) -> ssl.SSLContext | None:
    if config.cert is None or config.key is None:
        return None
    for what, path in (("--cert", config.cert), ("--key", config.key)):
        if not path.is_file():
            raise ConfigError(f"{what}: {path} does not exist")
    ctx = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    try:
        ctx.load_cert_chain(str(config.cert), str(config.key))
    except (ssl.SSLError, ValueError) as exc:
        raise ConfigError(f"--cert/--key: cannot load {config.cert} with {config.key}: {exc}") from None
    return ctx


async def _check_renderer(config: ServerConfig, asset: Any) -> str:
    """Start one renderer of ``asset`` (opens GL) and close it: fail at start-up, not later."""
    from server.render.worker import DefaultRendererFactory, RenderWorker

    worker = RenderWorker(DefaultRendererFactory(asset, config.backend, 0), name="vvcast-render-check")
    try:
        await worker.start()
        return f"{worker.backend_name} [{worker.gl_renderer}]"
    finally:
        await worker.close()


async def serve(config: ServerConfig, stop: asyncio.Event | None = None, ready: Any = None) -> None:
    from aiohttp import web

    from server.asset import load as load_asset
    from server.asset.default import default_asset_path
    from server.stream.process_setup import configure_process
    from server.web.app import STATE, close_sessions, create_app, drain

    ssl_ctx = _ssl_context(config)
    hardware = configure_process(config)
    asset = await asyncio.to_thread(load_asset, config.asset or default_asset_path())  # once, shared by sessions
    LOG.info("renderer: %s", await _check_renderer(config, asset))
    app = create_app(config, asset=asset, hardware=hardware)
    runner = web.AppRunner(app, access_log=None, shutdown_timeout=2.0)
    await runner.setup()
    site = web.TCPSite(runner, config.host, config.port, ssl_context=ssl_ctx)
    await site.start()
    scheme = "https" if ssl_ctx else "http"
    for addr in runner.addresses:
        host, port = addr[0], addr[1]
        shown = f"[{host}]" if ":" in host else host
        print(
            f"vvcast serve: listening on {scheme}://{shown}:{port}/ (WebSocket /ws"
            f"{', token required' if config.token else ''})",
            flush=True,
        )
    if ready is not None:
        ready(runner.addresses)
    stop = stop or asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    try:
        await stop.wait()
    finally:
        print("vvcast serve: shutting down", flush=True)
        # drain: no new sessions, every client asked to move (close 1012) and given drain_s to go; then the rest
        # hear 1001 "server shutdown" at once instead of timing out
        if config.drain_s > 0:
            await drain(app[STATE], config.drain_s)
        await close_sessions(app)
        await runner.cleanup()


def run(args: argparse.Namespace) -> int:
    try:
        config = config_from_args(args)
    except ConfigError as exc:
        print(f"vvcast serve: error: {exc}", file=sys.stderr)
        return 2
    logging.basicConfig(level=config.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    logging.getLogger("aioice").setLevel(logging.WARNING)
    logging.getLogger("aiortc").setLevel(logging.WARNING)
    try:
        asyncio.run(serve(config))
    except ConfigError as exc:
        print(f"vvcast serve: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(
            f"vvcast serve: error: cannot listen on {config.host}:{config.port}: {exc.strerror or exc}",
            file=sys.stderr,
        )
        return 1
    except Exception as exc:  # the renderer could not start, the asset is bad, ...
        if type(exc).__name__ in ("RendererUnavailable", "AssetError"):
            print(f"vvcast serve: error: {exc}", file=sys.stderr)
            return 2
        raise
    return 0
