"""`docker compose up` proven for real: build the image without a registry, bring compose.yaml up with
Debian's docker-compose 1.29, wait for /healthz over the self-signed TLS, replay a recorded HoloLens trace
against the containerised server with `vvcast replay` and check that rendered frames arrived; validate the
compose files.

The build and compose run go through ../shared/recipes/docker-build-check.sh (a private dockerd, a Debian base
image bootstrapped from the apt mirror, host networking). While the script keeps the services up
(DBC_COMPOSE_WAIT seconds), this test talks to them through the script's docker socket. The trace is read in
place from ../shared/traces/hololens by the replay client on the host: it never goes into an image or a mount.

Set DBC_WORKDIR to keep the script's work dir (base image and build cache) between runs.
"""

from __future__ import annotations

import json
import os
import re
import socket
import ssl
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest
from build_check import ScriptRun, container, docker
from needs import docker_compose, require, require_root
from ruamel.yaml import YAML
from timed_bounds import record_bound

pytestmark = [pytest.mark.docker, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO.parent / "shared" / "recipes" / "docker-build-check.sh"
# `python -m server.cli` from the repository: this checkout's client (an installed `vvcast` script may be
# another checkout's)
REPLAY = [sys.executable, "-m", "server.cli", "replay"]
COMPOSE_WAIT_S = 120  # how long the script keeps the services up for us (used: 27 s of it on 2026-12-18)
BUILD_TIMEOUT_S = 900  # from start until the services are up (fresh machine: apt, debootstrap, two builds)
SMOKE = "python3 -m server.stream.hwaccel && vvcast assets check"


def _require_root() -> None:
    require_root("the Docker test starts its own dockerd and runs debootstrap")


def _require_script() -> None:
    require(SCRIPT.is_file(), str(SCRIPT), "../shared beside the checkout provides it")


def _free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("0.0.0.0", 0))
        return s.getsockname()[1]


def _docker_compose() -> str:
    return docker_compose()


# ------------------------------------------------------------------------------------- compose validation
@pytest.mark.parametrize("files", [["compose.yaml"], ["compose.yaml", "compose.gpu.yaml"]])
def test_compose_files_validate_with_docker_compose_1_29(files: list[str]) -> None:
    compose = _docker_compose()
    args = [a for f in files for a in ("-f", str(REPO / f))]
    out = subprocess.run([compose, *args, "config"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    for key in ("name:", "develop:", "gpus:"):  # v2-only keys that 1.29 rejects
        assert not re.search(rf"(?m)^\s*{key}", "".join((REPO / f).read_text() for f in files)), key
    resolved = out.stdout
    assert "network_mode: host" in resolved and "vvcast-data:/data" in resolved
    services = YAML(typ="safe").load(resolved)["services"]
    for name, service in services.items():  # the hardening (docs/security.md)
        assert service["cap_drop"] == ["ALL"] and "cap_add" not in service, name
        assert service["security_opt"] == ["no-new-privileges:true"] and service["read_only"] is True, name
        assert [t.split(":")[0] for t in service["tmpfs"]] == ["/tmp"], name
        assert isinstance(service["pids_limit"], int) and service["mem_limit"], name
        assert "privileged" not in service and "devices" not in service, name
    # the relay sees its own volume, holding only the TURN secret: not the token, the TLS key or anything else
    assert services["turn"]["volumes"] == ["vvcast-turn-secret:/turn-secret:rw"]
    assert sorted(services["vvcast"]["volumes"]) == ["vvcast-data:/data:rw", "vvcast-turn-secret:/turn-secret:rw"]
    assert "VVCAST_TURN_PASSWORD" not in resolved and "VVCAST_TURN_USER:" not in resolved  # static users are gone
    if "compose.gpu.yaml" in files:
        environment = services["vvcast"]["environment"]
        assert "driver: nvidia" in resolved
        assert environment["NVIDIA_DRIVER_CAPABILITIES"] == "graphics,video,compute,utility"  # not `all`


def test_compose_files_validate_against_the_compose_spec() -> None:
    checker = Path(sys.executable).with_name("check-jsonschema")
    out = subprocess.run(
        [
            str(checker),
            "--builtin-schema",
            "vendor.compose-spec",
            str(REPO / "compose.yaml"),
            str(REPO / "compose.gpu.yaml"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stdout + out.stderr


# -------------------------------------------------------------------------------------- build, up, replay
def _wait_healthy(sock: Path, cid: str, timeout_s: float) -> str:
    deadline, status = time.monotonic() + timeout_s, ""
    while time.monotonic() < deadline:
        status = docker(sock, "inspect", "-f", "{{.State.Health.Status}}", cid).stdout.strip()
        if status == "healthy":
            return status
        time.sleep(2)
    logs = docker(sock, "logs", "--tail", "40", cid)
    pytest.fail(
        f"vvcast container not healthy after {timeout_s:.0f} s (status {status!r}):\n{logs.stdout}{logs.stderr}"
    )


def _logs(sock: Path, cid: str) -> str:
    out = docker(sock, "logs", cid)
    return out.stdout + out.stderr


def _check_isolation(sock: Path, cid: str, tid: str, token: str, secret: str) -> None:
    """What each container can see: the relay has no data volume and reads coturn's configuration from a 0600
    file, not its command line; no secret in what `docker inspect` shows (arguments, environment)."""
    for one in (cid, tid):
        info = json.loads(docker(sock, "inspect", one).stdout)[0]
        shown = json.dumps([info["Args"], info["Path"], info["Config"]["Env"], info["Config"]["Cmd"]])
        assert token not in shown and secret not in shown, shown
    assert docker(sock, "exec", tid, "test", "-e", "/data/token").returncode != 0
    assert docker(sock, "exec", tid, "sh", "-c", "ls /data 2>/dev/null | wc -l").stdout.strip() == "0"
    cmdline = docker(sock, "exec", tid, "sh", "-c", "tr '\\0' ' ' < /proc/1/cmdline").stdout
    assert cmdline.split() == ["turnserver", "-c", "/tmp/turnserver.conf"], cmdline
    mode = docker(sock, "exec", tid, "stat", "-c", "%a %u", "/tmp/turnserver.conf").stdout.split()
    assert mode == ["600", "10001"], mode
    lines = docker(sock, "exec", tid, "grep", "-c", "^static-auth-secret=", "/tmp/turnserver.conf").stdout
    assert lines.strip() == "1"
    assert docker(sock, "exec", cid, "ls", "-A", "/turn-secret").stdout.split() == ["secret"]


def _check_hardening(sock: Path, cid: str, tid: str) -> None:
    """What compose.yaml asks for, as the engine applied it and as the containers' first process has it."""
    for one in (cid, tid):
        host = json.loads(docker(sock, "inspect", one).stdout)[0]["HostConfig"]
        assert host["CapDrop"] == ["ALL"] and not host["CapAdd"] and host["Privileged"] is False, host
        assert host["SecurityOpt"] == ["no-new-privileges:true"] and host["ReadonlyRootfs"] is True, host
        assert host["PidsLimit"] > 0 and host["Memory"] > 0 and "/tmp" in host["Tmpfs"], host
        status = docker(sock, "exec", one, "sh", "-c", "grep -E '^(Uid|CapEff|NoNewPrivs)' /proc/1/status")
        assert "CapEff:\t0000000000000000" in status.stdout and "NoNewPrivs:\t1" in status.stdout, status.stdout
        assert "\t10001\t" in status.stdout.splitlines()[0], status.stdout  # uid 10001, not root
        write = docker(sock, "exec", one, "sh", "-c", "touch /usr/x 2>&1; echo rc=$?")
        assert "Read-only file system" in write.stdout, write.stdout


def _check_relayed(sock: Path, tid: str, session: str) -> None:
    """coturn relayed the session's video, under the username the server minted for that session."""
    pattern = re.compile(r"peer usage: realm=<vvcast>, username=<\d+:" + re.escape(session) + r">, rp=\d+, rb=(\d+)")
    deadline = time.monotonic() + 15  # coturn logs an allocation's usage when the client has deleted it
    while time.monotonic() < deadline:
        received = [int(b) for b in pattern.findall(_logs(sock, tid))]
        if received:
            break
        time.sleep(0.5)
    print(f"relayed from the render server for session {session}: {received} bytes")
    assert received and max(received) > 100_000, _logs(sock, tid)[-3000:]


def _get(url: str, context: ssl.SSLContext, token: str | None = None) -> tuple[int, bytes]:
    request = urllib.request.Request(url, headers={"Authorization": f"Bearer {token}"} if token else {})
    with urllib.request.urlopen(request, timeout=10, context=context) as response:
        return response.status, response.read()


@pytest.mark.timeout(BUILD_TIMEOUT_S + COMPOSE_WAIT_S + 420)
def test_compose_up_serves_a_replayed_trace(hololens_dir: Path, tmp_path: Path, request: pytest.FixtureRequest) -> None:
    _require_root()
    _require_script()
    traces = sorted(hololens_dir.glob("*.csv"))
    assert traces, f"no CSV traces in {hololens_dir}"
    keep = "DBC_WORKDIR" in os.environ
    work = Path(os.environ.get("DBC_WORKDIR") or f"/var/tmp/vvcast-docker-test.{os.getpid()}")
    sock = work / "docker.sock"
    port, turn_port = _free_port(), _free_port(socket.SOCK_DGRAM)
    env = {
        **os.environ,
        "DBC_WORKDIR": str(work),
        "DBC_COMPOSE_WAIT": str(COMPOSE_WAIT_S),
        # compose.yaml's only knobs used here: ports that are free on this machine (host networking)
        "VVCAST_PORT": str(port),
        "VVCAST_TURN_PORT": str(turn_port),
    }
    for var in (
        "VVCAST_TOKEN",
        "VVCAST_TURN_SECRET",
        "VVCAST_ICE_SERVER",
        "VVCAST_ICE_SERVERS",
        "VVCAST_FPS",
        "VVCAST_CODEC",
    ):
        env.pop(var, None)  # "no configuration": the token and TURN secret must be generated
    args = [
        "bash",
        str(SCRIPT),
        *(["--keep"] if keep else []),
        "-f",
        "docker/Dockerfile",
        "-t",
        "vvcast:ci",
        "-c",
        "compose.yaml",
        str(REPO),
        "--",
        "sh",
        "-c",
        SMOKE,
    ]
    run = ScriptRun(args, env, tmp_path / "docker-build-check.log")
    try:
        run.wait_for(r"docker-compose up -d \(watching", BUILD_TIMEOUT_S)
        started = time.monotonic()
        text = run.text()
        # the smoke run: hardware detection and the demo assets inside the image
        assert '"h264_encoder": "libx264"' in text and '"gpu": null' in text, text[-3000:]
        assert re.search(r"ok +/app/assets/demo/wave\.json: volumetric", text), text[-3000:]

        cid = container(sock, "vvcast")
        tid = container(sock, "turn")
        _wait_healthy(sock, cid, 90)
        print(f"healthy {time.monotonic() - started:.0f} s after up")
        cert = tmp_path / "cert.pem"
        cert.write_text(docker(sock, "exec", cid, "cat", "/data/tls/cert.pem").stdout)
        # the token is read from the volume (as docs/docker.md says: docker compose exec vvcast cat /data/token)
        token = docker(sock, "exec", cid, "cat", "/data/token").stdout.strip()
        assert len(token) >= 24, "no generated token in the volume"
        secret = docker(sock, "exec", tid, "cat", "/turn-secret/secret").stdout.strip()
        assert len(secret) == 48 and docker(sock, "exec", cid, "cat", "/turn-secret/secret").stdout.strip() == secret
        logs_text = _logs(sock, cid)
        assert "token: generated one, kept in /data/token" in logs_text
        assert "docker compose exec vvcast cat /data/token" in logs_text
        assert "TLS: generated a self-signed certificate" in logs_text
        env_in = docker(sock, "exec", cid, "env").stdout
        assert "VVCAST_FPS=" not in env_in, "an unset compose variable reached the container as an empty one"
        assert "VVCAST_ICE_SERVER=" not in env_in  # set by the entrypoint for `vvcast serve` only
        # TLS verifies against the generated certificate (SAN 127.0.0.1); /metrics needs the token
        context = ssl.create_default_context(cafile=str(cert))
        base = f"https://127.0.0.1:{port}"
        status, body = _get(f"{base}/healthz", context)
        health = json.loads(body)
        assert status == 200 and health["status"] == "ok"
        assert health["hardware"]["h264_encoder"] == "libx264" and health["hardware"]["gpu"] == "none"
        with pytest.raises(urllib.error.HTTPError, match="401"):
            _get(f"{base}/metrics", context)
        status, body = _get(f"{base}/metrics", context, token)
        assert status == 200 and b'h264_encoder="libx264"' in body and b"vvcast_hardware_info" in body

        # a recorded HoloLens trace, replayed from this machine against the container, the video through the
        # TURN relay only, with the credential the server minted for the session
        out = tmp_path / "replay.json"
        replay = subprocess.run(
            [
                *REPLAY,
                str(traces[0]),
                "--url",
                base,
                "--token",
                token,
                "--duration",
                "6",
                "--codec",
                "h264",
                "--relay-only",
                "--json",
                str(out),
            ],
            capture_output=True,
            text=True,
            timeout=max(30.0, COMPOSE_WAIT_S - 10 - (time.monotonic() - started)),
            env={**os.environ, "SSL_CERT_FILE": str(cert)},
            cwd=REPO,
        )
        assert replay.returncode == 0, replay.stdout + replay.stderr
        result = json.loads(out.read_text())
        summary = result["summary"]
        print(replay.stdout)
        received = summary["frames_received_total"]
        record_bound(request.node.nodeid, "frames_received_total", received, 45.0, "min")
        record_bound(request.node.nodeid, "frames_measured", summary["frames_measured"], 30.0, "min")
        assert received >= 45, summary  # 6 s at 30 fps, less start-up, on a busy 2-core machine
        assert summary["frames_measured"] >= 30, summary  # tag decoded and M2P measured
        assert summary["frames_untagged"] <= received // 10, summary
        assert len(result["frames"]) >= 30
        print(f"replay done {time.monotonic() - started:.0f} s after up")
        _check_relayed(sock, tid, summary["session"])
        _check_isolation(sock, cid, tid, token, secret)
        _check_hardening(sock, cid, tid)
        print(f"checks done {time.monotonic() - started:.0f} s after up")
        stats = docker(sock, "stats", "--no-stream", "--format", "{{.Name}} {{.MemUsage}} {{.PIDs}}", cid, tid)
        print(stats.stdout)
        for cid_ in (cid, tid):  # nothing secret in either container's log
            assert token not in _logs(sock, cid_) and secret not in _logs(sock, cid_), cid_
    finally:
        rc = run.finish(COMPOSE_WAIT_S + 300)
    assert rc == 0, run.text()[-4000:]
    assert re.search(r"service container /\S+_vvcast_1: running", run.text())
    assert re.search(r"service container /\S+_turn_1: running", run.text())
    assert not sock.exists() or keep, "the script left its docker socket behind"
