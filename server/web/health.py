"""``/healthz`` (liveness: the process serves), ``/readyz`` (readiness: it takes a new session now; 503 when full or
draining, for a load balancer's or Kubernetes' health check), both open, and ``/metrics`` (Prometheus text, behind
the token)."""

from __future__ import annotations

import time

from aiohttp import web

from server.rtc.names import switched_off
from server.session.metrics import ServerMetrics
from server.session.session import server_ms
from server.web.auth import authorized, unauthorized
from server.web.state import STATE


def _body(state, status: str) -> dict:
    hw = state.hardware
    return {
        "status": status,
        "sessions": len(state.sessions),
        "max_sessions": state.config.max_sessions,
        "server_ms": server_ms(),
        "hardware": hw.as_labels() if hasattr(hw, "as_labels") else None,
        "draining": state.draining,
        # the RTC seam's protections switched off by --allow-degraded-rtc (server/rtc/names.py); empty normally
        "rtc_degraded": list(switched_off()),
        # this process's CPU time, s: a box's front reads it from each worker for placement (server/web/box)
        "cpu_s": round(time.process_time(), 3),
    }


async def healthz(request: web.Request) -> web.Response:
    return web.json_response(_body(request.app[STATE], "ok"))


async def readyz(request: web.Request) -> web.Response:
    state = request.app[STATE]
    if state.ready:
        return web.json_response(_body(state, "ready"))
    return web.json_response(_body(state, "draining" if state.draining else "full"), status=503)


async def metrics_handler(request: web.Request) -> web.Response:
    state = request.app[STATE]
    if not authorized(request, state.config.metrics_token or state.config.token):
        raise unauthorized()
    return web.Response(body=state.metrics.exposition(), headers={"Content-Type": ServerMetrics.CONTENT_TYPE})
