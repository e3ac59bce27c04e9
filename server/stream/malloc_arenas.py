"""Bound glibc's malloc arenas for the serving process. Every session brings new threads (its render worker,
aiortc's encoder), and glibc gives threads arenas of their own, up to 8 per core, that it rarely returns to the
system: a server whose sessions come and go grew by 30-45 MB a round of four sessions with the default and by about
5 MB with two arenas (tests/server/test_soak_short.py). The same advice is given for other threaded Python
servers (e.g. gunicorn's MALLOC_ARENA_MAX)."""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os

LOG = logging.getLogger("vvcast.app")
M_ARENA_MAX = -8  # glibc's mallopt parameter number (malloc.h)


def limit_malloc_arenas(count: int = 2) -> bool:
    """``mallopt(M_ARENA_MAX, count)`` unless MALLOC_ARENA_MAX is set already; False where it does not apply
    (not glibc)."""
    if os.environ.get("MALLOC_ARENA_MAX"):
        return True
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        ok = bool(libc.mallopt(M_ARENA_MAX, count))
    except (OSError, AttributeError):
        return False
    if ok:
        LOG.debug("malloc arenas limited to %d", count)
    return ok
