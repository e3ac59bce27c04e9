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


STATE = web.AppKey("vvcast_state", AppState)
