"""The content's soundtrack encoded once per server, as Opus packets that every session's audio track sends as
they are: a session then costs an RTP packet and its SRTP a frame, not an Opus encode in aiortc's thread pool.

A session's sound starts wherever its frames are (server/session/audio.py), not on a fixed grid, so the loop is
encoded at every ``GRID_S`` (5 ms) step: ``packets[i]`` holds the 20 ms Opus frame of the loop's samples from
``i * grid_n`` on (cyclic over the loop). Frame ``i`` follows frame ``i - 4``'s samples and encoder
state (the four 5 ms phases are four continuous encodes, each primed with the two frames before its first), so a
track that plays on (``i``, ``i + 4``, ...) decodes as one stream; a jump (a resync, the loop's end) starts a
frame of another encode, as a jump in the sound always was. A jump lands within half a step (2.5 ms) of where it
was asked.

The packets are libopus's, with the stored sound's channels and bit rate (server/asset/audio.py) and its 312
samples (6.5 ms) of look-ahead, as aiortc's own encoder gives them (the fake headset counts that delay).
``silence`` is one encoded frame of zeros.
"""

from __future__ import annotations

import fractions
from dataclasses import dataclass

import av
import numpy as np

from server.asset.audio import BITRATE_BPS, OPUS_FRAME, SAMPLE_RATE_HZ, Pcm, layout_for, s16_frame

GRID_S = 0.005  # where a jump can land: every 5 ms of the loop
PRIME_FRAMES = 2  # frames encoded (and dropped) before each phase's first, so that it has the samples before it


@dataclass(frozen=True)
class OpusLoop:
    """``packets[i]``: the Opus frame (``OPUS_FRAME`` samples, 20 ms) of the loop from sample ``i * grid_n`` on;
    ``loop_n`` samples in the loop at ``sample_rate`` Hz (48 kHz), ``channels`` 1 or 2; ``silence``: a frame of
    zeros."""

    packets: tuple[bytes, ...]
    silence: bytes
    grid_n: int
    loop_n: int
    sample_rate: int
    channels: int

    def index(self, start: int) -> int:
        """The packet whose first sample is nearest sample ``start`` (any integer: taken cyclically)."""
        return int(round((start % self.loop_n) / self.grid_n)) % len(self.packets)

    @property
    def nbytes(self) -> int:
        return sum(len(p) for p in self.packets)


def _encoder(channels: int) -> av.AudioCodecContext:
    codec = av.CodecContext.create("libopus", "w")
    codec.bit_rate = BITRATE_BPS[channels]
    codec.format = "s16"
    codec.layout = layout_for(channels)
    codec.sample_rate = SAMPLE_RATE_HZ
    codec.time_base = fractions.Fraction(1, SAMPLE_RATE_HZ)
    return codec


def _encode(codec: av.AudioCodecContext, samples: np.ndarray, pts: int) -> list[bytes]:
    frame = s16_frame(samples, codec.layout.name, SAMPLE_RATE_HZ, pts)
    frame.time_base = codec.time_base
    return [bytes(p) for p in codec.encode(frame)]


def encode_loop(pcm: Pcm, loop_s: float, grid_s: float = GRID_S) -> OpusLoop:
    """Encode ``pcm``'s first ``loop_s`` seconds (padded with silence to it) as an :class:`OpusLoop`. ValueError
    when the rate is not Opus's 48 kHz (the stored sound always is) or ``loop_s`` is not positive."""
    if pcm.sample_rate != SAMPLE_RATE_HZ:
        raise ValueError(f"the soundtrack is {pcm.sample_rate} Hz: Opus packets are encoded from {SAMPLE_RATE_HZ} Hz")
    if not loop_s > 0:
        raise ValueError(f"loop_s must be > 0, got {loop_s}")
    grid_n = int(round(grid_s * SAMPLE_RATE_HZ))
    if grid_n <= 0 or OPUS_FRAME % grid_n:
        raise ValueError(f"grid_s {grid_s} must divide an Opus frame ({OPUS_FRAME} samples)")
    phases = OPUS_FRAME // grid_n
    loop_n = int(round(loop_s * SAMPLE_RATE_HZ))
    samples = pcm.samples[:loop_n]
    if len(samples) < loop_n:  # shorter than the frames (by less than a frame): silence to the loop's end
        samples = np.concatenate([samples, np.zeros((loop_n - len(samples), pcm.channels), np.int16)])
    count = -(-loop_n // grid_n)  # grid steps in the loop, the last one maybe short
    offsets = np.arange(OPUS_FRAME)
    packets: dict[int, bytes] = {}
    for phase in range(phases):
        codec = _encoder(pcm.channels)
        indices = list(range(phase - PRIME_FRAMES * phases, count, phases))
        for k, i in enumerate(indices):
            out = _encode(codec, samples[(i * grid_n + offsets) % loop_n], k * OPUS_FRAME)
            if len(out) != 1:  # libopus gives one packet a frame at once: anything else is a codec we do not know
                raise RuntimeError(f"libopus gave {len(out)} packets for one frame")
            if i >= 0:
                packets[i] = out[0]
    codec = _encoder(pcm.channels)
    zeros = np.zeros((OPUS_FRAME, pcm.channels), np.int16)
    silence = [_encode(codec, zeros, k * OPUS_FRAME)[0] for k in range(PRIME_FRAMES + 1)][-1]
    return OpusLoop(tuple(packets[i] for i in range(count)), silence, grid_n, loop_n, SAMPLE_RATE_HZ, pcm.channels)
