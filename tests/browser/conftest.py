"""Fixtures for the real-browser tests: Playwright driving Debian's Chromium, `vvcast serve` on 127.0.0.1, both
inside a loopback-only network namespace of their own (netns.py)."""

from __future__ import annotations

import os
import shutil
import warnings
from pathlib import Path

import pytest

from . import netns
from .harness import CHROMIUM, REPO_ROOT, running_server


@pytest.fixture(scope="session", autouse=True)
def loopback_only_network():
    """Every browser test's server, browser and replay in one namespace with nothing but ``lo``. Without root (no
    ``ip netns``) they run on the machine's loopback instead, with mDNS hiding off all the same, and say so."""
    why = netns.unavailable()
    if why is not None:
        warnings.warn(f"browser tests run outside a network namespace: {why}", stacklevel=1)
        yield None
        return
    with netns.loopback_namespace(f"vvcast-browser-{os.getpid()}") as name:
        os.environ[netns.ENV] = name
        try:
            yield name
        finally:
            os.environ.pop(netns.ENV, None)


def _require_browser_parts() -> None:
    if not Path(CHROMIUM).is_file():
        pytest.fail(f"{CHROMIUM} is missing: scripts/install.sh installs Debian's chromium")
    if not (REPO_ROOT / "client_web" / "node_modules" / "iwer" / "build" / "iwer.module.js").is_file():
        pytest.fail("client_web/node_modules is missing: run scripts/install.sh (npm ci in client_web)")


@pytest.fixture(scope="module")
def playwright_instance():
    # module scope, not session: Playwright's sync API keeps an asyncio loop running on the main thread while
    # it is open, and every later test that calls asyncio.run() (tests/server, ...) would fail behind it.
    _require_browser_parts()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        yield p


@pytest.fixture(scope="module")
def vv_server(tmp_path_factory):
    """One `vvcast serve` per test module (a start costs seconds: the renderer check loads the asset)."""
    with running_server(tmp_path_factory.mktemp("serve")) as server:
        yield server


@pytest.fixture
def browser_ctx(playwright_instance, tmp_path):
    from .harness import chromium

    with chromium(playwright_instance, tmp_path / "profile", downloads=True) as ctx:
        yield ctx


@pytest.fixture(scope="session")
def node_bin() -> str:
    node = shutil.which("node")
    if node is None:
        pytest.fail("node is missing: the web client's unit tests and npm ci need Node 20 (scripts/install.sh)")
    return node
