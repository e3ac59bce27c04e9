"""`vvcast serve --processes 2` as real processes: each worker is started with its share of the cores as llvmpipe's
render threads (LP_NUM_THREADS, read from /proc/<worker pid>/environ) and, on a box without a GPU, no GPU
variables."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
from serve_kit import free_port

from server.web.box.gpus import GPU_ENV, find_gpus
from server.web.box.pool import START_WITHIN_S

pytestmark = [pytest.mark.slow, pytest.mark.timeout(400)]


def _readyz(base: str) -> dict | None:
    try:
        with urllib.request.urlopen(base + "/readyz", timeout=2.0) as r:
            return json.loads(r.read())
    except (OSError, ValueError):
        return None


def _environ(pid: int) -> dict[str, str]:
    raw = Path(f"/proc/{pid}/environ").read_bytes()
    return dict(item.split("=", 1) for item in raw.decode(errors="replace").split("\0") if "=" in item)


def test_each_worker_gets_its_share_of_the_cores_as_render_threads(tmp_path: Path) -> None:
    port = free_port()
    env = {k: v for k, v in os.environ.items() if k not in ("LP_NUM_THREADS", "CUDA_VISIBLE_DEVICES", "EGL_DEVICE_ID")}
    cmd = [sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--processes", "2", "--drain-s", "0"]
    log = tmp_path / "serve.log"
    proc = subprocess.Popen(cmd, stdout=log.open("ab"), stderr=subprocess.STDOUT, env={**env, "PYTHONUNBUFFERED": "1"})
    try:
        deadline = time.monotonic() + 2 * START_WITHIN_S
        body = None
        while time.monotonic() < deadline and proc.poll() is None:
            body = _readyz(f"http://127.0.0.1:{port}")
            if body and body.get("workers") and all(w["state"] == "up" for w in body["workers"]):
                break
            time.sleep(0.5)
        assert body and all(w["state"] == "up" for w in body["workers"]), log.read_text()[-2000:]
        expected = str(max(1, len(os.sched_getaffinity(0)) // 2))
        for w in body["workers"]:
            got = _environ(w["pid"])
            assert got.get("LP_NUM_THREADS") == expected, (w, got.get("LP_NUM_THREADS"))
            if not find_gpus():
                assert GPU_ENV not in got and "CUDA_VISIBLE_DEVICES" not in got
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
