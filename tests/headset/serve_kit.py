"""`vvcast serve` as its own process for the headset's tests: on a free 127.0.0.1 port, waited for until
/healthz answers, stopped with SIGINT (killed after 15 s)."""

from __future__ import annotations

import contextlib
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

VVCAST = str(Path(sys.executable).with_name("vvcast"))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def serve_subprocess(*options: str) -> Iterator[str]:
    """`vvcast serve --port P --log-level warning OPTIONS...`; yields its URL once it is healthy."""
    port = free_port()
    cmd = [VVCAST, "serve", "--port", str(port), *options, "--log-level", "warning"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                with urllib.request.urlopen(url + "/healthz", timeout=1) as resp:
                    if resp.status == 200:
                        break
            except OSError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"vvcast serve did not come up: {proc.communicate()[0][-2000:]}")
            time.sleep(0.2)
        yield url
    finally:
        stop(proc)


def stop(proc: subprocess.Popen) -> None:
    """End a `vvcast serve` as Ctrl-C does (SIGINT), killed after 15 s."""
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
