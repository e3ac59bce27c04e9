"""Releasing one resource with a time limit, never raising: a close that fails is logged, one that hangs is
left behind (not awaited again, so that a close stuck in a thread cannot hold the caller with it)."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable
from typing import Any

LOG = logging.getLogger("vvcast.session")


async def release(what: str, closing: Awaitable[Any], timeout_s: float) -> bool:
    """Await ``closing`` for at most ``timeout_s``; True when it finished without an error."""
    task = asyncio.ensure_future(closing)
    done, _ = await asyncio.wait({task}, timeout=timeout_s)
    if not done:
        task.cancel()
        LOG.error("%s did not close within %.0f s; left behind", what, timeout_s)
        return False
    if not task.cancelled() and task.exception() is not None:
        LOG.error("closing %s failed: %r", what, task.exception())
        return False
    return True
