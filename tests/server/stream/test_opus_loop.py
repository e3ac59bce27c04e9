"""The soundtrack's pre-encoded Opus packets (server/stream/opus_loop.py), decoded by aiortc's own Opus decoder and
held against aiortc's own encoder (the library version, what the sender would have encoded from the same samples):
each 5 ms phase decodes to the loop's sound from its own start, with the same delay as aiortc's encode, across the
loop's end too."""

from __future__ import annotations

import av
import numpy as np
import pytest
from aiortc.codecs.opus import OpusDecoder, OpusEncoder
from aiortc.jitterbuffer import JitterFrame

from server.asset.audio import OPUS_FRAME, Pcm
from server.stream.audio_track import FRAME_S
from server.stream.opus_loop import GRID_S, encode_loop

RATE = 48000
LOOP_S = 1.0


def _tones(seconds: float, channels: int = 1) -> Pcm:
    """Two steady tones: a lossy codec's output is comparable with its input sample by sample."""
    t = np.arange(int(seconds * RATE)) / RATE
    mono = 6000 * np.sin(2 * np.pi * 440 * t) + 3000 * np.sin(2 * np.pi * 1250 * t)
    return Pcm(np.repeat(mono[:, None], channels, axis=1).astype(np.int16))


def _decode(packets: list[bytes]) -> np.ndarray:
    """aiortc's decoder (stereo out), as the fake headset runs it; the left channel."""
    decoder = OpusDecoder()
    out = [
        frame.to_ndarray().reshape(-1, 2)[:, 0]
        for k, data in enumerate(packets)
        for frame in decoder.decode(JitterFrame(data=data, timestamp=k * OPUS_FRAME))
    ]
    return np.concatenate(out).astype(float)


def _delay(decoded: np.ndarray, source: np.ndarray) -> int:
    """The lag (samples) at which ``decoded`` best matches ``source`` (searched over 0-20 ms)."""
    n = len(source) - 1000
    errors = [np.mean((decoded[lag : lag + n] - source[:n]) ** 2) for lag in range(0, 960)]
    return int(np.argmin(errors))


def _snr_db(decoded: np.ndarray, source: np.ndarray, lag: int) -> float:
    n = len(source) - 1000
    a, b = decoded[lag : lag + n], source[:n]
    return float(10 * np.log10(np.mean(b**2) / np.mean((a - b) ** 2)))


def test_each_phase_decodes_to_the_loop_from_its_step_with_aiortcs_delay() -> None:
    pcm = _tones(LOOP_S)
    loop = encode_loop(pcm, LOOP_S)
    assert loop.grid_n == int(GRID_S * RATE) and len(loop.packets) == int(LOOP_S / GRID_S)
    source = pcm.samples[:, 0].astype(float)
    # the library version: aiortc's encoder on the same samples, frame by frame from the loop's start
    encoder = OpusEncoder()
    reference = []
    for k in range(len(source) // OPUS_FRAME):
        frame = av.AudioFrame.from_ndarray(
            pcm.samples[k * OPUS_FRAME : (k + 1) * OPUS_FRAME].reshape(1, -1), format="s16", layout="mono"
        )
        frame.sample_rate = RATE
        frame.pts = k * OPUS_FRAME
        reference += encoder.encode(frame)[0]
    want = _delay(_decode(reference), source)
    assert 300 <= want <= 330  # libopus's look-ahead (312 samples, 6.5 ms), what the fake headset counts
    steps = OPUS_FRAME // loop.grid_n
    for phase in range(steps):
        first = phase + 8  # a stretch that starts inside the loop and plays over its end: 50 frames of a 1 s loop
        indices = [(first + steps * k) % len(loop.packets) for k in range(50)]
        decoded = _decode([loop.packets[i] for i in indices])
        from_step = np.roll(source, -first * loop.grid_n)  # the loop from the phase's step on, cyclic
        assert abs(_delay(decoded, from_step) - want) <= 2, phase  # within 0.04 ms of aiortc's encode
        assert _snr_db(decoded, from_step, want) > 15.0, phase  # the sound, not noise (a wrong step is ~0 dB)


def test_silence_and_stereo_and_the_nearest_step() -> None:
    loop = encode_loop(_tones(0.5, channels=2), 0.5)
    assert loop.channels == 2 and loop.sample_rate == RATE
    assert np.abs(_decode([loop.silence] * 5)).max() < 50
    assert loop.index(0) == 0 and loop.index(119) == 0 and loop.index(121) == 1
    assert loop.index(loop.loop_n + 240) == 1 and loop.index(-240) == len(loop.packets) - 1
    assert loop.index(loop.loop_n - 100) == 0  # nearer the loop's start, after its end, than its last step


def test_a_loop_off_the_step_grid_is_padded_and_bad_input_is_refused() -> None:
    loop = encode_loop(_tones(0.3), 0.3 + 0.0031)  # longer than the sound: silence to its end
    assert loop.loop_n == int(round(0.3031 * RATE)) and len(loop.packets) == -(-loop.loop_n // loop.grid_n)
    with pytest.raises(ValueError, match="44100 Hz"):
        encode_loop(Pcm(np.zeros((4410, 1), np.int16), sample_rate=44100), 0.1)
    with pytest.raises(ValueError, match="loop_s"):
        encode_loop(_tones(0.1), 0.0)
    with pytest.raises(ValueError, match="divide"):
        encode_loop(_tones(0.1), 0.1, grid_s=FRAME_S * 0.3)
