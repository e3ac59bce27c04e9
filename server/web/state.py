"""What one app holds: its configuration, metrics, the sessions' shared context and the open sessions."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from aiohttp import web

from server.config import ServerConfig
from server.session.metrics import ServerMetrics
from server.session.session import Session, SessionContext


@dataclass
class AppState:
    config: ServerConfig
    metrics: ServerMetrics
    context: SessionContext
    sessions: set[Session] = field(default_factory=set)
    hardware: Any = None
    #: set on SIGTERM with a drain period: no new sessions, /readyz says so, the open ones are asked to move
    draining: bool = False

    @property
    def ready(self) -> bool:
        """Whether this node takes a new session now (what a load balancer's health check should ask)."""
        return not self.draining and len(self.sessions) < self.config.max_sessions


STATE = web.AppKey("vvcast_state", AppState)
