"""The session's sound: the content's soundtrack as an aiortc audio track (Opus on the wire), timed on the
volumetric frames' clock so that the sound of content time ``c`` plays when the frame rendered for ``c`` is shown.

The track sends the server's pre-encoded packets (server/stream/opus_loop.py) as ``av.Packet``s, which aiortc's
sender packs without encoding. Each 20 ms frame is emitted at its own time (the track paces itself: aiortc's
sender sends what ``recv`` returns at once). What it holds is asked of ``position(now_s)``: the content time (s)
whose sound should start now (the session's: the frames' clock, less the tick -> shown delay it measures, plus
the sound's own path delay, server/session/audio.py), or None for silence (before the first frame). The track
plays on from where it is while that stays within ``RESYNC_S`` of where it should be, and jumps there when it has
not for ``RESYNC_FRAMES`` frames, or at once when it is ``JUMP_S`` off (counted in ``resyncs``: the estimates
settling at the start, a stalled sender), to the nearest of the loop's 5 ms steps; the sound loops with the
frames.
"""

from __future__ import annotations

import asyncio
import fractions
import time
from collections.abc import Callable

import av
from aiortc.mediastreams import MediaStreamError, MediaStreamTrack

from server.stream.opus_loop import OpusLoop

FRAME_S = 0.02  # each audio frame's length (one Opus frame)
RESYNC_S = 0.015  # drift from where the sound should be before the track jumps...
RESYNC_FRAMES = 5  # ...once it has lasted this many frames (the estimates it follows jitter: each jump is heard)
JUMP_S = 0.1  # or at once, when it is this far off


class SoundtrackTrack(MediaStreamTrack):
    kind = "audio"

    def __init__(
        self,
        sound: OpusLoop,
        position: Callable[[float], float | None],
        clock: Callable[[], float] = time.monotonic,
        on_frame: Callable[[bool, bool], None] | None = None,
    ) -> None:
        """``on_frame(sound, resynced)`` hears each frame sent (``sound`` False: silence), e.g. for /metrics."""
        super().__init__()
        self.rate = sound.sample_rate
        self.frame_n = int(round(FRAME_S * self.rate))
        self._sound = sound
        self._time_base = fractions.Fraction(1, self.rate)
        self._position = position
        self._clock = clock
        self._on_frame = on_frame
        self._start_s: float | None = None
        self._pts = 0
        self._at_s: float | None = None  # the content time the next frame starts at; None: silent
        self._off = 0  # frames in a row more than RESYNC_S from where the sound should be
        self.frames_sent = 0
        self.frames_silent = 0
        self.resyncs = 0
        self.last_error_s: float | None = None  # where the sound was less where it should be, at the last frame
        self.last_start: int | None = None  # the loop's sample that the last frame started at (None: silence)

    def stats(self) -> dict:
        """``stats.audio`` (docs/protocol.md)."""
        error = None if self.last_error_s is None else round(self.last_error_s * 1000.0, 2)
        return {
            "frames_sent": self.frames_sent,
            "silent": self.frames_silent,
            "resyncs": self.resyncs,
            "offset_ms": error,
        }

    def _packet(self, target_s: float | None) -> bytes:
        if target_s is None or target_s < 0:
            self._at_s, self.last_error_s, self.last_start = None, None, None
            self.frames_silent += 1
            return self._sound.silence
        error = None if self._at_s is None else abs(self._at_s - target_s)
        self._off = self._off + 1 if error is not None and error > RESYNC_S else 0
        if error is None or error > JUMP_S or self._off >= RESYNC_FRAMES:
            if error is not None:
                self.resyncs += 1
            # to the step nearest where it should be (then each frame after it is the next in its encode), by its
            # offset from there the short way round the loop: the loop's first step is just after its end
            start, loop_n = int(round(target_s * self.rate)), self._sound.loop_n
            ahead = (self._sound.index(start) * self._sound.grid_n - start) % loop_n
            self._at_s, self._off = target_s + (ahead if ahead <= loop_n // 2 else ahead - loop_n) / self.rate, 0
        self.last_error_s = self._at_s - target_s
        index = self._sound.index(int(round(self._at_s * self.rate)))
        self.last_start = index * self._sound.grid_n
        self._at_s += FRAME_S
        return self._sound.packets[index]

    async def recv(self) -> av.Packet:
        if self.readyState != "live":
            raise MediaStreamError
        now = self._clock()
        if self._start_s is None:
            self._start_s = now
        due = self._start_s + self._pts / self.rate
        if due > now:
            await asyncio.sleep(due - now)
        elif now - due > 0.5:  # the sender stalled: start the timeline again rather than send a burst
            self._start_s = now - self._pts / self.rate
        resyncs = self.resyncs
        data = self._packet(self._position(self._clock()))
        if self._on_frame is not None:
            self._on_frame(self._at_s is not None, self.resyncs != resyncs)
        packet = av.Packet(data)
        packet.pts = self._pts
        packet.time_base = self._time_base
        self._pts += self.frame_n
        self.frames_sent += 1
        return packet
