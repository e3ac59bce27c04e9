"""The predictors a live session may use: the registry's that can be built with no options (found once, on
first use; e.g. ``autoreg`` needs a training trace and is left out, with the reason logged)."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

LOG = logging.getLogger("vvcast.app")


def live_predictors() -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``(make(name) -> Predictor, names() -> list[str])`` over predictor.registry."""
    usable: list[str] = []

    def make(name: str) -> Any:
        from predictor.registry import make_predictor

        return make_predictor(name)

    def names() -> list[str]:
        if not usable:
            from predictor.registry import available_predictors

            for name in available_predictors():
                try:
                    make(name)
                except Exception as exc:  # any failure means "not usable live"
                    LOG.warning("predictor %s cannot run live: %s", name, exc)
                else:
                    usable.append(name)
            if not usable:
                raise RuntimeError("no predictor of predictor.registry can be built without options")
        return list(usable)

    return make, names
