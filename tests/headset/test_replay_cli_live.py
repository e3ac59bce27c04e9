"""`vvcast replay` against `vvcast serve`, both as the commands a user runs, for what happens around a run: --cacert
with a server on a self-signed certificate (as the Docker image makes), the live status line on a terminal and not
into a pipe, Ctrl-C that writes what was measured so far, and a server lost mid-run that still leaves its JSON."""

from __future__ import annotations

import json
import os
import pty
import select
import signal
import socket
import ssl
import subprocess
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import pytest
from serve_kit import free_port, self_signed, stop
from timed_bounds import record_bound

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

VVCAST = str(Path(__file__).resolve().parents[2] / ".venv" / "bin" / "vvcast")


def _serve(extra: list[str], scheme: str, context: ssl.SSLContext | None = None) -> tuple[subprocess.Popen, str]:
    port = free_port()
    proc = subprocess.Popen(
        [VVCAST, "serve", "--port", str(port), "--log-level", "warning", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    url = f"{scheme}://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while True:
        try:
            with urllib.request.urlopen(url + "/healthz", timeout=1, context=context) as resp:
                if resp.status == 200:
                    return proc, url
        except OSError:
            pass
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(f"vvcast serve did not come up: {proc.communicate()[0][-2000:]}")
        time.sleep(0.2)


@pytest.fixture(scope="module")
def tls_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Path]]:
    """`vvcast serve --cert --key` on a self-signed certificate; yields (https URL, the certificate)."""
    cert, key = self_signed(tmp_path_factory.mktemp("tls"))
    proc, url = _serve(["--cert", str(cert), "--key", str(key)], "https", ssl.create_default_context(cafile=cert))
    try:
        yield url, cert
    finally:
        stop(proc)


def _replay(trace: Path, url: str, *extra: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    cmd = [VVCAST, "replay", str(trace), "--url", url, *extra]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)


def test_cacert_trusts_a_self_signed_server(tls_server: tuple[str, Path], hololens_dir: Path, tmp_path: Path) -> None:
    url, cert = tls_server
    trace = hololens_dir / "1.csv"
    refused = _replay(trace, url, "--duration", "2")
    assert refused.returncode == 3, refused.stderr
    (line,) = refused.stderr.strip().splitlines()
    assert line.startswith("vvcast replay: error: ") and "--cacert" in line, line
    out = tmp_path / "run.json"
    done = _replay(trace, url, "--duration", "3", "--cacert", str(cert), "--json", str(out))
    assert done.returncode == 0, done.stderr
    summary = json.loads(out.read_text())["summary"]
    assert summary["partial"] is False and summary["aborted"] is None and summary["frames"] > 0, summary
    assert "\rreplay " not in done.stderr  # no status line into a pipe
    # SSL_CERT_FILE (OpenSSL's own variable) works too, as docs/replay.md says
    env = {**os.environ, "SSL_CERT_FILE": str(cert)}
    assert _replay(trace, url, "--duration", "2", "--quiet", env=env).returncode == 0


def test_ctrl_c_writes_the_partial_run_and_the_terminal_shows_a_status_line(
    tls_server: tuple[str, Path], hololens_dir: Path, tmp_path: Path
) -> None:
    url, cert = tls_server
    out = tmp_path / "partial.json"
    argv = [VVCAST, "replay", str(hololens_dir / "1.csv"), "--url", url, "--cacert", str(cert)]
    argv += ["--duration", "60", "--json", str(out)]
    pid, fd = pty.fork()
    if pid == 0:  # the child: the command on a terminal
        os.execv(argv[0], argv)
    seen, sent_at = b"", None
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        if sent_at is None and b" fps  M2P " in seen and seen.count(b"\rreplay ") >= 6:
            os.kill(pid, signal.SIGINT)
            sent_at = time.monotonic()
        ready, _, _ = select.select([fd], [], [], 0.2)
        if ready:
            try:
                chunk = os.read(fd, 4096)
            except OSError:  # the child closed the terminal
                break
            if not chunk:
                break
            seen += chunk
    _, status = os.waitpid(pid, 0)
    os.close(fd)
    assert sent_at is not None, seen[-2000:]
    assert os.waitstatus_to_exitcode(status) == 130, seen[-2000:]
    text = seen.decode(errors="replace")
    assert "\rreplay " in text and "/60 s" in text and "M2P" in text
    assert "partial results" in text
    data = json.loads(out.read_text())
    summary = data["summary"]
    assert summary["partial"] is True and summary["aborted"].startswith("interrupted"), summary
    assert data["frames"] and summary["duration_s"] < 60, summary["duration_s"]


def test_a_lost_server_still_leaves_the_runs_json(hololens_dir: Path, tmp_path: Path) -> None:
    proc, url = _serve([], "http")
    out = tmp_path / "lost.json"
    cmd = [VVCAST, "replay", str(hololens_dir / "1.csv"), "--url", url, "--duration", "60", "--json", str(out)]
    replay = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(8)
    finally:
        stop(proc)
    _, err = replay.communicate(timeout=60)
    assert replay.returncode == 1, err
    summary = json.loads(out.read_text())["summary"]
    assert summary["partial"] is True and summary["aborted"], summary
    assert "partial results" in err


def test_ctrl_c_while_connecting_ends_at_once(hololens_dir: Path, request: pytest.FixtureRequest) -> None:
    """A server that accepts the connection and never answers: Ctrl-C does not wait out --connect-timeout."""
    with socket.socket() as hole:
        hole.bind(("127.0.0.1", 0))
        hole.listen(0)
        url = f"http://127.0.0.1:{hole.getsockname()[1]}"
        cmd = [VVCAST, "replay", str(hololens_dir / "1.csv"), "--url", url, "--connect-timeout", "60"]
        replay = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        hole.settimeout(60)
        conn, _ = hole.accept()  # the replay is connecting: its request is never answered
        replay.send_signal(signal.SIGINT)
        t0 = time.monotonic()
        _, err = replay.communicate(timeout=30)
        exit_s = time.monotonic() - t0
        conn.close()
    record_bound(request.node.nodeid, "exit_after_sigint_s", exit_s, 10.0, "max")
    assert replay.returncode == 130 and exit_s < 10, err
    assert err.strip().splitlines() == ["vvcast replay: interrupted"], err
