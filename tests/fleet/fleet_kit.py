"""A render fleet on this machine without Docker: Debian's HAProxy with docker/haproxy/haproxy.cfg in front of three
`vvcast serve` processes, each on its own loopback address (127.0.0.11-13, same port) with --max-sessions 2.

The test drives it with in-process `vvcast replay --reconnect` sessions (headset.ReplaySession) through the
front door and stops nodes with SIGTERM (drain) or SIGKILL. Which node holds how many sessions comes from each
node's own /healthz."""

from __future__ import annotations

import asyncio
import contextlib
import http.client
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
HAPROXY_CFG = REPO / "docker" / "haproxy" / "haproxy.cfg"
NODE_HOSTS = ("127.0.0.11", "127.0.0.12", "127.0.0.13")
CAPACITY = 2
FPS = 15
WIDTH, HEIGHT = 320, 240
DRAIN_S = 5.0


def haproxy_binary() -> str | None:
    return shutil.which("haproxy") or next((p for p in ("/usr/sbin/haproxy",) if os.path.exists(p)), None)


def _port_free_everywhere(port: int, hosts: tuple[str, ...]) -> bool:
    for host in hosts:
        with socket.socket() as s:
            try:
                s.bind((host, port))
            except OSError:
                return False
    return True


def free_port(hosts: tuple[str, ...] = ("127.0.0.1",)) -> int:
    """A TCP port free on every one of ``hosts``."""
    for _ in range(50):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if _port_free_everywhere(port, hosts):
            return port
    raise RuntimeError("no free port")


def get_json(url: str, timeout_s: float = 2.0) -> tuple[int, dict]:
    try:
        with urllib.request.urlopen(url, timeout=timeout_s) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as exc:
        body = exc.read()
        try:
            return exc.code, json.loads(body)
        except ValueError:
            return exc.code, {"body": body.decode(errors="replace")}


@dataclass
class Node:
    name: str
    host: str
    port: int
    log: Path
    proc: subprocess.Popen | None = None
    starts: int = 0

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def start(self) -> None:
        cmd = [
            sys.executable,
            "-m",
            "server.cli",
            "serve",
            "--host",
            self.host,
            "--port",
            str(self.port),
            "--max-sessions",
            str(CAPACITY),
            "--fps",
            str(FPS),
            "--width",
            str(WIDTH),
            "--height",
            str(HEIGHT),
            "--drain-s",
            str(DRAIN_S),
            "--bitrate-kbps",
            "600",
        ]
        self.starts += 1
        with self.log.open("ab") as out:
            out.write(f"\n===== start {self.starts} =====\n".encode())
        self.proc = subprocess.Popen(
            cmd,
            cwd=REPO,
            stdout=self.log.open("ab"),
            stderr=subprocess.STDOUT,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )

    def sessions(self) -> int | None:
        try:
            status, body = get_json(self.url + "/healthz", 1.0)
        except (OSError, ValueError):
            return None
        return body.get("sessions") if status == 200 else None

    def ready(self) -> bool:
        try:
            status, _ = get_json(self.url + "/readyz", 1.0)
        except (OSError, ValueError):
            return False
        return status == 200

    def signal(self, sig: int) -> None:
        assert self.proc is not None
        self.proc.send_signal(sig)

    def wait_exit(self, timeout_s: float) -> int:
        assert self.proc is not None
        return self.proc.wait(timeout_s)

    def stop(self) -> None:
        if self.proc is None or self.proc.poll() is not None:
            return
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(DRAIN_S + 10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(10)


@dataclass
class Fleet:
    workdir: Path
    nodes: list[Node] = field(default_factory=list)
    haproxy: subprocess.Popen | None = None
    front_port: int = 0
    stats_port: int = 0

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.front_port}"

    def start(self, up_within_s: float = 120.0) -> None:
        port = free_port(NODE_HOSTS)
        self.front_port = free_port()
        self.stats_port = free_port()
        self.nodes = [
            Node(f"node{i + 1}", h, port, self.workdir / f"node{i + 1}.log") for i, h in enumerate(NODE_HOSTS)
        ]
        for node in self.nodes:
            node.start()
        env = {
            **os.environ,
            "VVCAST_FLEET_BIND": f"127.0.0.1:{self.front_port}",
            "VVCAST_FLEET_STATS_BIND": f"127.0.0.1:{self.stats_port}",
            "VVCAST_NODE_CAPACITY": str(CAPACITY),
            **{f"VVCAST_NODE{i + 1}": f"{n.host}:{n.port}" for i, n in enumerate(self.nodes)},
        }
        binary = haproxy_binary()
        assert binary
        self.haproxy = subprocess.Popen(
            [binary, "-db", "-f", str(HAPROXY_CFG)],
            stdout=(self.workdir / "haproxy.log").open("ab"),
            stderr=subprocess.STDOUT,
            env=env,
        )
        self.wait_all_ready(up_within_s)

    def wait_all_ready(self, within_s: float) -> None:
        deadline = time.monotonic() + within_s
        while time.monotonic() < deadline:
            if all(n.ready() for n in self.nodes) and all(s == "UP" for s in self.server_status().values()):
                return
            for n in self.nodes:
                if n.proc is not None and n.proc.poll() is not None:
                    raise AssertionError(f"{n.name} exited ({n.proc.returncode}):\n{n.log.read_text()[-3000:]}")
            time.sleep(0.2)
        raise AssertionError(f"the fleet was not ready within {within_s} s: {self.server_status()}")

    def wait_node_ready(self, node: Node, within_s: float) -> None:
        """Until the node answers /readyz 200 and the front door has marked it UP."""
        deadline = time.monotonic() + within_s
        while time.monotonic() < deadline:
            if node.ready() and self.server_status().get(node.name) == "UP":
                return
            time.sleep(0.1)
        raise AssertionError(f"{node.name} not ready within {within_s} s:\n{node.log.read_text()[-3000:]}")

    def stats_rows(self) -> list[dict[str, str]]:
        """HAProxy's stats CSV, one dict per proxy/server row."""
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{self.stats_port}/;csv", timeout=2) as r:
                text = r.read().decode()
        except OSError:
            return []
        lines = text.lstrip("# ").splitlines()
        header = lines[0].split(",")
        return [dict(zip(header, line.split(","), strict=False)) for line in lines[1:] if line]

    def server_status(self, backend: str = "render_sessions") -> dict[str, str]:
        return {
            r["svname"]: r["status"]
            for r in self.stats_rows()
            if r["pxname"] == backend and r["svname"].startswith("node")
        }

    def upgrade_answer(self) -> tuple[int, str, dict]:
        """Status, reason phrase and JSON body of the front door's answer to a /ws upgrade request (as a headset
        sends it; the WebSocket client libraries show only the status)."""
        conn = http.client.HTTPConnection("127.0.0.1", self.front_port, timeout=5)
        try:
            headers = {
                "Upgrade": "websocket",
                "Connection": "Upgrade",
                "Sec-WebSocket-Key": "dGhlIHNhbXBsZSBub25jZQ==",
                "Sec-WebSocket-Version": "13",
            }
            conn.request("GET", "/ws", headers=headers)
            r = conn.getresponse()
            body = r.read()
            try:
                parsed = json.loads(body)
            except ValueError:
                parsed = {"body": body.decode(errors="replace")}
            return r.status, r.reason, parsed
        finally:
            conn.close()

    def placement(self) -> dict[str, int | None]:
        return {n.name: n.sessions() for n in self.nodes}

    async def wait_placement(self, total: int, within_s: float) -> dict[str, int | None]:
        deadline = time.monotonic() + within_s
        seen: dict[str, int | None] = {}
        while time.monotonic() < deadline:
            seen = await asyncio.to_thread(self.placement)
            if sum(v or 0 for v in seen.values()) == total:
                return seen
            await asyncio.sleep(0.2)
        raise AssertionError(f"{total} sessions not open within {within_s} s: {seen}")

    def stop(self) -> None:
        for node in self.nodes:
            with contextlib.suppress(Exception):
                node.stop()
        if self.haproxy is not None and self.haproxy.poll() is None:
            self.haproxy.terminate()
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.haproxy.wait(10)
            if self.haproxy.poll() is None:
                self.haproxy.kill()


def gaps_ms(shown_ms: list[float]) -> list[tuple[float, float]]:
    """(start, length) of every gap between consecutive shown frames."""
    times = sorted(shown_ms)
    return [(a, b - a) for a, b in zip(times, times[1:], strict=False)]


def gap_after(shown_ms: list[float], event_ms: float, window_ms: float = 8000.0) -> float:
    """The longest gap in shown frames that starts from 1 s before ``event_ms`` to ``window_ms`` after it."""
    spans = [length for start, length in gaps_ms(shown_ms) if event_ms - 1000.0 <= start <= event_ms + window_ms]
    return max(spans, default=0.0)
