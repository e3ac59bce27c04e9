"""A session's stream settings (issue 15) between its hello and its quality controller: what the hello asks for
(frame rate, scale, bitrate range, adapt) with the server's defaults, the ``welcome.stream`` echo, and each
interval's step: the network's feedback in, the controller's decision applied to the session's view (frame size),
video track (frame rate) and encoder (bitrate), and the metrics.

``session`` here is :class:`server.session.session.Session` (duck-typed: ``stream/`` does not import ``session/``).
"""

from __future__ import annotations

import logging
from dataclasses import replace
from typing import Any

from server import protocol as p
from server.config import ServerConfig
from server.protocol.foveation import FoveationLayout
from server.stream.bitrate import remb_kbps, rtcp_report, set_encoder_bitrate
from server.stream.quality import NetworkReport, QualityController

LOG = logging.getLogger("vvcast.quality")


def hello_stream(msg: p.Hello, config: ServerConfig, width: int, height: int) -> QualityController:
    """The controller for a session whose hello is ``msg``; ``width x height`` the full-resolution frame (the
    hello's or the server's default)."""
    lo, hi = config.bitrate_bounds_kbps
    lo = max(lo, msg.bitrate_min_kbps) if msg.bitrate_min_kbps is not None else lo
    hi = min(hi, msg.bitrate_max_kbps) if msg.bitrate_max_kbps is not None else hi
    if lo > hi:  # the client's range is outside the server's: the server's bound wins
        lo = hi = min(max(lo, config.bitrate_bounds_kbps[0]), config.bitrate_bounds_kbps[1])
    views = len(msg.views) if msg.views else 1
    return QualityController(
        full_width=width,
        full_height=height,
        views=views,
        asked_fps=msg.fps if msg.fps is not None else config.fps,
        bitrate_range_kbps=(lo, hi),
        start_kbps=min(max(config.bitrate_kbps, lo), hi),
        scale=msg.scale,
        adapt=msg.adapt and config.adapt,
        max_size=(config.max_width, config.max_height),
    )


def welcome_stream(q: QualityController, foveated: bool = False) -> dict[str, Any]:
    """``welcome.stream``: what was asked and what the stream starts at (``foveated``: its frames start packed)."""
    return {
        "full_width": q.full_width,
        "full_height": q.full_height,
        "views": q.views,
        "scale": round(q.state.scale, 4),
        "fps_asked": q.asked_fps,
        "bitrate_kbps": {"min": q.bitrate_range_kbps[0], "max": q.bitrate_range_kbps[1], "start": q.state.bitrate_kbps},
        "adapt": q.adapt,
        "foveated": foveated,
    }


def quality_stats(q: QualityController, layout: FoveationLayout | None) -> dict[str, Any]:
    """``stats.quality``: the controller's state and what goes to the encoder: the packed frame when foveated
    (``width``/``height`` are the rendered eyes')."""
    out = q.to_json()
    out["foveated"] = layout is not None
    out["encoded"] = list(layout.packed_size) if layout is not None else [out["width"], out["height"]]
    return out


async def adapt_stream(session: Any, interval_s: float) -> None:
    """One controller step for ``session``: feedback in, decision applied."""
    q: QualityController | None = session.quality
    if q is None:
        return
    sender = session.sender
    before = q.state
    if sender is not None:
        loss, rtt = await rtcp_report(sender)
        # the RTCP round trip (the video's own path); the WebSocket ping's would count the event loop's delays
        network = NetworkReport(remb_kbps(sender), session.statistics.bitrate_kbps, loss, rtt)
    else:
        network = NetworkReport()
    state = q.decide(interval_s, network)
    metrics = session.metrics
    if (state.width, state.height) != (before.width, before.height) and session.view is not None:
        session.width, session.height = state.width, state.height
        session.view = replace(session.view, width=state.width, height=state.height)
    if state.fps != before.fps and session.track is not None:
        session.track.set_fps(state.fps)
    if sender is not None:
        set_encoder_bitrate(sender, state.bitrate_kbps)
    if state.changes != before.changes:
        kind = "down" if state.reason.startswith("down") else "up" if state.reason.startswith("up") else "bitrate"
        metrics.quality_changes.labels(kind).inc()
        if kind != "bitrate":
            LOG.info(
                "session %s: %s (%dx%d @ %g, %d kbit/s)",
                session.id,
                state.reason,
                state.width,
                state.height,
                state.fps,
                state.bitrate_kbps,
            )
    metrics.stream_scale.observe(state.scale)
    metrics.stream_fps.observe(state.fps)
    metrics.stream_bitrate_kbps.observe(state.bitrate_kbps)
