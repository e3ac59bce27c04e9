"""A real coturn on 127.0.0.1 (and ::1) for the tests, started by the TURN image's own entrypoint
(docker/turn/entrypoint.sh), so configured by the same generator (docker/turn/turnserver_conf.py) as in the
container. The render server's own address is 127.0.0.2: the one peer that relays may reach.

coturn is a test dependency (scripts/install.sh installs Debian's): missing, the tests fail as root (CI, which
installs it) and skip with the reason otherwise (tests/needs.py)."""

from __future__ import annotations

import contextlib
import os
import random
import shutil
import socket
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from needs import require
from turn_client import TurnClient

REPO = Path(__file__).resolve().parents[2]
ENTRYPOINT = REPO / "docker" / "turn" / "entrypoint.sh"
RENDER_SERVER_IP = "127.0.0.2"  # the allowed peer
USER_QUOTA = 3


@dataclass
class Coturn:
    port: int
    secret: bytes
    pid: int
    config_file: Path
    log_file: Path
    relay_ports: range
    ipv6: bool

    @property
    def address(self) -> tuple[str, int]:
        return ("127.0.0.1", self.port)

    def log(self) -> str:
        return self.log_file.read_text(errors="replace")


def _free_port() -> int:
    """A port free for both UDP and TCP on 127.0.0.1 (coturn listens on both)."""
    for _ in range(50):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
            udp.bind(("127.0.0.1", 0))
            port = udp.getsockname()[1]
            with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as tcp:
                try:
                    tcp.bind(("127.0.0.1", port))
                except OSError:
                    continue
            return port
    raise RuntimeError("no free port")


def _ipv6_loopback() -> bool:
    try:
        with socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as s:
            s.bind(("::1", 0))
        return True
    except OSError:
        return False


def require_coturn() -> str:
    found = shutil.which("turnserver")
    require(found, "coturn's turnserver", "scripts/install.sh installs Debian's coturn, as root")
    return str(found)


@contextlib.contextmanager
def running_coturn(work: Path) -> Iterator[Coturn]:
    require_coturn()
    (work / "turn-secret").mkdir(mode=0o700)
    port = _free_port()
    low = random.Random(port).randrange(40000, 48000, 100)
    ipv6 = _ipv6_loopback()
    listen = "127.0.0.1,::1" if ipv6 else "127.0.0.1"
    env = {
        **{k: v for k, v in os.environ.items() if not k.startswith("VVCAST_")},
        "VVCAST_TURN_SECRET_FILE": str(work / "turn-secret" / "secret"),
        "VVCAST_TURN_CONFIG_FILE": str(work / "turnserver.conf"),
        "VVCAST_TURN_PIDFILE": str(work / "turnserver.pid"),
        "VVCAST_TURN_USERDB": str(work / "turndb"),
        "VVCAST_TURN_PORT": str(port),
        "VVCAST_TURN_MIN_PORT": str(low),
        "VVCAST_TURN_MAX_PORT": str(low + 99),
        "VVCAST_TURN_LISTEN_IPS": listen,
        "VVCAST_TURN_RELAY_IPS": listen,
        "VVCAST_TURN_ALLOWED_PEER_IPS": RENDER_SERVER_IP,
        "VVCAST_TURN_USER_QUOTA": str(USER_QUOTA),
        "VVCAST_TURN_TOTAL_QUOTA": "50",
    }
    log_file = work / "turnserver.log"
    with log_file.open("w") as log:
        proc = subprocess.Popen(["sh", str(ENTRYPOINT)], env=env, stdout=log, stderr=subprocess.STDOUT)
    server = Coturn(
        port=port,
        secret=b"",
        pid=proc.pid,
        config_file=work / "turnserver.conf",
        log_file=log_file,
        relay_ports=range(low, low + 100),
        ipv6=ipv6,
    )
    try:
        deadline = time.monotonic() + 15
        while True:  # ready when it answers a Binding request
            if proc.poll() is not None:
                pytest.fail(f"coturn exited ({proc.returncode}):\n{server.log()[-3000:]}")
            try:
                with TurnClient(server.address, "", "", timeout_s=0.3) as probe:
                    probe.binding()
                break
            except (TimeoutError, OSError):
                if time.monotonic() > deadline:
                    pytest.fail(f"coturn did not answer within 15 s:\n{server.log()[-3000:]}")
        server.secret = (work / "turn-secret" / "secret").read_text().strip().encode()
        yield server
    finally:
        proc.terminate()  # the entrypoint exec'd turnserver: this is coturn itself
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)
