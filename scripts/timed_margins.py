#!/usr/bin/env python3
"""The timed tests' margins from several runs: reads the JSON lines that tests/timed_bounds.py's ``record_bound``
wrote (``VVCAST_TIMED_LOG=FILE pytest ...``, one or more files) and prints a markdown table, one row per test and
measure: its bound, how many runs recorded it, the worst value of those runs and the margin.

The margin is bound / worst for a ``max`` bound (a time that must stay under it) and worst / bound for a ``min``
bound (a rate or a count that must stay over it); a margin under 2x is flagged, since such a bound is what a slower
box misses at random. Where the bound changes from run to run (a bound that allows for late ticks, say) each run's
own margin is taken and the worst run is shown with its own bound. A measure recorded as null (the thing never
happened: no resume, no first frame) counts as margin 0.

    python scripts/timed_margins.py /work/notes/run1.jsonl /work/notes/run2.jsonl
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

FLAG_BELOW = 2.0  # a margin under this is flagged


class LogError(ValueError):
    """A log line that is not a bound's record."""


@dataclass(frozen=True)
class Record:
    """One check of one run: ``measured`` (None when the thing never happened) against ``bound``."""

    test: str
    name: str
    measured: float | None
    bound: float
    kind: str  # "max": measured <= bound; "min": measured >= bound

    def margin(self) -> float:
        """How many times over its bound the check held: >= 1 passed, < 1 failed; inf where it cannot be missed."""
        m, b = self.measured, self.bound
        if m is None:
            return 0.0
        if self.kind == "max":
            if m <= 0:
                return math.inf if b >= 0 else 0.0
            return b / m if b >= 0 else 0.0
        if b <= 0:
            return math.inf if m >= b else 0.0
        return m / b if m > 0 else 0.0


@dataclass(frozen=True)
class Row:
    """The worst of a test's runs for one measure."""

    test: str
    name: str
    kind: str
    runs: int
    worst: Record
    bounds: tuple[float, float]  # the least and greatest bound of the runs

    @property
    def margin(self) -> float:
        return self.worst.margin()

    @property
    def flagged(self) -> bool:
        return self.margin < FLAG_BELOW


def parse_line(text: str, where: str) -> Record:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise LogError(f"{where}: not JSON ({exc.msg})") from None
    if not isinstance(data, dict):
        raise LogError(f"{where}: not a JSON object")
    missing = [k for k in ("test", "name", "measured", "bound", "kind") if k not in data]
    if missing:
        raise LogError(f"{where}: no {', '.join(missing)}")
    kind, measured, bound = data["kind"], data["measured"], data["bound"]
    if kind not in ("max", "min"):
        raise LogError(f"{where}: kind must be max or min, not {kind!r}")
    if not _is_number(bound) or (measured is not None and not _is_number(measured)):
        raise LogError(f"{where}: measured and bound must be numbers (measured may be null)")
    return Record(
        str(data["test"]), str(data["name"]), None if measured is None else float(measured), float(bound), kind
    )


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and not math.isnan(value)


def read_logs(paths: list[Path]) -> list[Record]:
    records: list[Record] = []
    for path in paths:
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise LogError(f"{path}: cannot be read ({exc.__class__.__name__}: {exc.strerror or exc})") from None
        for number, line in enumerate(text.splitlines(), 1):
            if line.strip():
                records.append(parse_line(line, f"{path}:{number}"))
    return records


def rows(records: list[Record]) -> list[Row]:
    """One row per (test, measure), in the order first seen; its worst run is the one with the least margin (the
    first of equal ones)."""
    groups: dict[tuple[str, str], list[Record]] = {}
    for r in records:
        groups.setdefault((r.test, r.name), []).append(r)
    out = []
    for (test, name), group in groups.items():
        kinds = {r.kind for r in group}
        if len(kinds) > 1:
            raise LogError(f"{test} {name}: recorded as both max and min")
        worst = min(group, key=lambda r: r.margin())
        bounds = (min(r.bound for r in group), max(r.bound for r in group))
        out.append(Row(test, name, group[0].kind, len(group), worst, bounds))
    return out


def _num(value: float | None) -> str:
    if value is None:
        return "never"
    if math.isinf(value):
        return "inf"
    return f"{value:.4g}"


def table(rows_: list[Row]) -> str:
    lines = [
        "| test | measure | bound | runs | worst | margin | < 2x |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows_:
        sign = "<=" if r.kind == "max" else ">="
        low, high = r.bounds
        bound = (
            f"{sign} {_num(low)}"
            if low == high
            else f"{sign} {_num(low)}..{_num(high)} (this run {_num(r.worst.bound)})"
        )
        margin = "inf" if math.isinf(r.margin) else f"{r.margin:.2f}x"
        flag = ("**FAILED**" if r.margin < 1 else "**yes**") if r.flagged else ""
        lines.append(f"| {r.test} | {r.name} | {bound} | {r.runs} | {_num(r.worst.measured)} | {margin} | {flag} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="timed_margins", description=__doc__.split("\n\n")[0])
    parser.add_argument("logs", nargs="+", type=Path, metavar="LOG", help="JSON lines written by record_bound")
    args = parser.parse_args(argv)
    try:
        found = rows(read_logs(args.logs))
    except LogError as exc:
        print(f"timed_margins: error: {exc}", file=sys.stderr)
        return 2
    if not found:
        print(f"timed_margins: error: no records in {', '.join(map(str, args.logs))}", file=sys.stderr)
        return 2
    print(table(found))
    flagged = sum(r.flagged for r in found)
    print(f"\n{len(found)} measures, {flagged} with a margin under {FLAG_BELOW:g}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
