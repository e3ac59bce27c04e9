"""The demo's soundtrack (docs/assets.md, "Sound"): a tone burst (a marker) at the start of every
``EVERY_FRAMES``-th content frame over a quiet hum, each marker's pitch telling which one it is, so that a listener
(the fake headset, the browser test) can say which content frame it hears even after a loss, and compare when it
plays with when that frame is shown.

Marker ``k`` starts exactly at content time ``k * EVERY_FRAMES / fps`` s and sounds at ``pitch_hz(k)``: one of
``len(PITCHES_HZ)`` pitches, ``k mod len(PITCHES_HZ)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from server.asset.audio import SAMPLE_RATE_HZ, Pcm

EVERY_FRAMES = 15
PITCHES_HZ = (600.0, 800.0, 1000.0, 1200.0, 1400.0, 1600.0, 1800.0, 2000.0)
BURST_S = 0.06  # each marker's length
RAMP_S = 0.003  # its raised-cosine fade in and out
BURST_LEVEL = 0.5  # of full scale
HUM_HZ, HUM_LEVEL = 220.0, 0.05  # the quiet tone between (and under) the markers


def pitch_hz(k: int) -> float:
    return PITCHES_HZ[k % len(PITCHES_HZ)]


def marker_frames(frame_count: int) -> list[int]:
    """The content frames a marker starts on."""
    return list(range(0, frame_count, EVERY_FRAMES))


def soundtrack(frame_count: int, fps: float) -> Pcm:
    """The soundtrack of ``frame_count`` frames at ``fps``: mono 48 kHz, exactly the frames' length,
    deterministic (the same samples on every machine)."""
    n = int(round(frame_count / fps * SAMPLE_RATE_HZ))
    t = np.arange(n) / SAMPLE_RATE_HZ
    signal = HUM_LEVEL * np.sin(2 * np.pi * HUM_HZ * t)
    burst_n = int(round(BURST_S * SAMPLE_RATE_HZ))
    ramp_n = int(round(RAMP_S * SAMPLE_RATE_HZ))
    envelope = np.ones(burst_n)
    fade = 0.5 - 0.5 * np.cos(np.pi * np.arange(ramp_n) / ramp_n)
    envelope[:ramp_n], envelope[-ramp_n:] = fade, fade[::-1]
    for k, frame in enumerate(marker_frames(frame_count)):
        start = int(round(frame / fps * SAMPLE_RATE_HZ))
        stop = min(n, start + burst_n)
        local = np.arange(stop - start) / SAMPLE_RATE_HZ
        signal[start:stop] += BURST_LEVEL * envelope[: stop - start] * np.sin(2 * np.pi * pitch_hz(k) * local)
    samples = np.round(np.clip(signal, -1.0, 1.0) * 32767).astype(np.int16)
    return Pcm(samples.reshape(-1, 1))


@dataclass(frozen=True)
class Marker:
    """A marker heard: when it starts (s, on the clock of the samples given) and which pitch (an index into
    ``PITCHES_HZ``: the marker number mod ``len(PITCHES_HZ)``)."""

    t_s: float
    pitch: int


class MarkerDetector:
    """Finds the markers in a stream of mono samples fed in pieces of any size (:meth:`feed`), each piece with
    the time of its first sample: an onset where the level first crosses a third of the burst's (the hum, a tenth
    of the burst, never does), and the pitch from the spectrum of the burst's first ``BURST_S / 2`` s."""

    THRESHOLD = BURST_LEVEL / 3
    REFRACTORY_S = 2 * BURST_S

    def __init__(self, sample_rate: int = SAMPLE_RATE_HZ) -> None:
        self.rate = sample_rate
        self._last_onset_s = -np.inf
        self._pending: tuple[float, list[np.ndarray]] | None = None  # an onset waiting for its burst's samples

    def feed(self, samples: np.ndarray, t0_s: float) -> list[Marker]:
        """``samples``: float in [-1, 1] (or int16); ``t0_s``: the time of the first. The markers completed."""
        x = np.asarray(samples, dtype=np.float64).reshape(-1)
        if samples.dtype == np.int16:
            x = x / 32768.0
        found: list[Marker] = []
        start = 0
        while start < len(x):
            if self._pending is not None:
                onset_s, parts = self._pending
                need = int(BURST_S / 2 * self.rate) - sum(len(p) for p in parts)
                parts.append(x[start : start + need])
                start += len(parts[-1])
                if sum(len(p) for p in parts) >= int(BURST_S / 2 * self.rate):
                    found.append(Marker(onset_s, self._pitch(np.concatenate(parts))))
                    self._pending = None
                continue
            above = np.flatnonzero(np.abs(x[start:]) > self.THRESHOLD)
            hit = next(
                (
                    int(i) + start
                    for i in above
                    if t0_s + (i + start) / self.rate > self._last_onset_s + self.REFRACTORY_S
                ),
                None,
            )
            if hit is None:
                break
            onset_s = t0_s + hit / self.rate
            self._last_onset_s = onset_s
            self._pending = (onset_s, [])
            start = hit
        return found

    def _pitch(self, burst: np.ndarray) -> int:
        t = np.arange(len(burst)) / self.rate
        window = np.hanning(len(burst))
        power = [abs(np.sum(burst * window * np.exp(-2j * np.pi * f * t))) for f in PITCHES_HZ]
        return int(np.argmax(power))
