"""A session's predictor, by name, from the live registry (server/web/live_predictors.py): the protocol error
that says why when it is unknown or cannot start."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from server.protocol import ProtocolError


def new_predictor(
    names: Callable[[], list[str]],
    make: Callable[[str], Any],
    name: str,
    ref: str,
    error: type[ProtocolError] = ProtocolError,
) -> Any:
    """A new predictor ``name``; ``error`` (``unavailable`` or ``unknown_predictor``, ``ref`` the field) when the
    registry is broken, the name is unknown, or the predictor cannot start."""
    try:
        known = names()
    except Exception as exc:  # the predictor package is broken or missing
        raise error("unavailable", f"no predictors: {exc}", ref) from None
    if name not in known:
        raise error(
            "unknown_predictor",
            f"predictor {name!r} is unknown or cannot run live; available: {', '.join(known)}",
            ref,
        )
    try:
        return make(name)
    except Exception as exc:
        raise error("unavailable", f"predictor {name!r} cannot start: {exc}", ref) from None
