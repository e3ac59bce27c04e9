"""The fake headset's ears: the session's audio track received, played out on a continuous timeline, the demo
soundtrack's markers found in it (server/asset/markers.py), and each marker's play time compared with the time
the video frame of the same content frame was shown (docs/replay.md, "Sound"). Times on the client clock in ms.

Playout: aiortc's receiver holds a few frames (its audio jitter buffer) and hands them over decoded; the headset
plays each on one continuous timeline (a frame's samples follow the previous frame's) that starts
``OUTPUT_SLACK_MS`` after the first frame's hand-over (the player's own output buffer, which absorbs the hand-over's
jitter), and re-anchors at a frame handed over after its place on the timeline (the buffer ran dry: a gap, as in
a real player); when nine frames in ten of a second came more than ``CATCH_UP_MS`` earlier than the slack needs
(``CATCH_UP_QUANTILE`` of their leads), the timeline moves sooner by what that quantile has beyond the slack (as
WebRTC's NetEq shrinks a buffer that has grown: the tenth that came later is what the slack is for).
``PLAYOUT_DELAY_MS`` is what the headset tells the server its sound's path adds (``hello.audio_delay_ms``):
aiortc's audio jitter buffer releases a frame once ``PREFETCH_FRAMES`` more are there, the output slack, and
Opus's own algorithmic delay (``OPUS_DELAY_MS``: the encoder's look-ahead, which the decoder's output keeps;
tests/headset/test_audio_sync.py measures it through aiortc's own encoder and decoder).
"""

from __future__ import annotations

import asyncio
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from server.asset.markers import EVERY_FRAMES, PITCHES_HZ, MarkerDetector

PREFETCH_FRAMES = 4  # aiortc's audio JitterBuffer(prefetch=4), of 20 ms frames
OUTPUT_SLACK_MS = 20.0
OPUS_DELAY_MS = 6.5  # Opus's algorithmic delay at 48 kHz (RFC 7845's usual pre-skip, 312 samples)
PLAYOUT_DELAY_MS = PREFETCH_FRAMES * 20.0 + OUTPUT_SLACK_MS + OPUS_DELAY_MS
CATCH_UP_FRAMES, CATCH_UP_MS = 50, 5.0  # a second of frames this much earlier than the slack (at the quantile)...
CATCH_UP_QUANTILE = 0.1  # ...at this quantile of their leads: play sooner
RESUME_FRAMES = 10  # frames missing in a row (200 ms) that make the next one a resume (an outage, not a loss)
MATCH_WINDOW_MS = 250.0  # a marker and a shown frame further apart than this are not taken as the same
MAX_SKIPPED = 3  # a marker's frame not shown is placed between its neighbours when they are this close
DRIFT_EDGE = 0.25  # drift: the median offset of the last quarter of the markers less that of the first


@dataclass
class HeardMarker:
    play_ms: float
    pitch: int
    session: int


@dataclass
class AudioSync:
    """Collects the audio frames (:meth:`on_frame`) and, with the shown frames' content frames, summarises the
    sound's sync (:meth:`summary`)."""

    frames: int = 0
    gaps: int = 0  # re-anchors of the playout timeline (the buffer ran dry)
    lost_frames: int = 0  # frames missing between those received (by their timestamps)
    markers: list[HeardMarker] = field(default_factory=list)
    catch_ups: int = 0  # times the timeline moved earlier: a second in which the buffer held more than it needs
    #: (hand-over ms, frames missing before it) of each frame after an outage of RESUME_FRAMES or more
    resumes: list[tuple[float, int]] = field(default_factory=list)
    _anchor: dict[int, tuple[float, int]] = field(default_factory=dict)  # session -> (play ms of pts 0, next pts)
    _leads: dict[int, deque[float]] = field(default_factory=dict)  # session -> how early the recent frames came
    _detectors: dict[int, MarkerDetector] = field(default_factory=dict)

    def on_frame(self, session: int, frame: Any, handed_ms: float) -> None:
        """One decoded audio frame (an av.AudioFrame) of ``session``, handed over by the receiver at ``handed_ms``."""
        rate = frame.sample_rate
        pts = int(frame.pts or 0)
        samples = frame.to_ndarray().reshape(-1, len(frame.layout.channels))[:, 0]
        anchor = self._anchor.get(session)
        if anchor is not None and pts > anchor[1]:
            missing = round((pts - anchor[1]) / max(1, len(samples)))
            self.lost_frames += missing
            if missing >= RESUME_FRAMES:
                self.resumes.append((handed_ms, missing))
        if anchor is None or handed_ms > anchor[0] + pts * 1000.0 / rate:
            if anchor is not None:
                self.gaps += 1
            anchor = (handed_ms + OUTPUT_SLACK_MS - pts * 1000.0 / rate, pts)
        play_ms = anchor[0] + pts * 1000.0 / rate
        leads = self._leads.setdefault(session, deque(maxlen=CATCH_UP_FRAMES))
        leads.append(play_ms - handed_ms)
        early = float(np.quantile(leads, CATCH_UP_QUANTILE)) if len(leads) == CATCH_UP_FRAMES else -np.inf
        if early > OUTPUT_SLACK_MS + CATCH_UP_MS:
            # nine in ten frames of a second came more than the slack early: play the next ones that much sooner
            anchor = (anchor[0] - (early - OUTPUT_SLACK_MS), pts)
            leads.clear()
            self.catch_ups += 1
        self._anchor[session] = (anchor[0], pts + len(samples))
        detector = self._detectors.get(session)
        if detector is None:
            detector = self._detectors[session] = MarkerDetector(rate)
        for marker in detector.feed(samples, play_ms / 1000.0):
            self.markers.append(HeardMarker(marker.t_s * 1000.0, marker.pitch, session))
        self.frames += 1

    def summary(self, shown: list[tuple[int, float, int]], since_ms: float = -np.inf) -> dict[str, Any]:
        """``summary.audio``: ``shown`` is (session, shown_ms, content_frame) of every shown frame in order; each
        marker played after ``since_ms`` (the warm-up's end) is matched with the nearest first showing of a content
        frame it can be (same pitch), within ``MATCH_WINDOW_MS``; a marker frame the stream skipped (a lower frame
        rate, a loss) is placed in time between the frames shown around it, when they are ``MAX_SKIPPED`` apart.
        offset = play - shown (ms; > 0: the sound is late)."""
        firsts: dict[tuple[int, int], list[float]] = {}  # (session, pitch) -> shown ms of marker frames' firsts
        last: dict[int, tuple[int, float]] = {}  # session -> (content frame, shown ms) of the frame before
        for session, shown_ms, content in shown:
            prev = last.get(session)
            last[session] = (content, shown_ms)
            if prev is not None and prev[0] == content:
                continue  # the same content frame again (a faster stream)
            if content % EVERY_FRAMES == 0:
                marked, at_ms = content, shown_ms
            elif prev is not None and prev[0] < (marked := (prev[0] // EVERY_FRAMES + 1) * EVERY_FRAMES) <= content:
                if content - prev[0] > MAX_SKIPPED:
                    continue
                # the marker's frame was not shown (skipped or lost): when it would have been, between its neighbours
                at_ms = prev[1] + (shown_ms - prev[1]) * (marked - prev[0]) / (content - prev[0])
            else:
                continue
            pitch = (marked // EVERY_FRAMES) % len(PITCHES_HZ)
            firsts.setdefault((session, pitch), []).append(at_ms)
        offsets, times = [], []
        for marker in self.markers:
            if marker.play_ms < since_ms:
                continue
            candidates = firsts.get((marker.session, marker.pitch), [])
            if not candidates:
                continue
            nearest = min(candidates, key=lambda s: abs(marker.play_ms - s))
            if abs(marker.play_ms - nearest) <= MATCH_WINDOW_MS:
                offsets.append(marker.play_ms - nearest)
                times.append(marker.play_ms)
        out: dict[str, Any] = {
            "received": self.frames,
            "seconds": round(self.frames * 0.02, 2),
            "gaps": self.gaps,
            "lost_frames": self.lost_frames,
            "catch_ups": self.catch_ups,
            "markers": len(self.markers),
            "matched": len(offsets),
            "offset_ms_p50": None,
            "offset_ms_p95": None,
            "abs_offset_ms_p95": None,
            "drift_ms": None,
            "playout_delay_ms": PLAYOUT_DELAY_MS,
            # (play ms on the client clock, offset ms) of every matched marker: the drift and the resumes over time
            "marker_offsets": [[round(t, 1), round(o, 2)] for t, o in zip(times, offsets, strict=True)],
            # (hand-over ms, frames missing before it) of the first frame after each outage of 200 ms or more
            "resumes": [[round(t, 1), n] for t, n in self.resumes],
        }
        if offsets:
            o = np.asarray(offsets)
            out["offset_ms_p50"] = round(float(np.percentile(o, 50)), 2)
            out["offset_ms_p95"] = round(float(np.percentile(o, 95)), 2)
            out["abs_offset_ms_p95"] = round(float(np.percentile(np.abs(o), 95)), 2)
            edge = max(1, int(len(o) * DRIFT_EDGE))
            if len(o) >= 8:
                out["drift_ms"] = round(float(np.median(o[-edge:]) - np.median(o[:edge])), 2)
        return out


async def receive_audio(
    track: Any, on_frame: Callable[[Any, float], None], now_ms: Callable[[], float], lost: asyncio.Event
) -> None:
    """Hand each of the audio track's frames to ``on_frame(frame, handed_ms)`` until it ends or the link is lost."""
    from aiortc.mediastreams import MediaStreamError

    while not lost.is_set():
        try:
            frame = await track.recv()
        except MediaStreamError:
            return
        on_frame(frame, now_ms())


def content_shown(shown: list[Any], metas: dict[tuple[int, int], Any]) -> list[tuple[int, float, int]]:
    """(session, shown_ms, content_frame) of each shown frame (headset.records.ShownFrame) whose ``frame`` message
    (by (session, tag number)) says which content frame it drew."""
    out = []
    for s in shown:
        meta = None if s.frame is None else metas.get((s.session, s.frame))
        if meta is not None and meta.content_frame is not None:
            out.append((s.session, s.shown_ms, meta.content_frame))
    return out


def audio_summary(
    welcome: Any, links: list[Any], shown: list[Any], metas: dict[tuple[int, int], Any], since_ms: float
) -> dict[str, Any] | None:
    """``summary.audio`` of a replay over all its links (each with its ``audio``: an AudioSync); None when the
    server sent no sound (``welcome.audio`` absent)."""
    if welcome.audio is None:
        return None
    heard = AudioSync()
    for link in links:
        heard.frames += link.audio.frames
        heard.gaps += link.audio.gaps
        heard.lost_frames += link.audio.lost_frames
        heard.catch_ups += link.audio.catch_ups
        heard.resumes += link.audio.resumes
        heard.markers += link.audio.markers
    out = heard.summary(content_shown(shown, metas), since_ms)
    # lost packets the receiver went on without (headset/audio_recovery.py)
    out["packets_skipped"] = sum(getattr(link.audio_buffer, "skipped", 0) for link in links)
    return out
