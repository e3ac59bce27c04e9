"""The front's workers: each a ``vvcast serve --processes 1`` child (its own interpreter, GL context and encoders)
on 127.0.0.1 with a port of its own choosing, read from its 'listening' line. Its output is passed on to the
front's, each line prefixed with its name. One that exits while the box serves is started again (a short backoff
when it keeps failing); one that fails to start is named in the log and in /readyz with its last output line.
SIGTERM to the workers drains them (each closes its sessions with 1012 and waits ``--drain-s``)."""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import logging
import os
import re
import signal
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

LOG = logging.getLogger("vvcast.box")
LISTENING = re.compile(r"vvcast serve: listening on (http://\S+?)/ ")
#: how long a worker may take from its start to its 'listening' line (it loads the asset and opens GL first), s
START_WITHIN_S = 120.0
#: waits before starting a worker again after it exited, s: the first at once-ish, then longer while it keeps failing
RESTART_WAITS_S = (0.2, 1.0, 2.0, 5.0, 10.0)
#: a worker that served this long before it exited starts again after the first wait, s
STEADY_S = 30.0
SIGTERM_NUMBER = int(signal.SIGTERM)


@dataclass
class Worker:
    """One worker and what the front knows of it. ``state``: starting, up, failed (did not start; retried),
    exited (died; being started again), stopping, stopped."""

    index: int
    max_sessions: int
    state: str = "starting"
    url: str | None = None
    pid: int | None = None
    relayed: int = 0  # the front's WebSocket relays open to it now
    reported_sessions: int = 0  # its own count, from its /readyz
    draining: bool = False
    cpu_share: float = 0.0
    restarts: int = 0
    error: str | None = None
    hardware: Any = None  # its /readyz hardware (the GPU, backend and encoder it picked)
    rtc_degraded: tuple[str, ...] = ()
    started_at: float = 0.0
    process: asyncio.subprocess.Process | None = field(default=None, repr=False)
    _cpu: tuple[float, float] | None = field(default=None, repr=False)  # (wall s, cpu s) of the last poll

    @property
    def name(self) -> str:
        return f"worker {self.index}"

    @property
    def up(self) -> bool:
        return self.state == "up" and self.url is not None

    @property
    def coming_back(self) -> bool:
        """Died while it served and is being started again (a worker that failed to start may keep failing)."""
        return self.state in ("exited", "starting") and (self.error or "").startswith("exited")

    @property
    def sessions(self) -> int:
        """Open sessions for placement: the relays open now or its own count, whichever is more."""
        return max(self.relayed, self.reported_sessions)

    def observe(self, body: Mapping[str, Any]) -> None:
        """Take in the worker's /readyz answer: its sessions, draining, and its CPU share since the last one."""
        self.reported_sessions = int(body.get("sessions", 0))
        self.draining = bool(body.get("draining", False))
        self.hardware = body.get("hardware")
        self.rtc_degraded = tuple(body.get("rtc_degraded") or ())
        cpu_s, now = body.get("cpu_s"), time.monotonic()
        if isinstance(cpu_s, int | float):
            if self._cpu is not None and now > self._cpu[0]:
                self.cpu_share = max(0.0, (cpu_s - self._cpu[1]) / (now - self._cpu[0]))
            self._cpu = (now, float(cpu_s))

    def as_json(self) -> dict[str, Any]:
        return {
            "worker": self.index,
            "state": self.state,
            "pid": self.pid,
            "url": self.url,
            "sessions": self.sessions,
            "max_sessions": self.max_sessions,
            "cpu_share": round(self.cpu_share, 3),
            "draining": self.draining,
            "restarts": self.restarts,
            "error": self.error,
        }


def worker_argv(cli: Mapping[str, Any], overrides: Mapping[str, str]) -> list[str]:
    """``vvcast serve``'s arguments for a worker: the front's own command-line options (texts, lists of texts for a
    repeated option, bools for flags, by field) with ``overrides`` (field -> text) in their place. The environment
    is inherited, so what came from ``VVCAST_*`` variables (the TURN secret among them) holds there too."""
    from server.config import specs

    out: list[str] = []
    for name, value in {**cli, **overrides}.items():
        flag = specs()[name].flag
        if flag is None or value is None:
            continue
        if isinstance(value, bool):
            out.append(flag if value else "--no-" + flag.removeprefix("--"))
        elif isinstance(value, list | tuple):
            for item in value:
                out += [flag, str(item)]
        else:
            out += [flag, str(value)]
    return out


def _libc() -> Any:
    with contextlib.suppress(OSError, AttributeError):
        return ctypes.CDLL(None, use_errno=True) if sys.platform == "linux" else None
    return None


#: found before any fork: the child runs only the one call, taking no lock another thread of the front could hold
_LIBC = _libc()
PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """In the worker, before it runs: SIGTERM (so it drains) when the front ends, even killed with SIGKILL, so no
    worker outlives its front (Linux's PR_SET_PDEATHSIG; elsewhere nothing)."""
    if _LIBC is not None:
        _LIBC.prctl(PR_SET_PDEATHSIG, SIGTERM_NUMBER)


class Pool:
    """Start, watch, restart and stop the workers. ``argv(index)`` is each worker's ``vvcast serve`` arguments,
    ``env(index)`` (optional) the variables it gets besides the front's own."""

    def __init__(self, shares: Sequence[int], argv: Any, on_change: Any = None, env: Any = None) -> None:
        self.workers = [Worker(i, n) for i, n in enumerate(shares)]
        self._argv = argv
        self._env = env  # env(index): the variables that worker gets on top of the front's (server/web/box/gpus.py)
        self._stopping = False
        self._tasks: list[asyncio.Task[None]] = []
        self._first: dict[int, asyncio.Future[bool]] = {}
        self.on_change = on_change

    async def start(self) -> None:
        """Start every worker; return once each has come up or failed its first start."""
        loop = asyncio.get_running_loop()
        self._first = {w.index: loop.create_future() for w in self.workers}
        self._tasks = [asyncio.create_task(self._keep(w), name=w.name) for w in self.workers]
        await asyncio.gather(*self._first.values())

    async def _keep(self, w: Worker) -> None:
        failures = 0
        while not self._stopping:
            ok, served_s = await self._run_once(w)
            first = self._first.get(w.index)
            if first is not None and not first.done():
                first.set_result(ok)
            if self._stopping:
                break
            failures = 0 if served_s >= STEADY_S else failures + 1
            wait = RESTART_WAITS_S[min(max(failures - 1, 0), len(RESTART_WAITS_S) - 1)]
            w.restarts += 1
            LOG.warning("%s: %s; starting it again in %.1f s", w.name, w.error, wait)
            await asyncio.sleep(wait)

    async def _run_once(self, w: Worker) -> tuple[bool, float]:
        """Run the worker until it exits; (whether it came up, how long it served, s)."""
        w.state, w.url, w.reported_sessions, w.draining, w._cpu, w.cpu_share = "starting", None, 0, False, None, 0.0
        proc = await asyncio.create_subprocess_exec(
            sys.executable,
            "-m",
            "server.cli",
            "serve",
            *self._argv(w.index),
            stdin=asyncio.subprocess.DEVNULL,
            stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.STDOUT,
            env={**os.environ, **(self._env(w.index) if self._env else {}), "PYTHONUNBUFFERED": "1"},
            start_new_session=True,  # Ctrl-C at the terminal reaches the front only: it stops the workers itself
            preexec_fn=_die_with_parent,
        )
        w.process, w.pid, w.started_at = proc, proc.pid, time.monotonic()
        up_at: float | None = None
        last = ""
        assert proc.stdout is not None
        while True:
            try:
                raw = await asyncio.wait_for(proc.stdout.readline(), START_WITHIN_S if up_at is None else None)
            except TimeoutError:
                last = f"no 'listening' line within {START_WITHIN_S:.0f} s"
                with contextlib.suppress(ProcessLookupError):
                    proc.kill()
                break
            if not raw:
                break
            line = raw.decode(errors="replace").rstrip()
            if line.strip():
                last = line
            match = LISTENING.search(line)
            # its 'listening' line is not passed on as it is: the box's own is the front's (what scripts look for)
            print(f"{w.name}: " + (f"up at {match.group(1)}" if match else line), flush=True)
            if up_at is None and match:
                w.url, w.state, up_at, w.error = match.group(1), "up", time.monotonic(), None
                LOG.info("%s (pid %d) is up at %s", w.name, proc.pid, w.url)
                first = self._first.get(w.index)
                if first is not None and not first.done():
                    first.set_result(True)
                self._changed()
        code = await proc.wait()
        w.process, w.url, w.reported_sessions, w.cpu_share = None, None, 0, 0.0
        if self._stopping:
            w.state = "stopped"
            return up_at is not None, 0.0
        how = f"killed by {signal.Signals(-code).name}" if code < 0 else f"exit code {code}"
        if up_at is None:
            w.state, w.error = "failed", f"did not start ({how}): {last[-300:]}"
        else:
            w.state, w.error = "exited", f"exited ({how}) after serving {time.monotonic() - up_at:.1f} s"
        self._changed()
        return up_at is not None, 0.0 if up_at is None else time.monotonic() - up_at

    def _changed(self) -> None:
        if self.on_change is not None:
            self.on_change()

    def signal_all(self, sig: int) -> None:
        for w in self.workers:
            if w.process is not None and w.process.returncode is None:
                with contextlib.suppress(ProcessLookupError):
                    w.process.send_signal(sig)

    async def stop(self, within_s: float) -> None:
        """SIGTERM to every worker (each drains), wait up to ``within_s`` for them to exit, then kill the rest."""
        self._stopping = True
        for w in self.workers:
            if w.state in ("up", "starting"):
                w.state = "stopping"
        self.signal_all(signal.SIGTERM)
        procs = [w.process for w in self.workers if w.process is not None]
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(asyncio.gather(*(p.wait() for p in procs)), within_s)
        self.signal_all(signal.SIGKILL)
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        for p in procs:
            with contextlib.suppress(ProcessLookupError):
                await p.wait()
