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


def test_max_bundle_puts_the_video_and_the_poses_channel_on_one_transport():
    """The fake headset's offer (video + the poses' data channel): one ICE transport from the start, so one set of
    candidates (and one TURN allocation through a relay); balanced, the browsers' default, gathers two."""
    enable_loopback_candidates()

    async def offer(max_bundle: bool) -> str:
        pc = RTCPeerConnection(rtc_configuration(max_bundle=max_bundle))
        pc.addTransceiver("video", direction="recvonly")
        pc.createDataChannel("vvcast-poses", ordered=False, maxRetransmits=0)
        await pc.setLocalDescription(await pc.createOffer())
        sdp = pc.localDescription.sdp
        await pc.close()
        return sdp

    def ports(sdp: str) -> set[str]:  # each m-line's default candidate port: one per transport
        return {line.split()[1] for line in sdp.splitlines() if line.startswith("m=")}

    bundled, balanced = asyncio.run(offer(True)), asyncio.run(offer(False))
    assert "m=application" in bundled and "a=group:BUNDLE 0 1" in bundled
    assert len(ports(bundled)) == 1
    assert len(ports(balanced)) == 2
