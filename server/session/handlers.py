"""The session's handler of each client message (docs/protocol.md): a pose (from either way it comes), ``shown``,
``pong``, ``ping``, ``set_predictor``, ``set_lookahead``; ``hello`` and ``offer`` set the stream up
(server/session/stream_setup.py). Each handler answers a bad message with a :class:`~server.protocol.ProtocolError`,
which the session sends back to the client."""

from __future__ import annotations

import logging
import time
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING, Any

from server import protocol as p
from server.session.clock import server_ms
from server.session.planner import PoseFate
from server.session.pose_channel import DATACHANNEL
from server.session.stream_setup import on_hello, on_offer

if TYPE_CHECKING:
    from server.session.session import Session

LOG = logging.getLogger("vvcast.session")


def on_pose(session: Session, msg: p.PoseMessage, via: str) -> None:
    """Take a pose that came ``via`` the WebSocket or the poses' data channel. With a poses' channel open, poses
    come unordered (and the WebSocket's may lag behind the channel's): one older than the newest is late, dropped
    and counted, not a client's mistake; without one it is stale, answered with ``stale_pose``."""
    planner = session.need_planner("pose")
    verdict = planner.on_pose(msg, unordered=via == DATACHANNEL or session.poses.channels_open > 0)
    if verdict.fate is PoseFate.STALE:
        assert verdict.error is not None
        raise verdict.error
    if verdict.fate is PoseFate.LATE:
        session.poses.late += 1
        session.metrics.poses_late.inc()
        return
    session.poses.taken(via)
    session.metrics.poses_received.labels(via).inc()
    if session.pose_phase is not None:
        session.pose_phase.pose_arrived(time.monotonic())


async def on_shown(session: Session, msg: p.Shown) -> None:
    report = session.need_planner("shown").on_shown(msg)
    if report.m2p_ms is not None:
        session.metrics.m2p_seconds.observe(report.m2p_ms / 1000.0)


async def on_pong(session: Session, msg: p.Pong) -> None:
    sent = session.pings.pop(msg.id, None)
    if sent is None:
        raise p.ProtocolError("bad_field", f"pong.id {msg.id} answers no outstanding ping", "id")
    try:
        session.clock.add(sent, msg.client_ms, server_ms())
    except ValueError as exc:
        raise p.ProtocolError("bad_field", f"pong: {exc}", "client_ms") from None


async def on_ping(session: Session, msg: p.Ping) -> None:
    session.send(p.ServerPong(msg.id, server_ms(), msg.client_ms))


async def on_set_predictor(session: Session, msg: p.SetPredictor) -> None:
    planner = session.need_planner("set_predictor")
    planner.set_predictor(session.new_predictor(msg.name, "name", p.ProtocolError), msg.name)
    LOG.info("session %s: predictor -> %s", session.id, msg.name)


async def on_set_lookahead(session: Session, msg: p.SetLookahead) -> None:
    session.need_planner("set_lookahead").fix_lookahead(msg.lat_ms)


#: the handler of each message type that comes on the WebSocket, but a pose (``on_pose``: from either way)
HANDLERS: dict[type, Callable[[Session, Any], Awaitable[None]]] = {
    p.Hello: on_hello,
    p.Offer: on_offer,
    p.Shown: on_shown,
    p.Pong: on_pong,
    p.Ping: on_ping,
    p.SetPredictor: on_set_predictor,
    p.SetLookahead: on_set_lookahead,
}
