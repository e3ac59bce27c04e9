"""How many workers a box runs: ``--processes auto`` from the cores and the memory found, an explicit N checked
against the memory, and the box's ``--max-sessions`` split across the workers. Pure functions of the numbers they
are given (what this box has is read by :func:`box_resources`), so the rules are tested with any box."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from server.config import ConfigError

#: what one worker is taken to need, bytes: an idle ``vvcast serve`` (interpreter, aiortc, GL, the demo asset)
#: rounded up, with room for its first sessions' renderer and encoder (docs/server.md, "Several processes")
WORKER_BYTES = 512 * 1024 * 1024
#: cores one worker is given by ``auto``: its event loop (poses, RTP, SRTP, SCTP, stats) holds one, its sessions'
#: render and encoder threads (which release the interpreter lock) another
CORES_PER_WORKER = 2


@dataclass(frozen=True)
class BoxResources:
    """What a box offers its workers: CPU cores and memory available (bytes)."""

    cores: int
    available_bytes: int | None  # None: unknown (no /proc/meminfo): not checked


def _read_int(path: Path) -> int | None:
    try:
        text = path.read_text().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def box_resources(proc: Path = Path("/proc"), cgroup: Path = Path("/sys/fs/cgroup")) -> BoxResources:
    """This box's cores (those this process may run on) and available memory: the kernel's MemAvailable, or the
    container's cgroup limit less what it uses, whichever is less (a container sees the host's MemAvailable)."""
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    available = None
    try:
        for line in (proc / "meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                available = int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    limit, used = _read_int(cgroup / "memory.max"), _read_int(cgroup / "memory.current")
    if limit is not None and used is not None:
        available = limit - used if available is None else min(available, limit - used)
    return BoxResources(cores, available)


def resolve_processes(
    asked: int | None, box: BoxResources, max_sessions: int, label: str = "--processes", gpus: int = 0
) -> int:
    """The number of workers: ``asked`` (None: auto = cores // CORES_PER_WORKER, at least 1 and at least one per
    GPU found (``gpus``), no more than the memory holds at WORKER_BYTES each nor than ``max_sessions``). An
    explicit N the memory cannot hold is a ConfigError naming ``label``; auto on a box short of memory for even one
    extra worker is 1 (today's server)."""
    holds = None if box.available_bytes is None else box.available_bytes // WORKER_BYTES
    if asked is None:
        n = max(1, box.cores // CORES_PER_WORKER, gpus)
        if holds is not None:
            n = min(n, max(1, holds))
        return min(n, max_sessions)
    if asked > 1 and holds is not None and asked > holds:
        gib = box.available_bytes / 1024**3 if box.available_bytes is not None else 0.0
        raise ConfigError(
            f"{label} {asked}: this box has {gib:.1f} GiB of memory available, room for {holds} worker(s) of "
            f"{WORKER_BYTES // 1024**2} MiB; give fewer processes (or auto)"
        )
    return asked


def session_shares(max_sessions: int, workers: int) -> list[int]:
    """The box's ``max_sessions`` split across ``workers`` (each its ``--max-sessions``): as even as whole numbers
    go, the first ones one more."""
    base, extra = divmod(max_sessions, workers)
    return [base + (1 if i < extra else 0) for i in range(workers)]
