"""The server's clock for the wire (:func:`server_ms`), and the client-server clock offset from ping/pong, NTP style,
filtered by minimum round-trip time.

The server sends ``ping`` at server time ``t0``; the client answers with its clock ``client_ms`` at receipt;
the server gets the ``pong`` at ``t3``. Assuming the client's receipt sits halfway through the round trip,
``offset = client_ms - (t0 + t3) / 2`` (client clock minus server clock, ms) with an error of at most ``rtt /
2``. Of the last ``window`` samples, the one with the smallest RTT gives the estimate: queueing delays only
ever add to the RTT, so the fastest exchange is the least disturbed one."""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass


def server_ms() -> float:
    """The server's clock for the wire: monotonic, ms."""
    return time.monotonic() * 1000.0


@dataclass(frozen=True)
class ClockSample:
    server_sent_ms: float
    client_ms: float
    server_received_ms: float

    @property
    def rtt_ms(self) -> float:
        return self.server_received_ms - self.server_sent_ms

    @property
    def offset_ms(self) -> float:
        """Client clock minus server clock (ms)."""
        return self.client_ms - 0.5 * (self.server_sent_ms + self.server_received_ms)


class ClockOffsetEstimator:
    def __init__(self, window: int = 16) -> None:
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        self._samples: deque[ClockSample] = deque(maxlen=window)

    def add(self, server_sent_ms: float, client_ms: float, server_received_ms: float) -> ClockSample:
        """Take one exchange; ValueError when it is impossible (pong before ping, non-finite times)."""
        sample = ClockSample(server_sent_ms, client_ms, server_received_ms)
        if not all(math.isfinite(v) for v in (server_sent_ms, client_ms, server_received_ms)):
            raise ValueError("clock sample with a non-finite time")
        if sample.rtt_ms < 0:
            raise ValueError(f"pong received {-sample.rtt_ms:.3f} ms before its ping was sent")
        self._samples.append(sample)
        return sample

    def best(self) -> ClockSample | None:
        return min(self._samples, key=lambda s: s.rtt_ms) if self._samples else None

    @property
    def offset_ms(self) -> float | None:
        best = self.best()
        return None if best is None else best.offset_ms

    @property
    def rtt_ms(self) -> float | None:
        best = self.best()
        return None if best is None else best.rtt_ms

    def to_client_ms(self, server_ms: float) -> float | None:
        offset = self.offset_ms
        return None if offset is None else server_ms + offset

    def to_server_ms(self, client_ms: float) -> float | None:
        offset = self.offset_ms
        return None if offset is None else client_ms - offset

    def __len__(self) -> int:
        return len(self._samples)
