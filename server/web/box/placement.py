"""Which worker takes a new session: the least loaded of those that have room, by open sessions first (each is
a render thread and an encoder), then by the CPU the worker measured using (its /readyz ``cpu_s``, as a share of
one core), then by its number, so the same loads always give the same choice (never chance).

While a worker that died is being started again, a new session waits for it (:func:`wait_for_restart`) rather
than go to a worker that already has one: the dead worker's own headsets reconnect within a second, before it is
back, and placed at once they would all land on the others and stay there, two workers' sessions on one."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class WorkerLoad:
    """One worker as placement sees it. ``sessions``: open on it now, the front's relays included (counted the
    moment one is placed, before the worker has seen it); ``cpu_share``: CPU time per wall second lately (1.0 =
    one core busy)."""

    index: int
    up: bool
    sessions: int
    max_sessions: int
    cpu_share: float = 0.0
    draining: bool = False
    coming_back: bool = False  # died while it served and is being started again (not one that failed to start)

    @property
    def has_room(self) -> bool:
        return self.up and not self.draining and self.sessions < self.max_sessions


def choose(workers: Sequence[WorkerLoad]) -> int | None:
    """The index of the worker for a new session, or None when none has room."""
    open_ones = [w for w in workers if w.has_room]
    if not open_ones:
        return None
    return min(open_ones, key=lambda w: (w.sessions, w.cpu_share, w.index)).index


def wait_for_restart(workers: Sequence[WorkerLoad]) -> bool:
    """Whether a new session should wait for a worker that is coming back rather than be placed now: some worker is
    coming back, and every worker with room already has a session (or none has room), so that placing it now would
    leave the box two sessions or more out of balance once that worker is up."""
    if not any(w.coming_back for w in workers):
        return False
    return all(w.sessions >= 1 for w in workers if w.has_room)
