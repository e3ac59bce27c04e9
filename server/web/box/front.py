"""The front of a box of several workers: the one port and URL (TLS, the token, the Origin check and the web
client as a single ``vvcast serve`` has them), ``/ws`` relayed to the worker placement picks, and ``/readyz``,
``/healthz`` and ``/metrics`` for the whole box. It polls every worker's /readyz (sessions, draining, CPU time)
every POLL_S. The workers are told the token and check it too (the front passes it on), and listen on 127.0.0.1
only; the Origin is checked here, against the box's address, and not passed on."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
from typing import Any

import aiohttp
from aiohttp import web

from server.config import ServerConfig
from server.session.metrics import ServerMetrics
from server.session.session import server_ms
from server.web.auth import authorized, forbidden_origin, origin_allowed, unauthorized
from server.web.box.metrics_sum import box_exposition
from server.web.box.placement import WorkerLoad, choose, wait_for_restart
from server.web.box.pool import Pool, Worker
from server.web.box.relay import relay
from server.web.listen import listen
from server.web.static import add_static_routes, security_headers

LOG = logging.getLogger("vvcast.box")
POLL_S = 0.5  # how often each worker's /readyz is read (its load for placement, the box's /readyz)
WORKER_HTTP_S = 2.0  # a worker's /readyz or /metrics answer within this, or it is taken as not answering
RESTART_WAIT_S = 8.0  # the longest a new session waits for a worker that is being started again (placement.py)
RESTART_POLL_S = 0.05


class Box:
    """The front's state: its configuration, its workers, whether it drains, its client to the workers."""

    def __init__(self, config: ServerConfig, pool: Pool) -> None:
        self.config = config
        self.pool = pool
        self.draining = False
        self.http: aiohttp.ClientSession | None = None
        self.relays: set[web.WebSocketResponse] = set()

    @property
    def workers(self) -> list[Worker]:
        return self.pool.workers

    def loads(self) -> list[WorkerLoad]:
        return [
            WorkerLoad(w.index, w.up, w.sessions, w.max_sessions, w.cpu_share, w.draining, w.coming_back)
            for w in self.workers
        ]

    @property
    def ready(self) -> bool:
        return not self.draining and choose(self.loads()) is not None

    def body(self, status: str) -> dict[str, Any]:
        up = [w for w in self.workers if w.up]
        return {
            "status": status,
            "sessions": sum(w.sessions for w in self.workers),
            "max_sessions": sum(w.max_sessions for w in up),
            "server_ms": server_ms(),
            "hardware": next((w.hardware for w in up if w.hardware is not None), None),
            "draining": self.draining,
            "rtc_degraded": sorted({name for w in up for name in w.rtc_degraded}),
            "workers": [w.as_json() for w in self.workers],
        }

    def _auth_headers(self, token: str | None) -> dict[str, str]:
        return {"Authorization": f"Bearer {token}"} if token else {}

    async def poll_forever(self) -> None:
        while True:
            await asyncio.gather(*(self._poll(w) for w in self.workers if w.up), return_exceptions=True)
            await asyncio.sleep(POLL_S)

    async def _poll(self, w: Worker) -> None:
        assert self.http is not None and w.url is not None
        with contextlib.suppress(aiohttp.ClientError, OSError, TimeoutError, ValueError):
            async with self.http.get(w.url + "/readyz", timeout=aiohttp.ClientTimeout(total=WORKER_HTTP_S)) as r:
                w.observe(await r.json(content_type=None))

    async def scrape(self, w: Worker) -> str:
        assert self.http is not None and w.url is not None
        headers = self._auth_headers(self.config.metrics_token or self.config.token)
        timeout = aiohttp.ClientTimeout(total=WORKER_HTTP_S)
        async with self.http.get(w.url + "/metrics", headers=headers, timeout=timeout) as r:
            r.raise_for_status()
            return await r.text()

    async def open_worker_ws(self, request: web.Request) -> tuple[Worker, aiohttp.ClientWebSocketResponse] | None:
        """A WebSocket to the least-loaded worker with room; the next one if that one refuses; None when none takes
        it. The worker is counted as having the session from the moment it is picked. While a worker that died is
        started again and the others each have a session, it first waits for that one (up to RESTART_WAIT_S)."""
        assert self.http is not None
        loop = asyncio.get_running_loop()
        until = loop.time() + RESTART_WAIT_S
        if wait_for_restart(self.loads()):
            LOG.info("a session waits for a worker that is being started again")
            while wait_for_restart(self.loads()) and loop.time() < until and not self.draining:
                await asyncio.sleep(RESTART_POLL_S)
        refused: set[int] = set()
        while True:
            loads = [w for w in self.loads() if w.index not in refused]
            index = choose(loads)
            if index is None:
                return None
            w = self.workers[index]
            w.relayed += 1
            query = request.query_string
            url = (w.url or "").replace("http://", "ws://", 1) + "/ws" + (f"?{query}" if query else "")
            try:
                ws = await self.http.ws_connect(
                    url,
                    headers=self._auth_headers(self.config.token),
                    max_msg_size=0,  # the worker applies the limits; the front passes on what it is given
                    autoping=True,
                    timeout=aiohttp.ClientWSTimeout(ws_close=2.0),
                )
                return w, ws
            except (aiohttp.ClientError, OSError, TimeoutError) as exc:
                w.relayed -= 1
                refused.add(index)
                LOG.info("%s refused a session (%s): trying another", w.name, exc)


BOX = web.AppKey("vvcast_box", Box)


async def ws_handler(request: web.Request) -> web.StreamResponse:
    box = request.app[BOX]
    config = box.config
    if not authorized(request, config.token):
        raise unauthorized()
    if not origin_allowed(request, config.allowed_origins):
        raise forbidden_origin(request.headers.get("Origin", ""))
    if box.draining:
        raise web.HTTPServiceUnavailable(text="draining: this node takes no new sessions; connect again\n")
    opened = await box.open_worker_ws(request)
    if opened is None:
        raise web.HTTPServiceUnavailable(text=f"full: no worker has room ({config.max_sessions} sessions in all)\n")
    worker, upstream = opened
    # the same hard limit as a single process's /ws (server/web/app.py): the worker answers too_large below it
    ws = web.WebSocketResponse(max_msg_size=max(16 * config.max_message_bytes, 1 << 20), heartbeat=config.heartbeat_s)
    try:
        await ws.prepare(request)
        box.relays.add(ws)
        LOG.info("WebSocket from %s relayed to %s", request.remote, worker.name)
        await relay(ws, upstream, worker.name)
    finally:
        box.relays.discard(ws)
        worker.relayed -= 1
        if not upstream.closed:
            with contextlib.suppress(Exception):
                await upstream.close()
    return ws


async def healthz(request: web.Request) -> web.Response:
    return web.json_response(request.app[BOX].body("ok"))


async def readyz(request: web.Request) -> web.Response:
    box = request.app[BOX]
    if box.ready:
        return web.json_response(box.body("ready"))
    return web.json_response(box.body("draining" if box.draining else "full"), status=503)


async def metrics_handler(request: web.Request) -> web.Response:
    box = request.app[BOX]
    if not authorized(request, box.config.metrics_token or box.config.token):
        raise unauthorized()
    up = [w for w in box.workers if w.up]
    texts = await asyncio.gather(*(box.scrape(w) for w in up), return_exceptions=True)
    body = box_exposition(
        [t for t in texts if isinstance(t, str)], [w.state for w in box.workers], sum(w.restarts for w in box.workers)
    )
    return web.Response(body=body, headers={"Content-Type": ServerMetrics.CONTENT_TYPE})


def create_front_app(box: Box) -> web.Application:
    app = web.Application(middlewares=[security_headers])
    app[BOX] = box
    app.router.add_get("/ws", ws_handler)
    app.router.add_get("/healthz", healthz)
    app.router.add_get("/readyz", readyz)
    app.router.add_get("/metrics", metrics_handler)
    add_static_routes(app, box.config.static_dir)

    async def start_client(app: web.Application) -> Any:
        box.http = aiohttp.ClientSession()
        poller = asyncio.create_task(box.poll_forever(), name="vvcast box poller")
        yield
        poller.cancel()
        await asyncio.gather(poller, return_exceptions=True)
        await box.http.close()

    app.cleanup_ctx.append(start_client)
    return app


async def serve_front(config: ServerConfig, pool: Pool, ssl_ctx: Any, stop: asyncio.Event | None = None) -> None:
    """Start the workers, then listen; on SIGTERM (or ``stop``) drain: /readyz and /ws answer 503, every worker
    drains (its sessions hear 1012 through the relays), and the front ends when they have."""
    from server.config import ConfigError

    stop = stop or asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    box = Box(config, pool)
    started = False
    try:
        await pool.start()
        if not any(w.up for w in pool.workers):
            raise ConfigError("no worker started: " + "; ".join(f"{w.name} {w.error}" for w in pool.workers))
        started = True
        for w in pool.workers:
            if not w.up:
                LOG.error("%s %s; the others serve", w.name, w.error)
        runner = await listen(create_front_app(box), config, ssl_ctx, f"; {len(pool.workers)} worker processes")
        try:
            await stop.wait()
        finally:
            print("vvcast serve: shutting down", flush=True)
            box.draining = True
            await pool.stop(within_s=config.drain_s + 10.0)
            await runner.cleanup()
    finally:
        if not started:
            await pool.stop(within_s=5.0)
