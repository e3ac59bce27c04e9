"""`vvcast serve` as a process: listens, serves, TLS, clear errors; and loopback-only network namespaces."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
from needs import require, require_root
from serve_kit import self_signed

pytestmark = pytest.mark.timeout(180)
REPO = Path(__file__).resolve().parents[3]
VVCAST = [sys.executable, "-m", "server.cli"]


def start_serve(*args: str, env: dict | None = None) -> tuple[subprocess.Popen, str, str]:
    """A `vvcast serve` on a free port: the process, its URL and what it printed before listening."""
    proc = subprocess.Popen(
        [*VVCAST, "serve", "--port", "0", *args],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, **(env or {})},
    )
    deadline = time.monotonic() + 60
    lines = []
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        match = re.search(r"listening on (\S+?)/ ", line)
        if match:
            return proc, match.group(1), "".join(lines)
    proc.kill()
    raise AssertionError("vvcast serve did not start:\n" + "".join(lines))


def stop(proc: subprocess.Popen) -> str:
    proc.terminate()
    out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, out
    return out


def test_serve_listens_and_shuts_down_cleanly():
    proc, url, _ = start_serve("--token", "abc", env={"VVCAST_FPS": "24"})
    try:
        assert url.startswith("http://127.0.0.1:")
        with urllib.request.urlopen(url + "/healthz", timeout=10) as r:
            assert b'"status": "ok"' in r.read()
        req = urllib.request.Request(url + "/metrics")
        with pytest.raises(urllib.error.HTTPError) as info:
            urllib.request.urlopen(req, timeout=10)
        assert info.value.code == 401
        req.add_header("Authorization", "Bearer abc")
        with urllib.request.urlopen(req, timeout=10) as r:
            assert b"vvcast_hardware_info" in r.read()
    finally:
        out = stop(proc)
    assert "shutting down" in out


def test_serve_over_tls(tmp_path):
    self_signed(tmp_path)
    proc, url, _ = start_serve("--cert", str(tmp_path / "cert.pem"), "--key", str(tmp_path / "key.pem"))
    try:
        assert url.startswith("https://")
        import ssl

        ctx = ssl.create_default_context(cafile=str(tmp_path / "cert.pem"))
        ctx.check_hostname = False
        with urllib.request.urlopen(url + "/healthz", timeout=10, context=ctx) as r:
            assert r.status == 200
    finally:
        stop(proc)


@pytest.mark.parametrize(
    ("args", "env", "words"),
    [
        (["--fps", "0"], {}, "--fps: 0 is not in 1..240"),
        (["--port", "70000"], {}, "--port: 70000 is not in 0..65535"),
        ([], {"VVCAST_PORT": "x"}, "VVCAST_PORT: 'x' is not a whole number"),
        (["--lat-min-ms", "100", "--lat-max-ms", "50"], {}, "--lat-min-ms 100 is above --lat-max-ms 50"),
        (["--cert", "/nonexistent.pem", "--key", "/nonexistent.key"], {}, "--cert: /nonexistent.pem: no such file"),
        (["--ice-server", "ftp://x"], {}, "--ice-server: 'ftp://x' is not a stun:"),
        (["--predictor", "nope"], {}, "--predictor: 'nope' is not a predictor that runs live; choose from"),
        (["--loopback-ice", "maybe"], {}, "--loopback-ice: 'maybe' is not one of auto, on, off"),
        (["--asset", "/nonexistent.glb"], {}, "--asset: /nonexistent.glb: no such file or directory"),
        (["--port"], {}, "argument --port: expected one argument"),
        (["--no-such-option"], {}, "unrecognized arguments: --no-such-option"),
    ],
)
def test_bad_configuration_is_one_clear_line(args, env, words):
    out = subprocess.run(
        [*VVCAST, "serve", *args], cwd=REPO, capture_output=True, text=True, timeout=60, env={**os.environ, **env}
    )
    assert out.returncode == 2, out.stderr
    errors = [line for line in out.stderr.splitlines() if "error" in line]
    assert len(errors) == 1 and errors[0].startswith("vvcast serve: error: "), out.stderr
    assert words in errors[0] and "Traceback" not in out.stderr and "usage:" not in out.stderr, out.stderr


def test_a_good_option_wins_over_a_bad_variable_and_misspelt_variables_are_named():
    proc, url, said = start_serve(env={"VVCAST_PORT": "eighty", "VVCAST_FOVIATION": "false"})
    try:
        assert url.startswith("http://127.0.0.1:")  # --port 0 won over VVCAST_PORT
    finally:
        stop(proc)
    assert "VVCAST_FOVIATION is not a vvcast serve option and is ignored (did you mean VVCAST_FOVEATION?)" in said


def test_version_and_help():
    from importlib.metadata import version

    out = subprocess.run([*VVCAST, "--version"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout == f"vvcast {version('vvcast')}\n", out
    out = subprocess.run([*VVCAST, "serve", "--help"], cwd=REPO, capture_output=True, text=True, timeout=60)
    text = " ".join(out.stdout.split())
    assert out.returncode == 0 and "(default: 300 (or the target, if lower)" in text and "VVCAST_ICE_SERVER" in text


NETNS_CLIENT = """
import asyncio, sys
sys.path.insert(0, "tests/server")
from server_testkit import Peer
async def main(url):
    peer = Peer(url)
    await peer.connect()
    await peer.hello(width=320, height=240)
    await peer.start_video()
    frames = await peer.wait_frames(15, timeout_s=60)
    await peer.close()
    numbers = [f.number for f in frames if f.number is not None]
    assert numbers == sorted(numbers) and len(numbers) >= 14, numbers
    print("FRAMES", len(frames))
asyncio.run(main(sys.argv[1]))
"""


def test_serve_and_client_connect_in_a_namespace_with_only_loopback(tmp_path):
    require_root("a network namespace with only lo needs root")
    require(shutil.which("unshare") and shutil.which("ip"), "unshare and ip (util-linux, iproute2)")
    log = tmp_path / "serve.log"
    script = (
        "ip link set lo up && "
        f"{sys.executable} -m server.cli serve --port 18777 > {log} 2>&1 & spid=$!; "
        f"for i in $(seq 150); do grep -q listening {log} && break; sleep 0.2; done; "
        f"{sys.executable} -c '{NETNS_CLIENT}' http://127.0.0.1:18777; rc=$?; kill $spid; wait $spid; exit $rc"
    )
    out = subprocess.run(["unshare", "-n", "sh", "-c", script], cwd=REPO, capture_output=True, text=True, timeout=150)
    require(out.returncode == 0 or "unshare failed" not in out.stderr, f"a network namespace ({out.stderr.strip()})")
    assert out.returncode == 0 and "FRAMES" in out.stdout, out.stdout + out.stderr + log.read_text()
