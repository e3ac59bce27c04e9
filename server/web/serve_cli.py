"""``vvcast serve``: the render server. Its options, and their ``VVCAST_<OPTION>`` variables, are the fields of
server/config/server_config.py (docs/server.md has the table made from them)."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import os
import signal
import ssl
import sys
from typing import Any

from server.config import ConfigError, Loaded, ServerConfig, load
from server.config.argv import add_arguments, cli_values

LOG = logging.getLogger("vvcast.serve")


def configure(parser: argparse.ArgumentParser) -> None:
    """Every option of server/config/server_config.py's table (and its ``VVCAST_<OPTION>`` in the epilog)."""
    add_arguments(parser)


def load_args(args: argparse.Namespace, environ: Any = None) -> Loaded:
    """The configuration from the parsed command line and the environment (default: os.environ), with every
    option checked, the predictor included: ConfigError naming the option as it was given."""
    loaded = load(cli_values(args), environ)
    _check_predictor(loaded)
    return loaded


def config_from_args(args: argparse.Namespace, environ: Any = None) -> ServerConfig:
    return load_args(args, environ).config


def _check_predictor(loaded: Loaded) -> None:
    from server.web.live_predictors import live_predictors

    name = loaded.config.predictor
    _, names = live_predictors()
    try:
        known = names()
    except RuntimeError as exc:
        raise ConfigError(f"{loaded.label('predictor')}: no predictor can run live: {exc}") from None
    if name not in known:
        raise ConfigError(
            f"{loaded.label('predictor')}: {name!r} is not a predictor that runs live; choose from {', '.join(known)}"
        )


def _ssl_context(config: ServerConfig) -> ssl.SSLContext | None:
    if config.cert is None or config.key is None:
        return None
    for what, path in (("--cert", config.cert), ("--key", config.key)):
        if not path.is_file():
            raise ConfigError(f"{what}: {path}: no such file")
    ctx = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    try:
        ctx.load_cert_chain(str(config.cert), str(config.key))
    except (ssl.SSLError, ValueError) as exc:
        raise ConfigError(f"--cert/--key: cannot load {config.cert} with {config.key}: {exc}") from None
    return ctx


async def _check_renderer(config: ServerConfig, asset: Any) -> str:
    """Start one renderer of ``asset`` (opens GL) and close it: fail at start-up, not later."""
    from server.render.worker import DefaultRendererFactory, RenderWorker

    # no frame cache, no mesh levels: one renderer, opened and closed
    worker = RenderWorker(DefaultRendererFactory(asset, config.backend, 0, 0), name="vvcast-render-check")
    try:
        await worker.start()
        return f"{worker.backend_name} [{worker.gl_renderer}]"
    finally:
        await worker.close()


async def serve(config: ServerConfig, stop: asyncio.Event | None = None, ready: Any = None) -> None:

    from server.asset import load as load_asset
    from server.asset.default import default_asset_path
    from server.stream.malloc_tuning import tune_malloc
    from server.stream.process_setup import configure_process
    from server.web.app import STATE, close_sessions, create_app, drain

    ssl_ctx = _ssl_context(config)
    # the asset (once, shared by sessions) before the rest of the set-up, so that a bad one is the only thing said;
    # malloc's settings before it all the same (configure_process applies them again, which changes nothing)
    tune_malloc()
    asset = await asyncio.to_thread(load_asset, config.asset or default_asset_path())
    hardware = configure_process(config)
    LOG.info("renderer: %s", await _check_renderer(config, asset))
    app = create_app(config, asset=asset, hardware=hardware, fill_cache=True)
    # before the port is open (and said to be): a SIGTERM right after the 'listening' line drains
    stop = stop or asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    from server.web.listen import listen

    runner = await listen(app, config, ssl_ctx)
    if ready is not None:
        ready(runner.addresses)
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
        loaded = load(cli_values(args))
    except ConfigError as exc:
        return _error(exc)
    config = loaded.config
    logging.basicConfig(level=config.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    logging.getLogger("aioice").setLevel(logging.WARNING)
    logging.getLogger("aiortc").setLevel(logging.WARNING)
    for warning in loaded.warnings:
        LOG.warning("%s", warning)
    try:
        _check_predictor(loaded)  # after the logging set-up: it logs the predictors that cannot run live
        processes = _processes(loaded)
        if processes > 1:
            asyncio.run(_serve_box(loaded, cli_values(args), processes))
        else:
            asyncio.run(serve(config))
    except ConfigError as exc:
        return _error(exc)
    except OSError as exc:
        print(
            f"vvcast serve: error: cannot listen on {config.host}:{config.port}: {exc.strerror or exc}",
            file=sys.stderr,
        )
        return 1
    except Exception as exc:  # the renderer could not start, the asset is bad, ...
        if type(exc).__name__ == "AssetError" and config.asset is not None:
            return _error(f"{loaded.label('asset')}: {exc}")
        if type(exc).__name__ in ("RendererUnavailable", "AssetError", "RtcSeamError"):
            return _error(exc)
        raise
    return 0


def _processes(loaded: Loaded) -> int:
    """How many worker processes ``--processes`` asks for on this box (1: this process serves, as always)."""
    if loaded.config.processes == 1:
        return 1
    from server.web.box.gpus import find_gpus
    from server.web.box.sizing import box_resources, resolve_processes

    gpus = len(find_gpus()) if loaded.config.processes is None else 0
    n = resolve_processes(
        loaded.config.processes, box_resources(), loaded.config.max_sessions, loaded.label("processes"), gpus
    )
    if loaded.config.processes is None:
        LOG.info("--processes auto: %d worker process(es) on this box (%d GPU(s) found)", n, gpus)
    return n


async def _serve_box(loaded: Loaded, cli: dict[str, Any], processes: int) -> None:
    """This process as the front of ``processes`` workers (server/web/box): each a ``vvcast serve`` with the
    same options on 127.0.0.1, plain HTTP (TLS ends here), its share of --max-sessions, and loopback ICE
    candidates as this process would have offered them."""
    from server.stream.ice import loopback_wanted
    from server.web.box.front import serve_front
    from server.web.box.gpus import assign_gpus, find_gpus, nvenc_shares, worker_env
    from server.web.box.pool import Pool, worker_argv
    from server.web.box.sizing import box_resources, session_shares

    config = loaded.config
    ssl_ctx = _ssl_context(config)
    shares = session_shares(config.max_sessions, processes)
    loopback = config.loopback_ice if config.loopback_ice is not None else loopback_wanted(config.host)
    fixed = {"host": "127.0.0.1", "port": "0", "processes": "1", "cert": "none", "key": "none"}
    fixed["loopback_ice"] = "on" if loopback else "off"
    gpus = assign_gpus(find_gpus(), processes)
    nvenc = nvenc_shares(gpus, config.nvenc_sessions)
    cores = box_resources().cores
    for index, gpu in enumerate(gpus):
        if gpu is not None:
            LOG.info("worker %d: GPU %d (%s), %s NVENC session(s)", index, gpu.index, gpu.name, nvenc[index])

    def argv(index: int) -> list[str]:
        own = {"max_sessions": str(shares[index])}
        if nvenc[index] is not None:
            own["nvenc_sessions"] = str(nvenc[index])
        return worker_argv(cli, {**fixed, **own})

    def env(index: int) -> dict[str, str]:
        return worker_env(gpus[index], processes, cores, os.environ)

    await serve_front(config, Pool(shares, argv, env=env), ssl_ctx)


def _error(message: object) -> int:
    print(f"vvcast serve: error: {message}", file=sys.stderr)
    return 2
