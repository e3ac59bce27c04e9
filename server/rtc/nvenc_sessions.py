"""How many H.264 streams of this process encode with NVENC and how many with libx264, and the NVENC limit.

Consumer NVIDIA cards (GeForce) allow only a few NVENC sessions at once per system (NVIDIA's "Video Encode and
Decode GPU Support Matrix"); one more fails to open, or worse, stalls. So a stream takes an NVENC slot before it
opens NVENC and encodes with libx264 when none is left (``--nvenc-sessions``; with ``--processes`` above 1 the front
gives each worker its share of its GPU's limit, server/web/box/gpus.py). A stream gives its slot back when its
encoder is garbage-collected (the session closed) or falls back to libx264. The counts are /metrics'
``vvcast_encoder_sessions{encoder}``."""

from __future__ import annotations

import logging
import threading
import weakref
from collections.abc import Iterator
from typing import Any

from prometheus_client.core import GaugeMetricFamily

LOG = logging.getLogger("vvcast.encoder")
#: ``--nvenc-sessions unlimited`` (more sessions than any box opens; server.config.values.NVENC_UNLIMITED, which
#: the RTC seam may not import, is the same number)
NVENC_UNLIMITED = 1 << 30
#: NVENC sessions at once on one consumer (GeForce / TITAN) card, per NVIDIA's support matrix for current drivers
GEFORCE_NVENC_SESSIONS = 8
#: the names the counts use: /metrics' ``encoder`` label
NVENC_LABEL, X264_LABEL = "nvenc", "x264"


def default_nvenc_sessions(gpu_name: str | None) -> int:
    """NVENC sessions one GPU of this name allows: GEFORCE_NVENC_SESSIONS for consumer cards (GeForce, TITAN, and
    "NVIDIA RTX <number>" names without a professional mark), else NVENC_UNLIMITED (Quadro, RTX A / Ada
    professional, Tesla and data-centre cards); NVENC_UNLIMITED without a name."""
    name = (gpu_name or "").lower()
    if "geforce" in name or "titan" in name:
        return GEFORCE_NVENC_SESSIONS
    professional = ("quadro", "tesla", "rtx a", " ada", "grid")
    rest = name.removeprefix("nvidia rtx ")
    if rest != name and rest[:1].isdigit() and not any(mark in name for mark in professional):
        return GEFORCE_NVENC_SESSIONS
    return NVENC_UNLIMITED


class EncoderSessions:
    """The process's H.264 streams by encoder, and the NVENC limit (thread-safe: encoders run in aiortc's
    encoder threads)."""

    def __init__(self, limit: int = NVENC_UNLIMITED) -> None:
        self.limit = limit
        self._lock = threading.RLock()  # a finalizer may run inside a locked section
        self._counts = {NVENC_LABEL: 0, X264_LABEL: 0}
        self._held: dict[int, tuple[str, Any]] = {}  # id(encoder) -> (its label, its finalizer)

    def counts(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counts)

    def _drop(self, key: int) -> None:
        with self._lock:
            held = self._held.pop(key, None)
            if held is not None:
                self._counts[held[0]] -= 1

    def _set(self, encoder: Any, label: str) -> None:
        """Count ``encoder`` (already locked) under ``label``, moving it from its previous one."""
        key = id(encoder)
        held = self._held.get(key)
        if held is not None:
            self._counts[held[0]] -= 1
            finalizer = held[1]
        else:
            finalizer = weakref.finalize(encoder, self._drop, key)
        self._held[key] = (label, finalizer)
        self._counts[label] += 1

    def take_nvenc(self, encoder: Any) -> bool:
        """Whether ``encoder`` may open NVENC: True (counted as nvenc) while fewer than ``limit`` hold a slot, else
        False (it counts as x264)."""
        with self._lock:
            held = self._held.get(id(encoder))
            if held is not None and held[0] == NVENC_LABEL:
                return True
            if self._counts[NVENC_LABEL] >= self.limit:
                self._set(encoder, X264_LABEL)
                return False
            self._set(encoder, NVENC_LABEL)
            return True

    def use_x264(self, encoder: Any) -> None:
        """``encoder`` encodes with libx264 (from the start, or after NVENC failed: its slot is given back)."""
        with self._lock:
            held = self._held.get(id(encoder))
            if held is None or held[0] != X264_LABEL:
                self._set(encoder, X264_LABEL)

    def collect(self) -> Iterator[GaugeMetricFamily]:
        """prometheus_client's collector interface: ``vvcast_encoder_sessions{encoder}``."""
        family = GaugeMetricFamily(
            "vvcast_encoder_sessions", "H.264 streams encoding now, by encoder (nvenc, x264)", labels=["encoder"]
        )
        for label, n in self.counts().items():
            family.add_metric([label], n)
        yield family


#: this process's counts (aiortc's encoder factory is process-wide too)
SESSIONS = EncoderSessions()


def set_limit(asked: int | None, gpu_name: str | None) -> int:
    """Set this process's NVENC limit: ``asked`` (``--nvenc-sessions``), or from the GPU's name when None."""
    SESSIONS.limit = default_nvenc_sessions(gpu_name) if asked is None else asked
    if gpu_name and SESSIONS.limit < NVENC_UNLIMITED:
        LOG.info("NVENC: at most %d session(s) in this process; more encode with libx264", SESSIONS.limit)
    return SESSIONS.limit
