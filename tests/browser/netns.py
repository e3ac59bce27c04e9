"""A loopback-only network namespace for the browser tests (issue 16): Chromium, `vvcast serve` and any replay run
inside it, so nothing a test does reaches the machine's network (no mDNS announcements, no candidates on real
interfaces), and WebRTC must work on 127.0.0.1 alone, with mDNS hiding of host candidates off (harness.py).

The namespace's name travels to the harness in ``VVCAST_TEST_NETNS`` (set by the session fixture in conftest.py):
commands are wrapped with ``ip netns exec``; the test process itself reaches the namespace's 127.0.0.1 from a
short-lived thread that joined it with setns(2), which changes that thread's namespace only.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TypeVar

ENV = "VVCAST_TEST_NETNS"
CLONE_NEWNET = 0x40000000
T = TypeVar("T")


def current() -> str | None:
    """The namespace the browser tests run in (None: the machine's own network)."""
    return os.environ.get(ENV) or None


def wrap(cmd: list[str]) -> list[str]:
    """``cmd`` run inside the tests' namespace (unchanged when there is none)."""
    ns = current()
    return ["ip", "netns", "exec", ns, *cmd] if ns else cmd


def call(fn: Callable[[], T]) -> T:
    """``fn()`` on a thread that has joined the tests' namespace (so its sockets reach the namespace's 127.0.0.1)."""
    ns = current()
    if ns is None:
        return fn()
    out: dict[str, object] = {}

    def run() -> None:
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            fd = os.open(f"/run/netns/{ns}", os.O_RDONLY)
            try:
                if libc.setns(fd, CLONE_NEWNET) != 0:
                    raise OSError(ctypes.get_errno(), f"setns into network namespace {ns}")
            finally:
                os.close(fd)
            out["value"] = fn()
        except BaseException as exc:  # handed to the caller's thread
            out["error"] = exc

    thread = threading.Thread(target=run, name=f"netns-{ns}")
    thread.start()
    thread.join()
    if "error" in out:
        raise out["error"]  # type: ignore[misc]
    return out["value"]  # type: ignore[return-value]


def chromium_wrapper(chromium: str, directory: Path) -> str:
    """An executable that starts ``chromium`` inside the tests' namespace (Playwright talks to it over pipes, which
    cross namespaces); ``chromium`` itself when there is none."""
    ns = current()
    if ns is None:
        return chromium
    path = directory / "chromium-in-netns"
    path.write_text(f'#!/bin/sh\nexec ip netns exec {ns} {chromium} "$@"\n')
    path.chmod(0o755)
    return str(path)


def unavailable() -> str | None:
    """Why a namespace cannot be made here, or None."""
    if os.geteuid() != 0:
        return "not root (ip netns needs CAP_SYS_ADMIN)"
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2)"
    return None


@contextmanager
def loopback_namespace(name: str) -> Iterator[str]:
    """A new network namespace with only ``lo``, up; deleted afterwards."""
    subprocess.run(["ip", "netns", "delete", name], capture_output=True)  # a leftover from a killed run
    subprocess.run(["ip", "netns", "add", name], check=True, capture_output=True)
    try:
        subprocess.run(["ip", "-n", name, "link", "set", "lo", "up"], check=True, capture_output=True)
        yield name
    finally:
        subprocess.run(["ip", "netns", "delete", name], capture_output=True)
