"""A session's running statistics and the ``stats`` message built from them (docs/protocol.md, ``stats``).

Times in ms (server clock for ``*_server_ms``), bitrates in kbit/s."""

from __future__ import annotations

import contextlib
import statistics
import time
from collections import deque
from typing import Any, Protocol

from aiortc import RTCRtpSender

from server.protocol import Stats
from server.rtc.names import switched_off
from server.session.lookahead import sorted_quantile
from server.session.planner import FramePlanner
from server.stream.video_track import SteadyRateVideoTrack

RECENT = 90  # render and encode times kept
SENT_TIMES = 400  # send times kept for the frame rate
FPS_WINDOW_MS = 1000.0


class ByteCounter(Protocol):
    """A counter of bytes (a Prometheus ``Counter``)."""

    def inc(self, amount: float = 1) -> None: ...


class SessionStatistics:
    """Render, encode and send times of a session's frames, its bitrate, and its ``stats`` message."""

    def __init__(self, bytes_sent: ByteCounter | None = None) -> None:
        """``bytes_sent``: a counter (``inc(n)``) that gets every video byte the session sends, e.g.
        ``vvcast_video_sent_bytes_total``; None for none."""
        self._bytes_counter = bytes_sent
        self.render_ms: deque[float] = deque(maxlen=RECENT)
        self.encode_ms: deque[float] = deque(maxlen=RECENT)
        self.sent_server_ms: deque[float] = deque(maxlen=SENT_TIMES)
        self.bitrate_kbps: float | None = None
        self._bytes_sent: tuple[float, int] | None = None  # (monotonic s, bytes) at the last bitrate update

    def frame_rendered(self, render_s: float) -> None:
        self.render_ms.append(render_s * 1000.0)

    def frame_sent(self, server_ms: float, encode_s: float | None) -> None:
        self.sent_server_ms.append(server_ms)
        if encode_s is not None:
            self.encode_ms.append(encode_s * 1000.0)

    async def update_bitrate(self, sender: RTCRtpSender | None) -> None:
        """The video bytes actually sent since the last update (from the RTP sender's stats), as kbit/s (and into
        the ``bytes_sent`` counter)."""
        if sender is None:
            return
        with contextlib.suppress(Exception):
            report = await sender.getStats()
            sent = sum(s.bytesSent for s in report.values() if getattr(s, "type", "") == "outbound-rtp")
            now = time.monotonic()
            if self._bytes_counter is not None:
                self._bytes_counter.inc(max(0, sent - (self._bytes_sent[1] if self._bytes_sent is not None else 0)))
            if self._bytes_sent is not None and now > self._bytes_sent[0]:
                self.bitrate_kbps = 8.0 * (sent - self._bytes_sent[1]) / (now - self._bytes_sent[0]) / 1000.0
            self._bytes_sent = (now, sent)

    def message(self, now_server_ms: float, planner: FramePlanner, track: SteadyRateVideoTrack | None) -> Stats:
        """The ``stats`` message now; ``track`` is the session's video track (None before the offer)."""
        recent = sum(1 for t in self.sent_server_ms if t > now_server_ms - FPS_WINDOW_MS)
        lookahead = planner.lookahead
        clock = planner.clock
        offset = clock.offset_ms
        return Stats(
            fps=round(recent * 1000.0 / FPS_WINDOW_MS, 2),
            frames_rendered=track.frames_rendered if track else 0,
            frames_sent=track.frames_sent if track else 0,
            frames_dropped=(track.frames_stale + track.ticks_late) if track else 0,
            frames_dropped_stale=track.frames_stale if track else 0,
            frames_dropped_late=track.ticks_late if track else 0,
            m2p_ms=lookahead.summary().to_json(),
            lookahead_ms=round(planner.lookahead_p50_ms(), 2),
            lat_ms_fixed=lookahead.fixed_ms,
            tick_to_shown_ms=lookahead.tick_to_shown_summary().to_json(),
            predictor=planner.predictor_name,
            clock_offset_ms=None if offset is None else round(offset, 3),
            rtt_ms=None if clock.rtt_ms is None else round(clock.rtt_ms, 3),
            pose_age_ms={"p50": _median(planner.pose_age_ms)},
            render_ms={"p50": _median(self.render_ms)},
            encode_ms={"p50": _median(self.encode_ms)},
            bitrate_kbps=None if self.bitrate_kbps is None else round(self.bitrate_kbps, 1),
            registration_error=registration_summary(planner.registration),
            server_ms=now_server_ms,
            rtc_degraded=switched_off(),
        )


def registration_summary(errors: deque[tuple[float, float]]) -> dict[str, Any]:
    """Mean and p95 of recent (angle deg, position m) registration errors, as ``stats.registration_error``."""
    if not errors:
        return {"angle_deg": {"mean": None, "p95": None}, "position_m": {"mean": None, "p95": None}, "n": 0}
    angles = sorted(a for a, _ in errors)
    dists = sorted(d for _, d in errors)

    def summary(values: list[float], digits: int) -> dict[str, float]:
        return {"mean": round(sum(values) / len(values), digits), "p95": round(sorted_quantile(values, 0.95), digits)}

    return {"angle_deg": summary(angles, 3), "position_m": summary(dists, 5), "n": len(angles)}


def _median(values: deque[float]) -> float | None:
    return round(statistics.median(values), 2) if values else None
