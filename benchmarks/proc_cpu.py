"""CPU time from /proc, for benchmarks that run the server and the fake headsets as processes of their own: a
process tree's (a server and the worker processes it starts) and the whole box's."""

from __future__ import annotations

import os
from pathlib import Path

CLK_TCK = os.sysconf("SC_CLK_TCK")


def descendants(pid: int) -> list[int]:
    """pid and every live process below it (a server that starts worker processes)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                todo += [int(c) for c in (task / "children").read_text().split()]
            except OSError:
                pass
    return out


def stat_cpu_s(stat_path: Path) -> tuple[str, float] | None:
    """(name, user + system CPU seconds) from a /proc stat file (a process's or a task's); None once it is gone."""
    try:
        text = stat_path.read_text()
    except OSError:
        return None
    name = text[text.index("(") + 1 : text.rindex(")")]
    fields = text[text.rindex(")") + 2 :].split()
    return name, (int(fields[11]) + int(fields[12])) / CLK_TCK


def tree_cpu_s(pid: int) -> float:
    """CPU seconds (user + system) used so far by process ``pid`` and its live descendants."""
    got = (stat_cpu_s(Path(f"/proc/{p}/stat")) for p in descendants(pid))
    return sum(g[1] for g in got if g is not None)


def box_times() -> tuple[int, int]:
    """(idle, total) jiffies of the box's CPUs since boot (/proc/stat's ``cpu`` line; idle includes iowait)."""
    values = [int(v) for v in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
    return values[3] + values[4], sum(values[:8])
