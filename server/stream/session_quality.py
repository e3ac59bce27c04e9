"""A session's stream settings between its hello and its quality controller: what the hello asks for (frame rate,
scale, bitrate range, adapt) with the server's defaults, the ``welcome.stream`` echo, and each interval's step: the
network's feedback in, the controller's :class:`QualityDecision` out, which the session applies to its view (frame
size), video track (frame rate) and encoder (bitrate) itself.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from aiortc import RTCRtpSender

from server import protocol as p
from server.config import ServerConfig
from server.protocol.foveation import FoveationLayout
from server.rtc import encoders as rtc_encoders
from server.rtc.sender import sender_encoder
from server.stream.bitrate import remb_kbps, rtcp_report
from server.stream.quality import NetworkReport, QualityController, QualityState


@dataclass(frozen=True)
class QualityDecision:
    """One controller step, for the session to apply: the frame ``size`` (width, height in pixels) and frame rate
    ``fps`` to change to (None: keep), and the encoder's bitrate target (``state.bitrate_kbps``, kbit/s: set every
    step). ``state`` is the controller's new state; ``change`` says what the step changed, as
    ``vvcast_quality_changes_total`` counts it: 'down' or 'up' (size or rate), 'bitrate'; None: neither."""

    state: QualityState
    size: tuple[int, int] | None = None
    fps: float | None = None
    change: str | None = None

    @property
    def bitrate_kbps(self) -> int:
        return self.state.bitrate_kbps


def decision(before: QualityState, after: QualityState) -> QualityDecision:
    """What the controller's step from ``before`` to ``after`` asks of the session."""
    size = (after.width, after.height) if (after.width, after.height) != (before.width, before.height) else None
    change = None
    if after.changes != before.changes:
        reason = after.reason
        change = "down" if reason.startswith("down") else "up" if reason.startswith("up") else "bitrate"
    return QualityDecision(after, size, after.fps if after.fps != before.fps else None, change)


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
        prefer=msg.prefer,
        max_size=(config.max_width, config.max_height),
    )


def welcome_stream(q: QualityController, foveated: bool = False, content_viewport: bool = False) -> dict[str, Any]:
    """``welcome.stream``: what was asked and what the stream starts at (``foveated``: its frames start packed;
    ``content_viewport``: only the content's boxes are sent, and then no foveation; absent when not)."""
    out: dict[str, Any] = {
        "full_width": q.full_width,
        "full_height": q.full_height,
        "views": q.views,
        "scale": round(q.state.scale, 4),
        "fps_asked": q.asked_fps,
        "bitrate_kbps": {"min": q.bitrate_range_kbps[0], "max": q.bitrate_range_kbps[1], "start": q.state.bitrate_kbps},
        "adapt": q.adapt,
        "prefer": q.prefer,
        "foveated": foveated,
    }
    if content_viewport:
        out["content_viewport"] = True
    return out


def quality_stats(
    q: QualityController,
    layout: FoveationLayout | None,
    video_size: tuple[int, int] | None = None,
    viewport_density: float | None = None,
    sender: RTCRtpSender | None = None,
) -> dict[str, Any]:
    """``stats.quality``: the controller's state and what goes to the encoder: the packed frame when foveated
    (``width``/``height`` are the rendered eyes'), the fixed video frame with a content viewport (``video_size``;
    then ``content_viewport`` is true, the scale is the boxes' pixel budget and ``viewport_density`` the last
    boxes' video pixels per eye pixel, null before any); with the video's ``sender``, ``encoder``: what encodes
    it (server/rtc/encoders.py's ``implementation``: nvenc, x264, vp8; null before its first frame)."""
    out = q.to_json()
    if sender is not None:
        out["encoder"] = rtc_encoders.implementation(sender_encoder(sender))
    out["foveated"] = layout is not None
    out["encoded"] = list(layout.packed_size) if layout is not None else [out["width"], out["height"]]
    if video_size is not None:
        out["content_viewport"] = True
        out["encoded"] = list(video_size)
        out["viewport_density"] = None if viewport_density is None else round(viewport_density, 4)
    return out


async def network_report(sender: RTCRtpSender | None, sent_kbps: float | None) -> NetworkReport:
    """What the network said over the last interval: the receiver's REMB estimate and RTCP loss and round trip (the
    video's own path; the WebSocket ping's would count the event loop's delays), with ``sent_kbps``, what the
    session's sender sent (kbit/s). Nothing known before the peer connection (``sender`` None)."""
    if sender is None:
        return NetworkReport()
    loss, rtt = await rtcp_report(sender)
    return NetworkReport(remb_kbps(sender), sent_kbps, loss, rtt)


async def quality_step(
    q: QualityController, interval_s: float, sender: RTCRtpSender | None, sent_kbps: float | None
) -> QualityDecision:
    """One controller step over the ``interval_s`` just ended: the network's feedback in, the decision out."""
    before = q.state
    return decision(before, q.decide(interval_s, await network_report(sender, sent_kbps)))
