"""The reconnect schedule: how long a client waits before each attempt to get a new session after losing one, and
the fake headset's loop of attempts that keeps it (:func:`reconnect`).

One schedule for every client of the project: the fake headset (``vvcast replay --reconnect``) and the web client
(client_web/js/connection.js ``RECONNECT``, which tests/browser/test_client_units.py checks equal to this one).
The waits double from ``first_s`` up to ``cap_s`` and each is multiplied by a random factor in
``[1 - jitter, 1 + jitter]``, so that the headsets of a restarted server, which all lost their sessions at the same
moment, come back spread out instead of at the same instant (no thundering herd).

A client keeps trying at the cap's pace while the server is down: an attempt against a server that is not there is
refused at once and costs nothing, and the cap bounds how late a client sees the server come up: at most
``latest_s`` after it answers /readyz, plus the attempt itself (WebSocket, hello, WebRTC's ICE and DTLS).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import random
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from headset.link import ReplayError

log = logging.getLogger(__name__)
L = TypeVar("L")


@dataclass(frozen=True)
class ReconnectSchedule:
    """Waits (s) before reconnect attempts: ``first_s`` doubling (``factor``) up to ``cap_s``, each jittered."""

    first_s: float  # the wait before the first attempt, unjittered
    factor: float  # each wait this many times the one before, up to the cap
    cap_s: float  # the longest wait, unjittered: a client that keeps failing tries at this pace
    jitter: float  # each wait times a factor uniform in [1 - jitter, 1 + jitter]

    def base_s(self, attempt: int) -> float:
        """The unjittered wait (s) before attempt ``attempt`` (0: the first after the loss)."""
        return min(self.first_s * self.factor ** max(attempt, 0), self.cap_s)

    def wait_s(self, attempt: int, u: float) -> float:
        """The wait (s) before attempt ``attempt``, jittered by ``u`` (uniform in [0, 1): ``random.random()``)."""
        return self.base_s(attempt) * (1.0 - self.jitter + 2.0 * self.jitter * u)

    @property
    def longest_wait_s(self) -> float:
        """The longest any wait can be (s): at the cap, jittered up. A client that tries while the server is down
        starts an attempt at most this long after the server can take it."""
        return self.cap_s * (1.0 + self.jitter)


#: the project's schedule (docs/replay.md, docs/client.md): 0.25 s, 0.5 s, then every 0.5 s, each x0.5-1.5
RECONNECT = ReconnectSchedule(first_s=0.25, factor=2.0, cap_s=0.5, jitter=0.5)


async def reconnect(
    open_link: Callable[[], Awaitable[L]],
    event: dict[str, Any],
    now_ms: Callable[[], float],
    stop: asyncio.Event,
    until_ms: float,
    rng: random.Random,
) -> L | None:
    """Try ``open_link()`` by :data:`RECONNECT` until one attempt opens a session (returned), ``until_ms`` (the
    ``now_ms`` clock) passes or ``stop`` is set (None). ``event`` (a ``summary.reconnects`` entry, docs/replay.md)
    gets ``attempts``, ``tried_ms`` (when the last attempt began), ``failed`` (the last failed attempt's error) and
    ``back_ms`` (when the session was up, None until then)."""
    event.update(attempts=0, tried_ms=None, back_ms=None)
    attempt = 0
    while now_ms() < until_ms and not stop.is_set():
        with contextlib.suppress(asyncio.TimeoutError):  # jittered: a restarted server's clients spread out
            await asyncio.wait_for(stop.wait(), RECONNECT.wait_s(attempt, rng.random()))
        if stop.is_set():
            break
        attempt += 1
        event["attempts"], event["tried_ms"] = attempt, now_ms()
        try:
            link = await open_link()
        except (ReplayError, TimeoutError) as exc:
            log.info("reconnect attempt %d failed: %s", attempt, exc)
            event["failed"] = f"attempt {attempt}: {exc}"  # while a server restarts: refused
            continue
        event["back_ms"] = now_ms()
        log.info("reconnected after %.0f ms (%d attempts)", now_ms() - event["lost_ms"], attempt)
        return link
    return None
