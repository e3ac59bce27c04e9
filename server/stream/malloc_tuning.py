"""glibc malloc settings for the serving process.

- **Arenas, at most two** (``M_ARENA_MAX``): every session brings new threads (its render worker, aiortc's
  encoder), and glibc gives threads arenas of their own, up to 8 per core, that it rarely returns to the system: a
  server whose sessions come and go grew by 30-45 MB a round of four sessions with the default and by about 5 MB
  with two arenas (tests/server/web/test_soak_short.py). The same advice is given for other threaded Python servers
  (e.g. gunicorn's MALLOC_ARENA_MAX).
- **A fixed mmap threshold of 128 KiB** (``M_MMAP_THRESHOLD``): glibc starts at 128 KiB but raises the threshold
  to the size of every mmapped block that is freed (up to 32 MiB), so after the first session's frames (a 640x480
  RGB frame is 900 KiB; a stereo headset frame tens of MiB) all later frame buffers come from the arenas' heaps,
  where a long-lived small block above them keeps the freed space from going back. Fixed, every frame-sized
  buffer is its own mapping, returned on free: idle resident memory after a round of four 640x480 sessions
  319-369 MB over six rounds against 408-481 MB with the sliding threshold (docs/measurements.md).

Both are skipped where the environment sets them already (``MALLOC_ARENA_MAX``, ``MALLOC_MMAP_THRESHOLD_``: an
operator's choice wins) and where the C library is not glibc.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
from dataclasses import dataclass

LOG = logging.getLogger("vvcast.app")
M_MMAP_THRESHOLD = -3  # glibc's mallopt parameter numbers (malloc.h)
M_ARENA_MAX = -8
ARENAS = 2
MMAP_THRESHOLD_BYTES = 128 * 1024


@dataclass(frozen=True)
class MallocTuning:
    """What :func:`tune_malloc` set: True set here, False not applied (not glibc, or mallopt refused), None left
    to the environment's own setting."""

    arena_max: bool | None
    mmap_threshold: bool | None


def _mallopt(libc: ctypes.CDLL | None, param: int, value: int, env: str) -> bool | None:
    if os.environ.get(env):
        return None
    if libc is None:
        return False
    try:
        return bool(libc.mallopt(param, value))
    except AttributeError:  # a C library without mallopt
        return False


def tune_malloc(arenas: int = ARENAS, mmap_threshold_bytes: int = MMAP_THRESHOLD_BYTES) -> MallocTuning:
    """``mallopt(M_ARENA_MAX, arenas)`` and ``mallopt(M_MMAP_THRESHOLD, mmap_threshold_bytes)`` (see the module
    docstring). Call before the first session's threads start."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name) if name else None
    except OSError:
        libc = None
    out = MallocTuning(
        arena_max=_mallopt(libc, M_ARENA_MAX, arenas, "MALLOC_ARENA_MAX"),
        mmap_threshold=_mallopt(libc, M_MMAP_THRESHOLD, mmap_threshold_bytes, "MALLOC_MMAP_THRESHOLD_"),
    )
    LOG.debug("malloc: %s", out)
    return out
