"""Shared by the Docker tests (tests/docker, tests/fleet): ../shared/recipes/docker-build-check.sh run in the
background with its output collected, and the few `docker` calls against the dockerd it starts."""

from __future__ import annotations

import re
import subprocess
import threading
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCKER = "/usr/bin/docker"  # Debian's CLI, as the script uses


class ScriptRun:
    """docker-build-check.sh in the background, its output collected line by line (and written to ``log_path``)."""

    def __init__(self, args: list[str], env: dict[str, str], log_path: Path) -> None:
        self.lines: list[str] = []
        self.log = log_path.open("w")
        self.proc = subprocess.Popen(
            args, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, errors="replace"
        )
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line)
            self.log.write(line)
            self.log.flush()

    def wait_for(self, pattern: str, timeout_s: float) -> None:
        """Until a line matches ``pattern``; fail with the output's tail if the script ends or time runs out."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if any(re.search(pattern, line) for line in self.lines):
                return
            if self.proc.poll() is not None:
                self.reader.join(5)
                pytest.fail(
                    f"docker-build-check.sh ended (exit {self.proc.returncode}) before {pattern!r}:\n"
                    + "".join(self.lines[-60:])
                )
            time.sleep(1)
        pytest.fail(
            f"no {pattern!r} from docker-build-check.sh within {timeout_s:.0f} s:\n" + "".join(self.lines[-60:])
        )

    def finish(self, timeout_s: float) -> int:
        """The script's exit status (terminated after ``timeout_s``: its trap stops its dockerd and cleans up)."""
        try:
            rc = self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.terminate()
            rc = self.proc.wait(120)
        self.reader.join(10)
        self.log.close()
        return rc

    def text(self) -> str:
        return "".join(self.lines)


def docker(sock: Path, *args: str, timeout_s: float = 60) -> subprocess.CompletedProcess[str]:
    """``docker ARGS`` against the dockerd listening on ``sock``."""
    return subprocess.run([DOCKER, "-H", f"unix://{sock}", *args], capture_output=True, text=True, timeout=timeout_s)


def container(sock: Path, service: str, timeout_s: float = 60) -> str:
    """The one running container of compose ``service`` (waited for up to ``timeout_s``)."""
    deadline = time.monotonic() + timeout_s
    while True:
        out = docker(sock, "ps", "-q", "--filter", f"label=com.docker.compose.service={service}")
        ids = out.stdout.split()
        if len(ids) == 1:
            return ids[0]
        if time.monotonic() > deadline:
            pytest.fail(f"expected one running {service} container, got {ids!r} ({out.stderr})")
        time.sleep(1)
