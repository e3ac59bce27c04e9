"""Loopback ICE in the product (server/stream/ice.py): 127.0.0.1 host candidates when bound to loopback."""

from __future__ import annotations

import asyncio

import aioice.ice
from aiortc import RTCPeerConnection

from server.config import IceServer
from server.stream.ice import (
    enable_loopback_candidates,
    loopback_candidates_enabled,
    loopback_wanted,
    prepare_loopback_ice_for_url,
    rtc_configuration,
)


def test_loopback_hosts_want_loopback_candidates():
    assert loopback_wanted("127.0.0.1") and loopback_wanted("localhost") and loopback_wanted("::1")
    assert prepare_loopback_ice_for_url("ws://127.0.0.1:8080/ws") is True
    assert loopback_candidates_enabled()


def test_offer_carries_a_loopback_host_candidate():
    enable_loopback_candidates()
    enable_loopback_candidates()  # idempotent: wrapped once
    assert aioice.ice.get_host_addresses(True, False).count("127.0.0.1") == 1

    async def main() -> str:
        pc = RTCPeerConnection(rtc_configuration())
        pc.addTransceiver("video", direction="recvonly")
        await pc.setLocalDescription(await pc.createOffer())
        sdp = pc.localDescription.sdp
        await pc.close()
        return sdp

    sdp = asyncio.run(main())
    assert any("127.0.0.1" in line and "typ host" in line for line in sdp.splitlines() if "candidate" in line)


def test_rtc_configuration_passes_the_configured_servers_and_no_default_stun():
    assert rtc_configuration().iceServers == []
    config = rtc_configuration([IceServer(("turn:t.example:3478",), "u", "p")])
    assert config.iceServers[0].urls == ["turn:t.example:3478"] and config.iceServers[0].username == "u"
