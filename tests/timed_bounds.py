"""What each timed test measured, next to its bound: one JSON line per check, so that several runs of the suite give
every wall-clock or rate bound its margin (``python scripts/timed_margins.py LOG...`` prints the table).

A timed test calls :func:`record_bound` just before its assert, with the numbers the assert uses. The line goes to
the file named by ``VVCAST_TIMED_LOG`` when that variable is set; otherwise nothing is written. Recording never
changes a test's result: a log that cannot be written is skipped silently, and the assert still decides.

Each line: ``{"test": nodeid, "name": measure, "measured": value or null, "bound": value, "kind": "max"|"min",
"t_s": unix time}``; kind ``max`` means the measure must stay at or under the bound (a time, a gap), ``min`` at or
over it (a rate, a count, a fraction).
"""

from __future__ import annotations

import json
import math
import os
import time
from typing import Literal

LOG_ENV = "VVCAST_TIMED_LOG"
Kind = Literal["max", "min"]
KINDS = ("max", "min")


def _number(value: float | None) -> float | None:
    """A JSON-safe number: None (not measured: the thing never happened) for None, NaN or something not numeric."""
    try:
        value = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return value if not math.isnan(value) else None


def record_bound(test_id: str, name: str, measured: float | None, bound: float, kind: Kind) -> None:
    """Append what ``test_id`` (pytest's ``request.node.nodeid``) measured as ``name`` (units in the name: ``_s``,
    ``_ms``, ``_fps``) against ``bound`` to the log of ``VVCAST_TIMED_LOG``. A no-op when the variable is unset."""
    if kind not in KINDS:  # a mistake in the test itself: shown on every run, logged or not
        raise ValueError(f"record_bound: kind must be one of {KINDS}, not {kind!r} ({test_id} {name})")
    path = os.environ.get(LOG_ENV)
    if not path:
        return
    line = {
        "test": test_id,
        "name": name,
        "measured": _number(measured),
        "bound": _number(bound),
        "kind": kind,
        "t_s": round(time.time(), 3),
    }
    text = json.dumps(line, allow_nan=True) + "\n"  # inf stays inf (a bound of no limit); NaN became null
    try:
        with open(path, "a", encoding="utf-8") as log:
            log.write(text)
    except OSError:
        return
