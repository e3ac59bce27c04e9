"""The browser tests really run in their own loopback-only network namespace (netns.py): the server listens there
and not on the machine's loopback, and the namespace has no interface but ``lo``."""

from __future__ import annotations

import socket
import subprocess

import pytest
from needs import require, skip_because

from . import netns

pytestmark = [pytest.mark.browser]


def test_the_server_and_browser_share_a_loopback_only_namespace(vv_server, loopback_only_network):
    if loopback_only_network is None:  # the other browser tests ran outside one
        why = netns.unavailable() or ""
        if why.startswith("not root"):
            skip_because("not root", why)
        require(False, f"a network namespace ({why})", "scripts/install.sh installs iproute2")
    links = subprocess.run(
        ["ip", "-n", loopback_only_network, "-o", "link"], capture_output=True, text=True, check=True
    ).stdout
    assert [line.split(":")[1].strip() for line in links.splitlines()] == ["lo"], links
    assert '"status": "ok"' in vv_server.get("/healthz")  # reachable inside the namespace ...
    with socket.socket() as s, pytest.raises(ConnectionRefusedError):  # ... and not from the machine's loopback
        s.settimeout(5)
        s.connect(("127.0.0.1", vv_server.port))
