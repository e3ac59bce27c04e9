"""A session's sound (docs/server.md, "Sound"): whether it gets the content's soundtrack (the content has one,
``vvcast serve`` does not say ``--no-audio``, the hello does not say ``audio: false``, the offer has an audio
m-line), and where in the content the sound sent now must be.

The frames' clock: the server renders content time ``c = tick_s - first_tick_s`` (server/session/session.py),
starting the render ``render_lag`` after the tick (more when the producer runs behind: the session keeps the
median), and that frame is shown about ``tick_to_shown`` after its render start (the session's look-ahead measures
it from the client's ``shown`` reports). A sound sent now reaches the listener's ears ``audio_delay_ms`` later
(encoding, network, the receiver's jitter buffer; ``hello.audio_delay_ms`` when the client says). So the sound
sent at ``now`` is that of ``c = now - first_tick_s - render_lag - tick_to_shown + audio_delay``: it plays when the
frame of ``c`` is shown.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from server import protocol as p
from server.asset.audio import CODEC, check_audio
from server.asset.manifest import read_manifest
from server.render.camera import CONTENT_ANCHOR_M
from server.stream.audio_track import SoundtrackTrack
from server.stream.opus_loop import OpusLoop, encode_loop

if TYPE_CHECKING:
    from server.session.session import Session

SETTLE_SHOWN_SAMPLES = 30  # shown reports before the sound starts: half the look-ahead's window, its median settled
SETTLE_WAIT_S = 2.0  # ...or this long after the first frame (a client that reports few or none hears sound still)


@dataclass(frozen=True)
class Soundtrack:
    """The content's sound, encoded once for every session (``opus``: the frames' loop as Opus packets,
    server/stream/opus_loop.py) and where it comes from (``source_m``: the centre of the content's bounds where the
    renderer places it, Unity, m)."""

    opus: OpusLoop
    source_m: tuple[float, float, float]

    def welcome(self, hello: p.Hello) -> dict:
        """``welcome.audio``: the codec, rate and channels, and ``position_m``: the source in the client's
        convention and tracking space (less its ``origin_m``), where the client places the sound."""
        c = p.convention(hello.convention)
        origin = c.vector_to_unity(hello.origin_m)
        at = c.vector_to_unity(tuple(s - o for s, o in zip(self.source_m, origin, strict=True)))  # an involution
        return {
            "codec": CODEC,
            "sample_rate": self.opus.sample_rate,
            "channels": self.opus.channels,
            "position_m": [round(v, 4) for v in at],
        }


def load_soundtrack(asset: object, enabled: bool) -> Soundtrack | None:
    """The soundtrack of ``asset`` (a volumetric video with ``audio``), decoded, checked and encoded for the
    stream over the frames' loop; None when it has none or ``enabled`` is False (``--no-audio``)."""
    track = getattr(asset, "audio", None)
    if not enabled or track is None:
        return None
    _, manifest = read_manifest(track.manifest or track.file.parent)
    opus = encode_loop(check_audio(track), float(asset.duration_s))  # type: ignore[attr-defined]
    return Soundtrack(opus, _centre(manifest))


def _centre(manifest: dict) -> tuple[float, float, float]:
    lo, hi = np.asarray(manifest.get("bounds_m", [[0, 0, 0], [0, 0, 0]]), dtype=float)
    return tuple(float(v) for v in CONTENT_ANCHOR_M + (lo + hi) / 2)  # type: ignore[return-value]


def soundtrack_for(session: Session, hello: p.Hello) -> Soundtrack | None:
    """The soundtrack this session gets (None: silent), from the hello and the server's."""
    return session.ctx.soundtrack if hello.audio else None


def content_position(session: Session) -> Callable[[float], float | None]:
    """The content time (s) whose sound is to be sent at server monotonic time ``now_s``; None (silence) until
    the session knows when its frames are shown: the first frame's tick and ``SETTLE_SHOWN_SAMPLES`` of the
    client's ``shown`` reports (the sound then starts where the frames are, not where a guess put them), or
    ``SETTLE_WAIT_S`` after that tick (a client with no ``shown`` reports: the look-ahead's starting value).
    Made at the offer, after the hello."""
    hello = session.hello
    delay_ms = session.config.audio_delay_ms
    if hello is not None and hello.audio_delay_ms is not None:
        delay_ms = hello.audio_delay_ms
    delay_s = delay_ms / 1000.0

    def position(now_s: float) -> float | None:
        first = session.first_tick_s
        if first is None:
            return None
        shown_ms = session.lookahead.tick_to_shown_ms
        if session.lookahead.tick_to_shown_samples < SETTLE_SHOWN_SAMPLES:
            if now_s - first < SETTLE_WAIT_S:
                return None  # silence until the frames' shown times are known: a start out of sync is heard
            if shown_ms is None:  # a client that never says when it shows: the look-ahead's starting value
                shown_ms = session.lookahead.value_ms
        lag_ms = session.render_lag.quantile(0.5) or 0.0
        return now_s - first - (lag_ms + shown_ms) / 1000.0 + delay_s

    return position


def new_track(session: Session, soundtrack: Soundtrack) -> SoundtrackTrack:
    """The session's audio track, counted in /metrics."""
    metrics = session.metrics

    def counted(sound: bool, resynced: bool) -> None:
        metrics.audio_frames_sent.labels("sound" if sound else "silence").inc()
        if resynced:
            metrics.audio_resyncs.inc()

    return SoundtrackTrack(soundtrack.opus, content_position(session), on_frame=counted)
