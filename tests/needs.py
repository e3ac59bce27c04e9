"""What the tests need from the machine, and the one rule for when it is missing.

Outside CI a test whose prerequisite is absent skips, saying what is missing. In CI (``CI=true``, as ``.ci/run``
runs after ``scripts/install.sh``) everything the project's own install provides is there (Mesa EGL/OSMesa,
Chromium, haproxy, kubectl, openssl, coturn, iproute2, ../shared's traces, anchors and recipes, the Docker client,
which the Docker tests start their own engine for), so a missing one is a broken install: the test fails, naming it.

The only skips CI accepts are for what no install can provide on this project's CI machine; their reasons start with
one of :data:`ALLOWED_SKIPS` and a colon (tests/conftest.py turns any other skip into a failure under CI):

- ``no NVIDIA GPU``: NVENC, NVIDIA EGL (the CI machine has no GPU);
- ``an NVIDIA GPU``: a CPU-fallback check that cannot be observed where a real GPU is;
- ``not root``: network namespaces, iptables, apt, a private dockerd (CI runs as root);
- ``not Linux``: glibc's and the kernel's own interfaces;
- ``no IPv6``: a kernel or container without ``::1``.
"""

from __future__ import annotations

import os
import shutil
import subprocess

import pytest

CI_ENV = "CI"
ALLOWED_SKIPS = ("no NVIDIA GPU", "an NVIDIA GPU", "not root", "not Linux", "no IPv6")


def in_ci() -> bool:
    """True when the suite runs as CI (``CI`` set to true, 1 or yes, any case)."""
    return os.environ.get(CI_ENV, "").strip().lower() in ("true", "1", "yes")


def allowed_skip(reason: str) -> bool:
    """Whether ``reason`` (a skip's text, with or without pytest's ``Skipped: `` prefix) is one CI accepts."""
    text = reason.removeprefix("Skipped: ").strip()
    return any(text.startswith(f"{kind}:") for kind in ALLOWED_SKIPS)


def skip_because(kind: str, detail: str) -> None:
    """Skip for one of the allowed reasons (``kind`` in :data:`ALLOWED_SKIPS`); any other kind is a test bug."""
    if kind not in ALLOWED_SKIPS:
        raise ValueError(f"skip kind {kind!r} is not one of {ALLOWED_SKIPS}")
    pytest.skip(f"{kind}: {detail}")


def require(ok: object, what: str, provided_by: str = "scripts/install.sh provides it") -> None:
    """Nothing when ``ok`` is truthy; otherwise fail under CI and skip elsewhere, with ``what`` is missing."""
    if ok:
        return
    message = f"{what} is missing ({provided_by})"
    if in_ci():
        pytest.fail(f"CI: {message}", pytrace=False)
    pytest.skip(message)


def require_root(why: str) -> None:
    """Skip (an allowed reason) unless this process is root; ``why`` says what needs it."""
    if os.geteuid() != 0:
        skip_because("not root", why)


def tool(name: str) -> str:
    """The path of the command ``name`` (PATH, then /usr/sbin); missing: :func:`require`'s rule."""
    found = shutil.which(name) or (f"/usr/sbin/{name}" if os.path.exists(f"/usr/sbin/{name}") else None)
    require(found, f"the command {name}")
    return str(found)


def docker_compose() -> str:
    """Debian's docker-compose 1.29, installed with apt when absent (as root: the Docker tests' own step, so a test
    that needs it does not depend on running after them)."""
    found = shutil.which("docker-compose")
    if found:
        return found
    require_root("docker-compose is absent and only root may apt-get install it")
    subprocess.run(["apt-get", "update", "-qq"], check=True, timeout=300, capture_output=True)
    subprocess.run(
        ["apt-get", "install", "-y", "-qq", "--no-install-recommends", "docker-compose"],
        check=True,
        timeout=600,
        env={**os.environ, "DEBIAN_FRONTEND": "noninteractive"},
        capture_output=True,
    )
    found = shutil.which("docker-compose")
    if not found:
        pytest.fail("docker-compose did not install (apt-get install docker-compose)", pytrace=False)
    return found
