"""``/healthz`` (open: for load balancers and the container's health check) and ``/metrics`` (Prometheus text,
behind the token)."""

from __future__ import annotations

from aiohttp import web

from server.session.metrics import ServerMetrics
from server.session.session import server_ms
from server.web.auth import authorized, unauthorized
from server.web.state import STATE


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
    if not authorized(request, state.config.metrics_token or state.config.token):
        raise unauthorized()
    return web.Response(body=state.metrics.exposition(), headers={"Content-Type": ServerMetrics.CONTENT_TYPE})
