"""compose.fleet.yaml brought up for real (as root, like tests/docker/test_docker.py, through
../shared/recipes/docker-build-check.sh: a private dockerd, a Debian base image from the apt mirror, host
networking): three render nodes, the HAProxy front door and coturn; 6 replays through the front door land 2 per
node and a 7th is told "full". Ports are picked free on this machine. DBC_WORKDIR keeps the base image and the
build cache between runs."""

from __future__ import annotations

import asyncio
import os
import socket
import time
from pathlib import Path

import pytest
from build_check import ScriptRun, container, docker
from fleet_kit import get_json
from needs import require, require_root

from headset import ReplayConfig, ReplaySession
from headset.link import ReplayError
from predictor.traces.loader import load_trace
from predictor.traces.sampling import interpolate

pytestmark = [pytest.mark.docker, pytest.mark.fleet, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO.parent / "shared" / "recipes" / "docker-build-check.sh"
COMPOSE_WAIT_S = 300  # how long the script keeps the services up (3 nodes start: 2-3 min here; 6 replays of 15 s)
BUILD_TIMEOUT_S = 1200


def _free_port(host: str = "0.0.0.0", kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def _node_port() -> int:
    for _ in range(50):
        port = _free_port("127.0.0.1")
        try:
            for host in ("127.0.0.11", "127.0.0.12", "127.0.0.13"):
                with socket.socket() as s:
                    s.bind((host, port))
            return port
        except OSError:
            continue
    raise RuntimeError("no free node port")


@pytest.mark.timeout(BUILD_TIMEOUT_S + COMPOSE_WAIT_S + 300)
def test_compose_fleet_places_two_sessions_per_node(hololens_dir: Path, tmp_path: Path) -> None:
    require_root("the Docker fleet test starts its own dockerd and runs debootstrap")
    require(SCRIPT.is_file(), str(SCRIPT), "../shared beside the checkout provides it")
    trace = load_trace(hololens_dir / "1.csv")
    keep = "DBC_WORKDIR" in os.environ
    work = Path(os.environ.get("DBC_WORKDIR") or f"/var/tmp/vvcast-fleet-test.{os.getpid()}")
    sock = work / "docker.sock"
    front, node_port = _free_port("127.0.0.1"), _node_port()
    env = {
        **os.environ,
        "DBC_WORKDIR": str(work),
        "DBC_COMPOSE_WAIT": str(COMPOSE_WAIT_S),
        "VVCAST_FLEET_BIND": f"127.0.0.1:{front}",
        "VVCAST_FLEET_STATS_BIND": f"127.0.0.1:{_free_port('127.0.0.1')}",
        "VVCAST_NODE_PORT": str(node_port),
        "VVCAST_TURN_PORT": str(_free_port(kind=socket.SOCK_DGRAM)),
        "VVCAST_FPS": "15",
        "VVCAST_WIDTH": "320",
        "VVCAST_HEIGHT": "240",
    }
    for var in ("VVCAST_TOKEN", "VVCAST_TURN_PASSWORD", "VVCAST_ICE_SERVERS", "VVCAST_MAX_SESSIONS"):
        env.pop(var, None)
    args = ["bash", str(SCRIPT), *(["--keep"] if keep else []), "-f", "docker/Dockerfile", "-t", "vvcast:ci"]
    args += ["-c", "compose.fleet.yaml", str(REPO), "--", "sh", "-c", "vvcast assets check"]
    run = ScriptRun(args, env, tmp_path / "docker-build-check.log")
    nodes = [f"http://127.0.0.{11 + i}:{node_port}" for i in range(3)]
    try:
        run.wait_for(r"docker-compose up -d \(watching", BUILD_TIMEOUT_S)
        render1 = container(sock, "render1")
        for service in ("render2", "render3", "front", "turn"):
            container(sock, service)
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            try:
                if all(get_json(n + "/readyz")[0] == 200 for n in nodes):
                    break
            except OSError:
                pass
            time.sleep(1)
        else:
            pytest.fail("the render nodes did not become ready:\n" + docker(sock, "logs", render1).stderr[-3000:])
        time.sleep(2)  # the front door's checks (every 500 ms) mark them up
        token = docker(sock, "exec", render1, "cat", "/data/token").stdout.strip()
        assert len(token) >= 24

        def replay(duration_s: float) -> ReplaySession:
            config = ReplayConfig(  # no sound: placement is tested, and six headsets' sound in one process costs frames
                url=f"http://127.0.0.1:{front}", token=token, duration_s=duration_s, width=320, height=240, audio=False
            )
            return ReplaySession(trace, config, lambda t: interpolate(trace, t))

        async def main():
            replays = [asyncio.ensure_future(replay(15.0).run()) for _ in range(6)]
            placement: list[int | None] = []
            for _ in range(120):
                try:
                    placement = [(await asyncio.to_thread(get_json, n + "/healthz"))[1].get("sessions") for n in nodes]
                except OSError:
                    placement = []
                if sum(p or 0 for p in placement) == 6:
                    break
                await asyncio.sleep(0.5)
            refused = None
            try:
                await replay(3.0).run()
            except ReplayError as exc:
                refused = str(exc)
            return placement, refused, await asyncio.gather(*replays)

        placement, refused, results = asyncio.run(asyncio.wait_for(main(), 120))
        print(f"compose fleet: placement {placement}; 7th: {refused}")
        assert placement == [2, 2, 2], placement
        assert refused is not None and "HTTP 503" in refused, refused
        for r in results:
            assert r.summary["frames_received_total"] > 50, r.summary
    finally:
        rc = run.finish(COMPOSE_WAIT_S + 300)
    assert rc == 0, run.text()[-4000:]
