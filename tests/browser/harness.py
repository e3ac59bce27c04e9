"""Real parts for the browser tests: `vvcast serve` (a subprocess on 127.0.0.1) and Debian's Chromium.

Chromium flags follow ../shared/recipes/README.md (loopback ICE needs --allow-loopback-in-peer-connection; the
server offers 127.0.0.1 candidates itself when bound to loopback, server/stream/ice.py). Both run inside the
tests' loopback-only network namespace when there is one (netns.py).
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from . import netns

REPO_ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--allow-loopback-in-peer-connection",
    "--autoplay-policy=no-user-gesture-required",
    # host candidates as plain addresses: with mDNS hiding Chromium would announce random .local names on the
    # machine's network (and they never resolve in a loopback-only namespace). The only --disable-features flag:
    # Chromium honours only the last one.
    "--disable-features=WebRtcHideLocalIpsWithMdns",
]
LISTENING = re.compile(r"listening on (https?)://127\.0\.0\.1:(\d+)/")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Server:
    """A running `vvcast serve`."""

    proc: subprocess.Popen
    port: int
    log_path: Path

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def get(self, path: str, timeout_s: float = 10.0) -> str:
        """GET ``path`` from the server (inside the tests' namespace, where it listens): the body as text."""
        import urllib.request

        def fetch() -> str:
            with urllib.request.urlopen(self.url + path, timeout=timeout_s) as r:
                return r.read().decode()

        return netns.call(fetch)

    def stop(self, timeout_s: float = 15.0) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)


def start_server(
    log_dir: Path, port: int | None = None, extra: list[str] | None = None, start_timeout_s: float = 60.0
) -> Server:
    """Start `vvcast serve` on 127.0.0.1 (a free port unless given) and wait until it listens."""
    port = port or free_port()
    log_path = log_dir / f"serve-{port}-{time.monotonic_ns()}.log"
    cmd = [
        sys.executable,
        "-m",
        "server.cli",
        "serve",
        "--host",
        "127.0.0.1",
        "--port",
        str(port),
        "--log-level",
        "warning",
        *(extra or []),
    ]
    log = log_path.open("w")
    proc = subprocess.Popen(
        netns.wrap(cmd),
        cwd=REPO_ROOT,
        stdout=log,
        stderr=subprocess.STDOUT,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    server = Server(proc, port, log_path)
    deadline = time.monotonic() + start_timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"vvcast serve exited with {proc.returncode}:\n{server.log()}")
        if LISTENING.search(server.log()):
            return server
        time.sleep(0.2)
    server.stop()
    raise RuntimeError(f"vvcast serve did not listen within {start_timeout_s} s:\n{server.log()}")


@contextmanager
def running_server(log_dir: Path, **kw) -> Iterator[Server]:
    server = start_server(log_dir, **kw)
    try:
        yield server
    finally:
        server.stop()


@contextmanager
def chromium(playwright, profile_dir: Path, downloads: bool = False):
    """A persistent Chromium context (Debian's binary; never `playwright install`)."""
    ctx = playwright.chromium.launch_persistent_context(
        str(profile_dir),
        executable_path=netns.chromium_wrapper(CHROMIUM, profile_dir.parent),
        headless=True,
        args=CHROMIUM_FLAGS,
        viewport={"width": 1280, "height": 720},
        accept_downloads=downloads,
    )
    try:
        yield ctx
    finally:
        ctx.close()


class PageLog:
    """Console messages and page errors, for failure messages."""

    def __init__(self, page) -> None:
        self.lines: list[str] = []
        page.on("console", lambda m: self.lines.append(f"console.{m.type}: {m.text}"))
        page.on("pageerror", lambda e: self.lines.append(f"pageerror: {e}"))

    def __str__(self) -> str:
        return "\n".join(self.lines[-40:])


def stats(page) -> dict:
    return page.evaluate("() => JSON.parse(JSON.stringify(window.vvcast.stats))")


def wait_stats(page, predicate_js: str, timeout_s: float, log: PageLog, what: str) -> dict:
    """Wait until `predicate_js` (an expression over `s` = window.vvcast.stats) holds; fail with the stats."""
    try:
        page.wait_for_function(
            f"() => {{ const s = window.vvcast && window.vvcast.stats; return s && ({predicate_js}); }}",
            timeout=timeout_s * 1000,
            polling=200,
        )
    except Exception as exc:  # playwright TimeoutError
        raise AssertionError(
            f"{what}: not within {timeout_s} s ({exc.__class__.__name__}); "
            f"stats={stats(page) if not page.is_closed() else None}\n{log}"
        ) from None
    return stats(page)
